//! Generated worlds kept for the episodes that come back to them.
//!
//! Generating a world takes about 0.55 s on one core (the terrain's noise 0.34 s, the ground
//! cover 0.16 s, the station and the camera's texture 0.04 s). A training env of 64 worlds
//! on 2000-step episodes starts an episode on another seed every 31 steps, so generation alone
//! would cost about 30 us of CPU per agent-step, more than stepping the world. Every world a
//! run visits is on one of its seeds, so the run generates each seed's land once: later
//! episodes on that seed share the same [`World`], and a curriculum that moves the station
//! re-places only the station and the texture ([`World::with_station_clearance`]). What an
//! episode flies is bit for bit the world [`World::generate`] gives for its config.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex, PoisonError};

use reforest_sim::world::World;
use reforest_sim::world::config::WorldConfig;

/// Lands kept by default: every seed of the paper's 0..99 experiments, about 15 MB each
/// (heights, ground cover, the camera's texture pyramid on the 1 m grid).
pub const CACHED_WORLDS: usize = 128;

/// The seed, difficulty and grid of a world: everything its land depends on.
type LandKey = (u64, u8, u64);

fn land_key(cfg: &WorldConfig) -> LandKey {
    (cfg.seed, cfg.difficulty, cfg.cell_m.to_bits())
}

/// Worlds by land, each with the config it was last asked for, shared by the env's threads.
#[derive(Debug)]
pub struct WorldCache {
    capacity: usize,
    inner: Mutex<Inner>,
}

#[derive(Debug, Default)]
struct Inner {
    worlds: HashMap<LandKey, (WorldConfig, Arc<World>)>,
    /// Lands in the order they were first kept (the oldest goes first when full).
    order: VecDeque<LandKey>,
    counts: CacheCounts,
}

/// What the cache did, for tests and progress lines.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CacheCounts {
    /// Asked for a world it had, station and all.
    pub hits: u64,
    /// Had the land and placed the station for another clearance.
    pub moved: u64,
    /// Generated from nothing.
    pub generated: u64,
}

impl WorldCache {
    /// A cache that keeps up to `capacity` lands (at least one).
    pub fn new(capacity: usize) -> WorldCache {
        WorldCache {
            capacity: capacity.max(1),
            inner: Mutex::new(Inner::default()),
        }
    }

    /// The world of `cfg`, from the cache when its land is there. Generation happens outside
    /// the lock, so two threads may build the same world at once (the same bits; one is kept).
    pub fn get(&self, cfg: &WorldConfig) -> Arc<World> {
        let key = land_key(cfg);
        let cached = self.lock().worlds.get(&key).cloned();
        let world = match cached {
            Some((c, w)) if c == *cfg => {
                self.lock().counts.hits += 1;
                return w;
            }
            Some((_, w)) => {
                let moved = Arc::new(w.with_station_clearance(cfg.station_clearance_m));
                self.lock().counts.moved += 1;
                moved
            }
            None => {
                let generated = Arc::new(World::generate(cfg));
                self.lock().counts.generated += 1;
                generated
            }
        };
        let mut inner = self.lock();
        if inner
            .worlds
            .insert(key, (cfg.clone(), world.clone()))
            .is_none()
        {
            inner.order.push_back(key);
            while inner.order.len() > self.capacity {
                let oldest = inner.order.pop_front().expect("not empty");
                inner.worlds.remove(&oldest);
            }
        }
        world
    }

    /// What the cache has done so far.
    pub fn counts(&self) -> CacheCounts {
        self.lock().counts
    }

    /// Lands kept now.
    pub fn len(&self) -> usize {
        self.lock().worlds.len()
    }

    /// Whether it keeps none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        // A panic elsewhere cannot leave the map half-written: every change is one insert or
        // remove.
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(seed: u64, clearance_m: f64) -> WorldConfig {
        WorldConfig {
            station_clearance_m: clearance_m,
            ..WorldConfig::new(seed, 3, 4.0)
        }
    }

    #[test]
    fn a_land_is_generated_once_and_its_station_moved() {
        let cache = WorldCache::new(8);
        let first = cache.get(&cfg(3, 30.0));
        let again = cache.get(&cfg(3, 30.0));
        assert!(Arc::ptr_eq(&first, &again));
        let moved = cache.get(&cfg(3, 100.0));
        let fresh = World::generate(&cfg(3, 100.0));
        assert_eq!(moved.hash(), fresh.hash());
        assert_eq!(moved.station, fresh.station);
        assert_eq!(moved.texture, fresh.texture);
        assert_eq!(
            cache.counts(),
            CacheCounts {
                hits: 1,
                moved: 1,
                generated: 1
            }
        );
        // The land is kept once, with the station last asked for.
        assert_eq!(cache.len(), 1);
        assert!(Arc::ptr_eq(&moved, &cache.get(&cfg(3, 100.0))));
    }

    #[test]
    fn the_oldest_land_goes_first_when_full() {
        let cache = WorldCache::new(2);
        for seed in [1, 2, 3] {
            cache.get(&cfg(seed, 100.0));
        }
        assert_eq!(cache.len(), 2);
        cache.get(&cfg(1, 100.0));
        cache.get(&cfg(3, 100.0));
        let c = cache.counts();
        assert_eq!(
            (c.generated, c.hits),
            (4, 1),
            "seed 1 was dropped, seed 3 kept"
        );
    }
}
