//! Fault injection on the MAVLink links between each vehicle and its controller: loss,
//! latency with jitter, duplicates. Pure: the draws come from the scenario seed, one stream
//! per link and direction; the server applies the delays.

use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What a link does to each datagram (none by default).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinkFaults {
    /// Chance a datagram is lost, 0 to 1.
    pub loss: f64,
    /// Delay of every datagram (wall time; the CLI converts simulated time).
    pub latency: Duration,
    /// Each delay is `latency` plus or minus up to this, uniformly (never below zero), so
    /// datagrams may overtake one another.
    pub jitter: Duration,
    /// Chance a datagram arrives twice (the copy with its own delay), 0 to 1.
    pub duplicate: f64,
}

impl LinkFaults {
    /// Whether the link is perfect.
    pub fn is_none(&self) -> bool {
        *self == LinkFaults::default()
    }

    /// Why these faults cannot be, if they cannot.
    pub fn check(&self) -> Result<(), String> {
        for (name, p) in [("loss", self.loss), ("duplicate", self.duplicate)] {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!(
                    "--link-{name} {p}: expected a probability from 0 to 1"
                ));
            }
        }
        Ok(())
    }
}

/// The draws of one link in one direction.
#[derive(Debug, Clone)]
pub struct FaultDraws {
    faults: LinkFaults,
    rng: ChaCha8Rng,
}

impl FaultDraws {
    /// Draws for stream `stream` (a link and a direction) of the run seeded `seed`.
    pub fn new(faults: LinkFaults, seed: u64, stream: u64) -> FaultDraws {
        FaultDraws {
            faults,
            rng: ChaCha8Rng::seed_from_u64(reforest_bridge::seed::sub_seed(seed, 0xFA17 + stream)),
        }
    }

    /// When the copies of one datagram arrive, as delays from now: none (lost), one, or two
    /// (duplicated), each with its own jitter.
    pub fn copies(&mut self) -> impl Iterator<Item = Duration> + use<> {
        let f = self.faults;
        let lost = f.loss > 0.0 && self.rng.random::<f64>() < f.loss;
        let twice = f.duplicate > 0.0 && self.rng.random::<f64>() < f.duplicate;
        let n = if lost {
            0
        } else if twice {
            2
        } else {
            1
        };
        let delays: [Duration; 2] = std::array::from_fn(|_| self.delay());
        delays.into_iter().take(n)
    }

    fn delay(&mut self) -> Duration {
        let f = self.faults;
        if f.jitter.is_zero() {
            return f.latency;
        }
        let j = f.jitter.as_secs_f64();
        let d = f.latency.as_secs_f64() + self.rng.random_range(-j..=j);
        Duration::from_secs_f64(d.max(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_perfect_link_delivers_every_datagram_once_at_once() {
        let mut d = FaultDraws::new(LinkFaults::default(), 1, 0);
        for _ in 0..100 {
            assert_eq!(d.copies().collect::<Vec<_>>(), vec![Duration::ZERO]);
        }
    }

    #[test]
    fn loss_latency_jitter_and_duplicates_come_out_as_asked_and_repeat_from_the_seed() {
        let f = LinkFaults {
            loss: 0.2,
            latency: Duration::from_millis(50),
            jitter: Duration::from_millis(20),
            duplicate: 0.05,
        };
        let run = |seed| {
            let mut d = FaultDraws::new(f, seed, 3);
            (0..20_000)
                .map(|_| d.copies().collect::<Vec<_>>())
                .collect::<Vec<_>>()
        };
        let a = run(7);
        assert_eq!(a, run(7), "same seed, same faults");
        assert_ne!(a, run(8));
        let lost = a.iter().filter(|c| c.is_empty()).count() as f64 / a.len() as f64;
        let twice = a.iter().filter(|c| c.len() == 2).count() as f64 / a.len() as f64;
        assert!((lost - 0.2).abs() < 0.02, "loss {lost}");
        assert!((twice - 0.05 * 0.8).abs() < 0.01, "duplicates {twice}");
        let delays: Vec<f64> = a.iter().flatten().map(Duration::as_secs_f64).collect();
        assert!(delays.iter().all(|&d| (0.030..=0.070).contains(&d)));
        let mean = delays.iter().sum::<f64>() / delays.len() as f64;
        assert!((mean - 0.050).abs() < 0.001, "mean delay {mean}");
    }

    #[test]
    fn probabilities_outside_zero_to_one_are_refused() {
        let f = LinkFaults {
            loss: 1.5,
            ..Default::default()
        };
        assert!(f.check().expect_err("refused").contains("--link-loss 1.5"));
    }
}
