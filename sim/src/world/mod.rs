//! The pure world core: everything the paper's world is, with no I/O, no clock and no async
//! runtime (this is what the Python training module links).
//!
//! - [`config`] — [`ScenarioConfig`](config::ScenarioConfig): TOML with defaults, validated
//!   with errors naming field, value and range.
//! - [`terrain`] — fractal-noise height field, difficulty relief and valley, bilinear queries.
//! - [`forest`] — fertility mask, tree placement, nearest-tree spatial index.
//! - this module — one generated [`World`]: terrain, ground cover, trees, station, camera
//!   texture.
//! - [`reward`] — the reward terms as pure functions.
//! - [`flight`] — multirotor point mass under a cascaded PID layer, ground and fence contact.
//! - [`camera`] — the 16 x 16 downward camera over a precomputed mip pyramid.
//! - [`coverage`] — which ground the cameras have seen.
//! - [`radio`] — the radio medium (k-nearest neighbours, loss, latency).
//! - [`env`](mod@env) — [`Env`](env::Env): reset and step N drones, counters, terminal events.
//! - [`hash`] — fixed FNV-1a fingerprints and seed streams.
//!
//! The static world of one scenario (terrain, ground cover, forest, drone station, and the
//! camera's precomputed texture) is generated once per `(seed, difficulty)`, then shared.

pub mod camera;
pub mod config;
pub mod coverage;
pub mod env;
pub mod flight;
pub mod forest;
pub mod hash;
pub mod radio;
pub mod reward;
pub mod terrain;

use nalgebra::Vector3;

use crate::world::camera::GroundTexture;
use crate::world::config::WorldConfig;
use crate::world::forest::{Ground, TreeIndex};
use crate::world::hash::Fnv1a;
use crate::world::terrain::Terrain;

/// Horizontal radius of the station pad within which a drone is serviced, metres.
pub const STATION_SERVICE_RADIUS_M: f64 = 10.0;
/// A drone must be at most this high above the pad to be serviced, metres.
pub const STATION_SERVICE_MAX_AGL_M: f64 = 3.0;
/// The station stands at least this far from any tree, metres: farther than the 75 m where
/// a drop stops being worth anything, so no planting is possible from the pad itself.
pub const STATION_TREE_CLEARANCE_M: f64 = 100.0;
/// The ground within this radius of the station must be flatter than [`STATION_MAX_SLOPE_DEG`].
pub const STATION_PAD_RADIUS_M: f64 = 15.0;
/// Steepest pad slope allowed, degrees.
pub const STATION_MAX_SLOPE_DEG: f64 = 6.0;

/// The drone station: spawn point, seed pick-up and charger.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Station {
    /// Centre of the pad on the ground (east, north, up), metres.
    pub pos_enu_m: Vector3<f64>,
}

/// One generated scenario world.
#[derive(Debug, Clone)]
pub struct World {
    /// Scenario seed.
    pub seed: u64,
    /// Difficulty 1..10.
    pub difficulty: u8,
    /// Height field.
    pub terrain: Terrain,
    /// Ground cover per terrain sample (canopy painted over fertile ground).
    pub ground: Vec<Ground>,
    /// Tree positions and the nearest-tree index.
    pub trees: TreeIndex,
    /// The drone station.
    pub station: Station,
    /// What the downward camera sees, precomputed as a mip pyramid.
    pub texture: GroundTexture,
}

impl World {
    /// Generates the world of `cfg`; the same config gives the same bits on every machine.
    pub fn generate(cfg: &WorldConfig) -> World {
        let terrain = Terrain::generate(cfg.seed, cfg.difficulty, cfg.cell_m);
        let mut ground = forest::fertility_mask(&terrain, cfg.seed);
        let tree_list = forest::place_trees(&terrain, &ground, cfg.seed);
        let trees = TreeIndex::new(&tree_list);
        paint_canopy(&terrain, &mut ground, &tree_list);
        let station = place_station(&terrain, &trees, cfg.station_clearance_m);
        let texture = GroundTexture::new(&terrain, &ground, &station);
        World {
            seed: cfg.seed,
            difficulty: cfg.difficulty,
            terrain,
            ground,
            trees,
            station,
            texture,
        }
    }

    /// This world's land (terrain, ground cover, trees) with the station placed for another
    /// `clearance_m`: bit for bit what [`World::generate`] gives for the same seed,
    /// difficulty and grid at that clearance, in a tenth of the time (the land is 90 % of
    /// the work), for a curriculum that moves the station between episodes.
    pub fn with_station_clearance(&self, clearance_m: f64) -> World {
        let station = place_station(&self.terrain, &self.trees, clearance_m);
        let texture = GroundTexture::new(&self.terrain, &self.ground, &station);
        World {
            seed: self.seed,
            difficulty: self.difficulty,
            terrain: self.terrain.clone(),
            ground: self.ground.clone(),
            trees: self.trees.clone(),
            station,
            texture,
        }
    }

    /// Ground cover at `(x, y)` (nearest terrain sample).
    pub fn ground_at(&self, x_m: f64, y_m: f64) -> Ground {
        let t = &self.terrain;
        let n = t.samples_per_side();
        let ix = (((x_m + crate::world::terrain::HALF_MAP_M) / t.cell_m())
            .round()
            .max(0.0) as usize)
            .min(n - 1);
        let iy = (((y_m + crate::world::terrain::HALF_MAP_M) / t.cell_m())
            .round()
            .max(0.0) as usize)
            .min(n - 1);
        self.ground[iy * n + ix]
    }

    /// Reforestation value of dropping a seed at `(x, y)`: `f(d)` of the nearest tree.
    pub fn reforestation_value_at(&self, x_m: f64, y_m: f64) -> f64 {
        crate::world::reward::reforestation_value(self.trees.nearest_within_m(
            x_m,
            y_m,
            crate::world::reward::VALUE_FAR_M,
        ))
    }

    /// Fingerprint of everything generated: heights, ground, trees, station.
    pub fn hash(&self) -> u64 {
        let mut h = Fnv1a::default();
        h.u64(self.seed);
        h.u64(u64::from(self.difficulty));
        for &v in self.terrain.samples() {
            h.f32(v);
        }
        let ground: Vec<u8> = self.ground.iter().map(|&g| g as u8).collect();
        h.bytes(&ground);
        for p in self.trees.trees() {
            h.f64(p[0]);
            h.f64(p[1]);
        }
        for v in self.station.pos_enu_m.iter() {
            h.f64(*v);
        }
        h.finish()
    }
}

/// Marks the terrain samples under each tree's canopy.
fn paint_canopy(terrain: &Terrain, ground: &mut [Ground], trees: &[[f64; 2]]) {
    let n = terrain.samples_per_side() as i64;
    let cell = terrain.cell_m();
    let r = forest::CANOPY_RADIUS_M;
    let reach = (r / cell).ceil() as i64;
    for p in trees {
        let cx = ((p[0] + crate::world::terrain::HALF_MAP_M) / cell).round() as i64;
        let cy = ((p[1] + crate::world::terrain::HALF_MAP_M) / cell).round() as i64;
        for iy in (cy - reach).max(0)..=(cy + reach).min(n - 1) {
            for ix in (cx - reach).max(0)..=(cx + reach).min(n - 1) {
                let (x, y) = terrain.vertex_pos_m(ix as usize, iy as usize);
                if (x - p[0]).powi(2) + (y - p[1]).powi(2) <= r * r {
                    ground[(iy * n + ix) as usize] = Ground::Canopy;
                }
            }
        }
    }
}

/// Station rule: on a 10 m grid within 450 m of the map centre, the candidates whose pad
/// (15 m radius) is flatter than 6 degrees and that are at least `clearance_m` (the paper's
/// world: [`STATION_TREE_CLEARANCE_M`]) from every tree; of
/// those, the one nearest the map centre (ties: the first in row-major order from the
/// south-west). If no candidate qualifies, the flattest tree-free one; failing that, the
/// flattest of all.
pub fn place_station(terrain: &Terrain, trees: &TreeIndex, clearance_m: f64) -> Station {
    const GRID_M: f64 = 10.0;
    const MAX_FROM_CENTRE_M: f64 = 450.0;
    let max_grad = libm::tan(STATION_MAX_SLOPE_DEG.to_radians());
    let steps = (MAX_FROM_CENTRE_M / GRID_M) as i64;
    // (key, x, y): lower key wins.
    let mut best_ok: Option<(f64, f64, f64)> = None;
    let mut best_clear: Option<(f64, f64, f64)> = None;
    let mut best_any: Option<(f64, f64, f64)> = None;
    let better = |slot: &Option<(f64, f64, f64)>, key: f64| slot.is_none_or(|(k, _, _)| key < k);
    for iy in -steps..=steps {
        for ix in -steps..=steps {
            let (x, y) = (ix as f64 * GRID_M, iy as f64 * GRID_M);
            let r = (x * x + y * y).sqrt();
            if r > MAX_FROM_CENTRE_M {
                continue;
            }
            let slope = pad_gradient(terrain, x, y);
            let clear = trees.nearest_within_m(x, y, clearance_m) == f64::INFINITY;
            if clear && slope <= max_grad && better(&best_ok, r) {
                best_ok = Some((r, x, y));
            }
            if clear && better(&best_clear, slope) {
                best_clear = Some((slope, x, y));
            }
            if better(&best_any, slope) {
                best_any = Some((slope, x, y));
            }
        }
    }
    let (_, x, y) = best_ok
        .or(best_clear)
        .or(best_any)
        .unwrap_or((0.0, 0.0, 0.0));
    Station {
        pos_enu_m: Vector3::new(x, y, terrain.height_at(x, y)),
    }
}

/// Steepest height gradient between the pad centre and 8 points on its rim.
fn pad_gradient(terrain: &Terrain, x: f64, y: f64) -> f64 {
    let h0 = terrain.height_at(x, y);
    let r = STATION_PAD_RADIUS_M;
    let d = r * std::f64::consts::FRAC_1_SQRT_2;
    [
        (r, 0.0),
        (-r, 0.0),
        (0.0, r),
        (0.0, -r),
        (d, d),
        (d, -d),
        (-d, d),
        (-d, -d),
    ]
    .iter()
    .map(|(dx, dy)| (terrain.height_at(x + dx, y + dy) - h0).abs() / r)
    .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn station_is_on_flat_open_ground() {
        for seed in [0u64, 23, 111] {
            let w = World::generate(&WorldConfig::new(seed, 5, 2.0));
            let s = w.station.pos_enu_m;
            assert!(
                pad_gradient(&w.terrain, s.x, s.y) <= libm::tan(STATION_MAX_SLOPE_DEG.to_radians()),
                "seed {seed}"
            );
            assert!(
                w.trees.nearest_distance_m(s.x, s.y) >= STATION_TREE_CLEARANCE_M,
                "seed {seed}"
            );
            assert_eq!(s.z, w.terrain.height_at(s.x, s.y));
        }
    }

    #[test]
    fn moving_the_station_is_generating_at_that_clearance() {
        let near = WorldConfig {
            station_clearance_m: 30.0,
            ..WorldConfig::new(23, 5, 2.0)
        };
        let far = WorldConfig {
            station_clearance_m: STATION_TREE_CLEARANCE_M,
            ..near.clone()
        };
        let moved = World::generate(&near).with_station_clearance(far.station_clearance_m);
        let generated = World::generate(&far);
        assert_ne!(World::generate(&near).station, generated.station);
        assert_eq!(moved.hash(), generated.hash());
        assert_eq!(moved.station, generated.station);
        assert_eq!(moved.texture, generated.texture);
    }
}
