//! What a live view of the swarm shows, as plain values: one [`ViewFrame`] per decision step,
//! taken from the fleet (the world and its vehicles) by a pure function, and the world's static
//! description ([`ViewStatic`]) sent once. The web page of `reforest sim --view` draws these;
//! the server publishes the latest frame and a slow viewer simply misses frames.
//!
//! The communication network is the radio's own neighbour rule
//! ([`radio::nearest_neighbours`]: the scenario's nearest neighbours within its range), so the
//! edges drawn are those a message would take; an edge whose sender holds a saved location
//! carries a message this step.

use std::sync::Arc;

use nalgebra::Vector3;
use serde::Serialize;

use crate::fleet::Fleet;
use crate::world::config::RadioConfig;
use crate::world::env::{DropRecord, Env};
use crate::world::radio;
use crate::world::reward::DROP_BASE_REWARD;

pub mod replay;

/// One drone as the view shows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ViewDrone {
    /// MAVLink system id (drone index + 1).
    pub id: u8,
    /// Position ENU, metres, from the map centre.
    pub x: f32,
    /// North, metres.
    pub y: f32,
    /// Up, metres above the map datum.
    pub z: f32,
    /// Height above ground, metres.
    pub agl: f32,
    /// Heading, degrees (0 north, clockwise).
    pub yaw: f32,
    /// Ground speed, m/s.
    pub speed: f32,
    /// Climb rate, m/s.
    pub climb: f32,
    /// The flight mode's name as the autopilot reports it.
    pub mode: &'static str,
    /// Motors armed.
    pub armed: bool,
    /// Battery, share of full.
    pub battery: f32,
    /// Carrying a seed.
    pub seed: bool,
    /// The saved location (east, north), if any: what the drone's messages carry.
    pub memory: Option<[f32; 2]>,
    /// Cumulative reward so far.
    pub reward: f32,
    /// Seeds released.
    pub drops: u32,
    /// Station services.
    pub recharges: u32,
    /// Down for good (flat battery or a crash).
    pub down: bool,
}

/// One seed released, with what it paid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ViewDrop {
    /// Drone index.
    pub drone: u16,
    /// Where, ENU m.
    pub x: f32,
    /// North, m.
    pub y: f32,
    /// Decision step.
    pub step: u64,
    /// The reforestation value `f(d)` the drop was paid for (0: it paid nothing).
    pub value: f32,
    /// The drop's reward.
    pub reward: f32,
}

impl ViewDrop {
    fn of(d: &DropRecord) -> ViewDrop {
        ViewDrop {
            drone: d.drone as u16,
            x: d.pos_enu_m.x as f32,
            y: d.pos_enu_m.y as f32,
            step: d.step,
            // As paid (no planting near the station), not recomputed from the spot.
            value: (d.reward.proximity / DROP_BASE_REWARD) as f32,
            reward: d.reward.total() as f32,
        }
    }
}

/// Swarm totals.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ViewTotals {
    /// Seeds released.
    pub drops: u64,
    /// Drops that paid (`f > 0`).
    pub paying: u64,
    /// Station services.
    pub recharges: u64,
    /// Batteries run flat.
    pub out_of_energy: u64,
    /// Crashes.
    pub crashes: u64,
    /// Sum of the drones' cumulative rewards.
    pub reward: f64,
}

/// Everything the view draws for one decision step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ViewFrame {
    /// Decision steps taken.
    pub step: u64,
    /// Simulated time, seconds.
    pub t: f64,
    /// Every drone.
    pub drones: Vec<ViewDrone>,
    /// The radio's links this step: (from, to, carries a message), drone indices.
    pub edges: Vec<(u16, u16, bool)>,
    /// Every seed released so far (shared between frames until the next drop).
    #[serde(skip)]
    pub drops: Arc<Vec<ViewDrop>>,
    /// Swarm totals.
    pub totals: ViewTotals,
}

/// The world as the view's static layers describe it (sent once).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ViewStatic {
    /// Scenario seed.
    pub seed: u64,
    /// Terrain difficulty.
    pub difficulty: u8,
    /// The map's side, metres (the map spans -side/2..side/2 both ways).
    pub side_m: f64,
    /// The station, ENU m (east, north).
    pub station: [f64; 2],
    /// The service radius around the station, m.
    pub service_radius_m: f64,
    /// Drones.
    pub drones: usize,
    /// The radio on (MAC) or off (MA).
    pub radio: bool,
    /// Radio range, m.
    pub radio_range_m: f64,
    /// Neighbours heard.
    pub neighbours: usize,
    /// Simulated seconds per decision step.
    pub dt_s: f64,
}

impl ViewStatic {
    /// The static description of `env`'s world.
    pub fn of(env: &Env) -> ViewStatic {
        let cfg = env.config();
        let w = env.world();
        ViewStatic {
            seed: cfg.world.seed,
            difficulty: cfg.world.difficulty,
            side_m: crate::world::terrain::MAP_SIZE_M,
            station: [w.station.pos_enu_m.x, w.station.pos_enu_m.y],
            service_radius_m: crate::world::STATION_SERVICE_RADIUS_M,
            drones: env.drones().len(),
            radio: cfg.radio.enabled,
            radio_range_m: cfg.radio.range_m,
            neighbours: cfg.radio.neighbours,
            dt_s: cfg.drones.decision_dt_s,
        }
    }
}

/// The radio's links among drones at `positions` (none with the radio off): (from, to,
/// carries a message) for each drone `to` that hears `from` by the radio's rule, the link
/// carrying a message when `holds(from)` (the sender holds a saved location).
pub fn radio_edges(
    cfg: &RadioConfig,
    positions: &[Vector3<f64>],
    holds: impl Fn(usize) -> bool,
) -> Vec<(u16, u16, bool)> {
    let mut edges = Vec::new();
    if !cfg.enabled {
        return edges;
    }
    let mut heard = Vec::new();
    for i in 0..positions.len() {
        radio::nearest_neighbours(positions, i, cfg.range_m, cfg.neighbours, &mut heard);
        // i hears j: the message goes from j to i.
        edges.extend(heard.iter().map(|&j| (j as u16, i as u16, holds(j))));
    }
    edges
}

impl ViewFrame {
    /// A frame of nothing (before the first).
    pub fn empty() -> ViewFrame {
        ViewFrame {
            step: 0,
            t: 0.0,
            drones: Vec::new(),
            edges: Vec::new(),
            drops: Arc::new(Vec::new()),
            totals: ViewTotals::default(),
        }
    }

    /// The view of `fleet` now; `previous` is the last frame taken, whose drop list is
    /// shared when no seed has been released since.
    pub fn of(fleet: &Fleet, previous: Option<&ViewFrame>) -> ViewFrame {
        let env = fleet.env();
        let counters = env.counters();
        let all_drops = env.drops();
        let drops = match previous {
            Some(p) if p.drops.len() == all_drops.len() => Arc::clone(&p.drops),
            Some(p) if p.drops.len() < all_drops.len() => {
                let mut v = Vec::clone(&p.drops);
                v.extend(all_drops[p.drops.len()..].iter().map(ViewDrop::of));
                Arc::new(v)
            }
            _ => Arc::new(all_drops.iter().map(ViewDrop::of).collect()),
        };
        let drones: Vec<ViewDrone> = env
            .drones()
            .iter()
            .zip(fleet.vehicles())
            .zip(counters)
            .map(|((d, v), c)| {
                let f = &d.flight;
                ViewDrone {
                    id: v.sysid(),
                    x: f.pos_enu_m.x as f32,
                    y: f.pos_enu_m.y as f32,
                    z: f.pos_enu_m.z as f32,
                    agl: d.agl_m as f32,
                    yaw: f.yaw_rad.to_degrees().rem_euclid(360.0) as f32,
                    speed: f.vel_enu_m_s.xy().norm() as f32,
                    climb: f.vel_enu_m_s.z as f32,
                    mode: v.mode_name(),
                    armed: v.armed(),
                    battery: d.battery_frac() as f32,
                    seed: d.has_seed,
                    memory: d.memory_enu_m.map(|m| [m.x as f32, m.y as f32]),
                    reward: c.cumulative_reward as f32,
                    drops: c.drops as u32,
                    recharges: c.recharges as u32,
                    down: d.depleted || d.wrecked,
                }
            })
            .collect();
        let positions: Vec<_> = env.drones().iter().map(|d| d.flight.pos_enu_m).collect();
        let edges = radio_edges(&env.config().radio, &positions, |j| {
            env.drones()[j].memory_enu_m.is_some()
        });
        let totals = ViewTotals {
            drops: drops.len() as u64,
            paying: drops.iter().filter(|d| d.value > 0.0).count() as u64,
            recharges: counters.iter().map(|c| c.recharges).sum(),
            out_of_energy: counters.iter().map(|c| c.out_of_energy).sum(),
            crashes: counters.iter().map(|c| c.crashes).sum(),
            reward: counters.iter().map(|c| c.cumulative_reward).sum(),
        };
        ViewFrame {
            step: env.step_count(),
            t: env.time().as_secs_f64(),
            drones,
            edges,
            drops,
            totals,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::config::{ScenarioConfig, WorldConfig};

    fn fleet(drones: usize) -> Fleet {
        let cfg = ScenarioConfig::of(WorldConfig::new(4, 3, 2.0), drones);
        Fleet::powered_up(Env::new(cfg).expect("env"), Default::default(), 0)
    }

    #[test]
    fn a_frame_shows_every_drone_and_the_radios_links() {
        let mut f = fleet(5);
        // Spread four drones along a line 150 m apart; the fifth far away.
        for (i, x) in [0.0, 150.0, 300.0, 450.0, -500.0].into_iter().enumerate() {
            f.env_mut().drone_mut(i).flight.pos_enu_m = Vector3::new(x, 0.0, 50.0);
        }
        f.env_mut().drone_mut(1).memory_enu_m = Some(Vector3::new(1.0, 2.0, 3.0));
        let v = ViewFrame::of(&f, None);
        assert_eq!(v.drones.len(), 5);
        assert_eq!(
            v.drones.iter().map(|d| d.id).collect::<Vec<_>>(),
            [1, 2, 3, 4, 5]
        );
        assert_eq!((v.drones[2].x, v.drones[2].z), (300.0, 50.0));
        assert_eq!(v.drones[0].mode, "STABILIZE");
        assert!(v.drones.iter().all(|d| d.seed && d.battery == 1.0));
        // Neighbours within 200 m: 0-1, 1-2, 2-3 both ways; the fifth hears nobody.
        let mut links: Vec<_> = v.edges.iter().map(|&(a, b, _)| (a, b)).collect();
        links.sort_unstable();
        assert_eq!(links, [(0, 1), (1, 0), (1, 2), (2, 1), (2, 3), (3, 2)]);
        // Only drone 1 holds a saved location: only its links carry a message.
        for &(from, _, msg) in &v.edges {
            assert_eq!(msg, from == 1);
        }
        assert_eq!(v.drones[1].memory, Some([1.0, 2.0]));
        assert!(v.drops.is_empty());
        // The next frame shares the drop list while no seed is released.
        let w = ViewFrame::of(&f, Some(&v));
        assert!(Arc::ptr_eq(&v.drops, &w.drops));
    }

    #[test]
    fn the_static_description_names_the_world() {
        let f = fleet(3);
        let s = ViewStatic::of(f.env());
        assert_eq!((s.seed, s.difficulty, s.drones), (4, 3, 3));
        assert_eq!(s.side_m, crate::world::terrain::MAP_SIZE_M);
        let st = f.env().world().station.pos_enu_m;
        assert_eq!(s.station, [st.x, st.y]);
        assert!(s.radio && s.neighbours == 3 && s.radio_range_m == 200.0);
    }
}
