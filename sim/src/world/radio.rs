//! The dynamic communication network: who hears whom, and a radio medium with loss and
//! latency that the training env and the SITL server share.
//!
//! Each step every drone hears at most `k` (3) nearest other drones within range (200 m),
//! by 3-D distance, ties broken by the lower drone index. A link carries the sender's
//! memory slot; a neighbour whose slot is empty is still a neighbour (the link exists) but
//! delivers no message. Loss is drawn per link and step from the medium's own seeded stream;
//! latency delays delivery by whole decision steps.

use std::collections::VecDeque;

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::world::config::RadioConfig;

/// One delivered message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Message {
    /// Sending drone's index.
    pub from: usize,
    /// Decision step at which it was sent.
    pub sent_step: u64,
    /// Sender's position when sending, m, ENU (a real radio carries it for gating).
    pub sender_pos_enu_m: Vector3<f64>,
    /// The memory location it carries, m, ENU.
    pub location_enu_m: Vector3<f64>,
}

pub use reforest_bridge::medium::MAX_NEIGHBOURS;

/// The up-to-`k` nearest drones to drone `me` within `range_m`, nearest first, written to
/// `out` (cleared first): [`reforest_bridge::medium::nearest`], the one network rule the
/// agents' mesh applies too, with drone indices as keys.
pub fn nearest_neighbours(
    positions: &[Vector3<f64>],
    me: usize,
    range_m: f64,
    k: usize,
    out: &mut Vec<usize>,
) {
    let p = positions[me];
    let others = positions
        .iter()
        .enumerate()
        .filter(|&(j, _)| j != me)
        .map(|(j, q)| (j, [q.x, q.y, q.z]));
    reforest_bridge::medium::nearest([p.x, p.y, p.z], others, range_m, k, out);
}

/// The medium: neighbour selection, loss and latency, with a seeded random stream.
#[derive(Debug, Clone)]
pub struct RadioMedium {
    cfg: RadioConfig,
    rng: ChaCha8Rng,
    /// (delivery step, receiver, message), in delivery order.
    in_flight: VecDeque<(u64, usize, Message)>,
    scratch: Vec<usize>,
    /// Messages lost so far.
    pub lost: u64,
    /// Messages delivered so far.
    pub delivered: u64,
}

impl RadioMedium {
    /// A medium with its own random stream seeded from `seed`.
    pub fn new(cfg: RadioConfig, seed: u64) -> Self {
        RadioMedium {
            cfg,
            rng: ChaCha8Rng::seed_from_u64(seed),
            in_flight: VecDeque::new(),
            scratch: Vec::new(),
            lost: 0,
            delivered: 0,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &RadioConfig {
        &self.cfg
    }

    /// Drops everything in flight (a new episode).
    pub fn clear(&mut self) {
        self.in_flight.clear();
    }

    /// One step of the network at decision step `step`: every drone sends its memory slot
    /// (`None` = empty) to the drones that hear it, and `inboxes[i]` is replaced by what
    /// drone `i` receives this step. `links`, if given, gets every (receiver, sender) link
    /// of this step, for pictures and metrics.
    pub fn exchange(
        &mut self,
        step: u64,
        positions: &[Vector3<f64>],
        memories: &[Option<Vector3<f64>>],
        inboxes: &mut [Vec<Message>],
        mut links: Option<&mut Vec<(usize, usize)>>,
    ) {
        for inbox in inboxes.iter_mut() {
            inbox.clear();
        }
        if !self.cfg.enabled {
            return;
        }
        let deliver_at = step + u64::from(self.cfg.latency_steps);
        for rx in 0..positions.len() {
            nearest_neighbours(
                positions,
                rx,
                self.cfg.range_m,
                self.cfg.neighbours,
                &mut self.scratch,
            );
            for &tx in &self.scratch {
                if let Some(l) = links.as_deref_mut() {
                    l.push((rx, tx));
                }
                let Some(location) = memories[tx] else {
                    continue;
                };
                // Draw only when loss is configured, so a loss-free medium consumes nothing.
                if self.cfg.loss_prob > 0.0 && self.rng.random::<f64>() < self.cfg.loss_prob {
                    self.lost += 1;
                    continue;
                }
                let msg = Message {
                    from: tx,
                    sent_step: step,
                    sender_pos_enu_m: positions[tx],
                    location_enu_m: location,
                };
                self.in_flight.push_back((deliver_at, rx, msg));
            }
        }
        while let Some(&(at, rx, msg)) = self.in_flight.front() {
            if at > step {
                break;
            }
            self.in_flight.pop_front();
            if let Some(inbox) = inboxes.get_mut(rx) {
                inbox.push(msg);
                self.delivered += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(xs: &[f64]) -> Vec<Vector3<f64>> {
        xs.iter().map(|&x| Vector3::new(x, 0.0, 50.0)).collect()
    }

    #[test]
    fn neighbour_table() {
        // (positions along x, me, range, k, expected neighbours nearest first)
        // (positions along x, me, range m, k, expected neighbours nearest first)
        type Case<'a> = (&'a [f64], usize, f64, usize, &'a [usize]);
        let cases: [Case<'_>; 6] = [
            (&[0.0, 10.0, 20.0, 30.0, 40.0], 0, 200.0, 3, &[1, 2, 3]),
            (&[0.0, 10.0, 20.0, 30.0, 40.0], 2, 200.0, 3, &[1, 3, 0]),
            (&[0.0, 150.0, 199.0, 201.0, 400.0], 0, 200.0, 3, &[1, 2]),
            (&[0.0, 200.0], 0, 200.0, 3, &[1]),
            (&[0.0, 50.0, 60.0], 0, 200.0, 0, &[]),
            (&[0.0], 0, 200.0, 3, &[]),
        ];
        let mut out = Vec::new();
        for (xs, me, range, k, want) in cases {
            nearest_neighbours(&line(xs), me, range, k, &mut out);
            assert_eq!(out, want, "{xs:?} me={me}");
        }
    }

    #[test]
    fn range_and_k_hold_in_a_random_swarm() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let pos: Vec<_> = (0..60)
            .map(|_| {
                Vector3::new(
                    rng.random_range(-500.0..500.0),
                    rng.random_range(-500.0..500.0),
                    rng.random_range(0.0..100.0),
                )
            })
            .collect();
        let mut out = Vec::new();
        for me in 0..pos.len() {
            nearest_neighbours(&pos, me, 200.0, 3, &mut out);
            assert!(out.len() <= 3 && !out.contains(&me));
            let mut within: Vec<(f64, usize)> = (0..pos.len())
                .filter(|&j| j != me && (pos[j] - pos[me]).norm() <= 200.0)
                .map(|j| ((pos[j] - pos[me]).norm(), j))
                .collect();
            within.sort_by(|a, b| a.0.total_cmp(&b.0));
            let want: Vec<usize> = within.iter().take(3).map(|&(_, j)| j).collect();
            assert_eq!(out, want);
        }
    }

    fn inboxes(n: usize) -> Vec<Vec<Message>> {
        vec![Vec::new(); n]
    }

    #[test]
    fn memories_travel_and_empty_slots_send_nothing() {
        let pos = line(&[0.0, 50.0, 100.0]);
        let mem = [
            Some(Vector3::new(1.0, 2.0, 3.0)),
            None,
            Some(Vector3::new(7.0, 8.0, 9.0)),
        ];
        let mut m = RadioMedium::new(RadioConfig::default(), 1);
        let mut inb = inboxes(3);
        let mut links = Vec::new();
        m.exchange(0, &pos, &mem, &mut inb, Some(&mut links));
        assert_eq!(links.len(), 6, "everyone hears everyone");
        let from = |i: usize| inb[i].iter().map(|m| m.from).collect::<Vec<_>>();
        assert_eq!(from(0), vec![2]);
        assert_eq!(from(1), vec![0, 2]);
        assert_eq!(from(2), vec![0]);
        assert_eq!(inb[1][0].location_enu_m, Vector3::new(1.0, 2.0, 3.0));
    }

    #[test]
    fn disabled_medium_delivers_nothing() {
        let cfg = RadioConfig {
            enabled: false,
            ..Default::default()
        };
        let mut m = RadioMedium::new(cfg, 1);
        let mut inb = inboxes(2);
        m.exchange(
            0,
            &line(&[0.0, 1.0]),
            &[Some(Vector3::zeros()); 2],
            &mut inb,
            None,
        );
        assert!(inb.iter().all(Vec::is_empty));
    }

    #[test]
    fn latency_delays_by_whole_steps() {
        let cfg = RadioConfig {
            latency_steps: 2,
            ..Default::default()
        };
        let mut m = RadioMedium::new(cfg, 1);
        let mut inb = inboxes(2);
        let pos = line(&[0.0, 10.0]);
        let mut got = Vec::new();
        for step in 0..5u64 {
            let mem = [Some(Vector3::new(step as f64, 0.0, 0.0)), None];
            m.exchange(step, &pos, &mem, &mut inb, None);
            got.push(
                inb[1]
                    .iter()
                    .map(|m| (m.sent_step, m.location_enu_m.x))
                    .collect::<Vec<_>>(),
            );
        }
        assert_eq!(
            got,
            vec![
                vec![],
                vec![],
                vec![(0, 0.0)],
                vec![(1, 1.0)],
                vec![(2, 2.0)]
            ]
        );
    }

    #[test]
    fn loss_is_seeded_and_near_its_probability() {
        let cfg = RadioConfig {
            loss_prob: 0.3,
            ..Default::default()
        };
        let run = |seed| {
            let mut m = RadioMedium::new(cfg.clone(), seed);
            let mut inb = inboxes(2);
            let pos = line(&[0.0, 10.0]);
            let mut pattern = Vec::new();
            for step in 0..2000 {
                m.exchange(step, &pos, &[Some(Vector3::zeros()); 2], &mut inb, None);
                pattern.push(inb[0].len() as u8);
            }
            (m.lost, pattern)
        };
        let (lost, a) = run(5);
        assert_eq!(run(5).1, a, "same seed, same losses");
        assert_ne!(run(6).1, a);
        let share = lost as f64 / 4000.0;
        assert!((share - 0.3).abs() < 0.04, "{share}");
    }
}
