//! Whole-swarm behaviour of the env: battery lifetimes, rewards through the real step,
//! station service, terminal handling, the radio network, and determinism.

use nalgebra::Vector3;
use reforest_sim::world::config::{RadioConfig, ScenarioConfig, WorldConfig};
use reforest_sim::world::env::{Action, BATTERY_FULL_UNITS, Env, Terminal, Tracks, steer_towards};
use reforest_sim::world::reward::{RETURN_REWARD_TOTAL, drop_reward, return_distance_m};
use reforest_sim::world::{STATION_SERVICE_RADIUS_M, World};

fn cfg(seed: u64, drones: usize) -> ScenarioConfig {
    ScenarioConfig::of(WorldConfig::new(seed, 5, 2.0), drones)
}

/// Puts drone `i` hovering-still on the ground at `(x, y)`.
fn park(env: &mut Env, i: usize, x: f64, y: f64) {
    let z = env.world().terrain.height_at(x, y);
    let d = env.drone_mut(i);
    d.flight.pos_enu_m = Vector3::new(x, y, z);
    d.flight.landed = true;
}

/// Steps until drone 0 reports a terminal event; returns (steps, event).
fn steps_until_terminal(env: &mut Env, max: usize) -> (usize, Option<Terminal>) {
    let n = env.drones().len();
    for k in 1..=max {
        let r = env.step(&vec![Action::default(); n]);
        if let Some(t) = r.drones[0].terminal {
            return (k, Some(t));
        }
    }
    (max, None)
}

#[test]
fn battery_lasts_1000_steps_with_a_seed_and_2000_without() {
    let mut env = Env::new(cfg(3, 1)).expect("env");
    park(&mut env, 0, 300.0, 300.0);
    assert_eq!(
        steps_until_terminal(&mut env, 5000),
        (1000, Some(Terminal::OutOfEnergy))
    );
    assert_eq!(env.counters()[0].out_of_energy, 1);
    // Respawned at the station, full and loaded.
    let d = &env.drones()[0];
    assert!(d.has_seed && d.battery_units == BATTERY_FULL_UNITS);
    let st = env.world().station.pos_enu_m;
    assert!((d.flight.pos_enu_m.xy() - st.xy()).norm() < STATION_SERVICE_RADIUS_M);

    park(&mut env, 0, 300.0, 300.0);
    env.drone_mut(0).has_seed = false;
    assert_eq!(
        steps_until_terminal(&mut env, 5000),
        (2000, Some(Terminal::OutOfEnergy))
    );
    // The battery term paid exactly the drain: -1.0 for each flat battery.
    assert!((env.counters()[0].battery_reward + 2.0).abs() < 1e-9);
}

#[test]
fn without_respawn_a_depleted_drone_is_forced_down_and_stays_down() {
    let mut c = cfg(3, 1);
    c.episode.respawn = false;
    let mut env = Env::new(c).expect("env");
    let z0 = env.world().terrain.height_at(200.0, 200.0);
    {
        let d = env.drone_mut(0);
        d.flight.pos_enu_m = Vector3::new(200.0, 200.0, z0 + 20.0);
        d.flight.landed = false;
        d.battery_units = 10;
    }
    let climb = Action {
        climb: 1.0,
        forward: 1.0,
        ..Action::default()
    };
    let mut events = Vec::new();
    for _ in 0..400 {
        let r = env.step(&[climb]);
        events.push((r.drones[0].terminal, r.drones[0].touched_down));
    }
    assert_eq!(
        events.iter().filter(|e| e.0.is_some()).count(),
        1,
        "one terminal event"
    );
    assert!(
        events.iter().any(|e| e.1),
        "touched down gently, not crashed"
    );
    let d = &env.drones()[0];
    assert!(d.depleted && d.flight.landed && d.battery_units == 0);
    assert_eq!(env.counters()[0].crashes, 0);
    assert_eq!(env.counters()[0].out_of_energy, 1);
}

/// A spot within `lo..hi` metres of the nearest tree and at least `far` from the station.
fn spot_near_trees(world: &World, lo: f64, hi: f64, far: f64) -> (f64, f64) {
    let st = world.station.pos_enu_m;
    for iy in (-560..560).step_by(3) {
        for ix in (-560..560).step_by(3) {
            let (x, y) = (f64::from(ix), f64::from(iy));
            let d = world.trees.nearest_distance_m(x, y);
            if d >= lo && d <= hi && (x - st.x).hypot(y - st.y) >= far {
                return (x, y);
            }
        }
    }
    panic!("no spot {lo}..{hi} m from trees");
}

/// One drone on world 23, parked on the ground 5-20 m from trees and at least 200 m from
/// the station, where a drop plants; with its world and spot.
fn parked_where_a_drop_plants() -> (Env, std::sync::Arc<World>, f64, f64) {
    let mut env = Env::new(cfg(23, 1)).expect("env");
    let world = env.world().clone();
    let (x, y) = spot_near_trees(&world, 5.0, 20.0, 200.0);
    park(&mut env, 0, x, y);
    (env, world, x, y)
}

#[test]
fn a_planting_pays_the_drop_reward_then_exactly_twenty_for_the_return() {
    let (mut env, world, x, y) = parked_where_a_drop_plants();
    let st = world.station.pos_enu_m;
    let r = env.step(&[Action {
        drop_seed: true,
        ..Action::default()
    }]);
    let want = drop_reward(
        world.trees.nearest_distance_m(x, y),
        (Vector3::new(x, y, 0.0).xy() - st.xy()).norm(),
    );
    assert!(want.total() > 15.0);
    assert!(
        (r.drones[0].reward - (want.total() - 0.0005)).abs() < 1e-12,
        "drop reward minus the drain: it flies this step without the seed"
    );
    assert!(r.drones[0].dropped);
    let c = &env.counters()[0];
    assert_eq!(c.drops, 1);
    assert_eq!(c.drop_proximity_reward, want.proximity);
    assert_eq!(c.drop_tree_distances_m.len(), 1);
    assert_eq!(
        env.drops()[0].pos_enu_m.z,
        world.terrain.height_at(x, y),
        "the seed lands on the ground"
    );

    // Fly home at 25 m, then descend onto the pad.
    let mut serviced_at = None;
    for k in 0..3000 {
        let d = &env.drones()[0];
        let home = (d.flight.pos_enu_m.xy() - st.xy()).norm() < 2.0;
        let mut a = steer_towards(d, st, if home { 0.0 } else { 25.0 });
        if home {
            a.climb = if d.agl_m > 4.0 { -0.6 } else { -0.15 };
        }
        let r = env.step(&[a]);
        assert!(r.drones[0].terminal.is_none(), "no crash on the way home");
        if r.drones[0].serviced {
            serviced_at = Some(k);
            break;
        }
    }
    assert!(serviced_at.is_some(), "got home");
    let c = &env.counters()[0];
    assert!(
        (c.return_reward - RETURN_REWARD_TOTAL).abs() < 1e-9,
        "return paid {}",
        c.return_reward
    );
    assert_eq!(c.recharges, 1);
    let d = &env.drones()[0];
    assert!(d.has_seed && d.battery_units == BATTERY_FULL_UNITS);
    let total =
        c.drop_proximity_reward + c.distance_bonus_reward + c.return_reward + c.battery_reward;
    assert!(
        (c.cumulative_reward - total).abs() < 1e-9,
        "the counters add up"
    );
}

#[test]
fn the_return_pays_progress_along_the_straight_line_to_the_pad_so_the_descent_counts() {
    let (mut env, world, _, _) = parked_where_a_drop_plants();
    let st = world.station.pos_enu_m;
    let start = return_distance_m(env.drones()[0].flight.pos_enu_m, st);
    env.step(&[Action {
        drop_seed: true,
        ..Action::default()
    }]);
    assert!(env.counters()[0].drops == 1 && start > 200.0);

    // Home high: 60 m over the pad, where a horizontal measure would have paid nearly all.
    let mut best = start;
    for _ in 0..3000 {
        let d = &env.drones()[0];
        if (d.flight.pos_enu_m.xy() - st.xy()).norm() < 2.0 && (d.agl_m - 60.0).abs() < 1.0 {
            break;
        }
        let r = env.step(&[steer_towards(d, st, 60.0)]);
        assert!(r.drones[0].terminal.is_none() && !r.drones[0].serviced);
        best = best.min(return_distance_m(env.drones()[0].flight.pos_enu_m, st));
    }
    let d = &env.drones()[0];
    assert!(
        (d.flight.pos_enu_m.xy() - st.xy()).norm() < 2.0,
        "over the pad"
    );
    let paid = env.counters()[0].return_reward;
    assert!(
        (paid - RETURN_REWARD_TOTAL * (1.0 - best / start)).abs() < 1e-9,
        "paid {paid} for the closest approach {best} m of {start} m"
    );
    assert!(
        best > 55.0 && paid < RETURN_REWARD_TOTAL * (1.0 - 50.0 / start),
        "60 m up is not home: {paid} of {start} m"
    );

    // Straight down onto the pad: the descent pays, the service only the last metres.
    let mut before_service = paid;
    for _ in 0..2000 {
        let d = &env.drones()[0];
        let a = Action {
            climb: if d.agl_m > 4.0 { -0.6 } else { -0.15 },
            ..Action::default()
        };
        if env.step(&[a]).drones[0].serviced {
            break;
        }
        before_service = env.counters()[0].return_reward;
    }
    let c = &env.counters()[0];
    assert_eq!(c.recharges, 1, "serviced on the pad");
    assert!((c.return_reward - RETURN_REWARD_TOTAL).abs() < 1e-9);
    let left = RETURN_REWARD_TOTAL - paid;
    assert!(
        before_service - paid > 0.8 * left,
        "the descent paid {} of the {left} left",
        before_service - paid
    );
}

#[test]
fn a_worthless_drop_arms_no_return_reward() {
    let mut env = Env::new(cfg(23, 1)).expect("env");
    // Dropping on the pad: f(d) = 0 (no tree within 100 m), serviced at once, nothing paid.
    let r = env.step(&[Action {
        drop_seed: true,
        ..Action::default()
    }]);
    assert!(r.drones[0].dropped && r.drones[0].serviced);
    assert!(
        (r.drones[0].reward + 0.0005).abs() < 1e-12,
        "only the battery term"
    );
    assert_eq!(env.counters()[0].return_reward, 0.0);
}

#[test]
fn full_speed_into_the_ground_is_a_crash_and_respawns() {
    let mut env = Env::new(cfg(5, 1)).expect("env");
    let z = env.world().terrain.height_at(100.0, 100.0);
    {
        let d = env.drone_mut(0);
        d.flight.pos_enu_m = Vector3::new(100.0, 100.0, z + 30.0);
        d.flight.landed = false;
    }
    let down = Action {
        climb: -1.0,
        ..Action::default()
    };
    let hit = (0..200).find_map(|_| env.step(&[down]).drones[0].terminal);
    assert_eq!(hit, Some(Terminal::Crashed));
    assert_eq!(env.counters()[0].crashes, 1);
    assert!(
        env.drones()[0].flight.landed && env.drones()[0].has_seed,
        "respawned on the pad"
    );
}

#[test]
fn ma_inbox_is_always_empty_and_mac_shares_saved_locations() {
    let run = |enabled: bool| {
        let mut c = cfg(7, 4);
        c.radio = RadioConfig {
            enabled,
            ..RadioConfig::default()
        };
        let mut env = Env::new(c).expect("env");
        let save = vec![
            Action {
                save_location: true,
                climb: 0.5,
                ..Action::default()
            };
            4
        ];
        let r = env.step(&save);
        r.inboxes.iter().map(Vec::len).collect::<Vec<_>>()
    };
    assert_eq!(run(false), vec![0, 0, 0, 0]);
    // Four drones on the pad: each hears the other three.
    assert_eq!(run(true), vec![3, 3, 3, 3]);
}

fn pattern(step: usize, i: usize) -> Action {
    // A deterministic, varied flight: climb out, weave, drop now and then.
    let t = step as f32 * 0.01 + i as f32;
    Action {
        forward: (t * 0.7).sin().abs(),
        yaw: (t * 1.3).sin(),
        climb: if step < 60 {
            1.0
        } else {
            (t * 0.5).cos() * 0.4
        },
        drop_seed: step % 211 == 100 + i,
        save_location: step % 97 == i,
    }
}

fn rollout_hash(seed: u64, steps: usize) -> (u64, u64) {
    let mut env = Env::new(cfg(seed, 10)).expect("env");
    let world_hash = env.world().hash();
    let mut acc = reforest_sim::world::hash::Fnv1a::default();
    for step in 0..steps {
        let actions: Vec<Action> = (0..10).map(|i| pattern(step, i)).collect();
        env.step(&actions);
        acc.u64(env.state_hash());
    }
    (world_hash, acc.finish())
}

#[test]
fn same_seed_same_bits_different_seed_different_world() {
    let a = rollout_hash(11, 1000);
    let b = rollout_hash(11, 1000);
    assert_eq!(
        a, b,
        "same (seed, difficulty): same world and same 1000-step rollout"
    );
    let c = rollout_hash(12, 1000);
    assert_ne!(a.0, c.0, "different seed, different world");
    assert_ne!(a.1, c.1, "different seed, different rollout");
    let d5 = World::generate(&WorldConfig::new(11, 5, 2.0)).hash();
    let d6 = World::generate(&WorldConfig::new(11, 6, 2.0)).hash();
    assert_ne!(d5, d6, "different difficulty, different world");
}

#[test]
fn pinned_fingerprints_catch_silent_changes() {
    // If a change to generation or physics is intended, update these and say so in the
    // commit: every trained policy and recorded result depends on them.
    let (world, rollout) = rollout_hash(23, 300);
    assert_eq!(
        world, 13_621_305_466_331_648_550,
        "world hash of (23, 5) at 2 m"
    );
    assert_eq!(
        rollout, 3_294_964_487_213_675_947,
        "rollout hash of (23, 5), 300 steps"
    );
}

#[test]
fn any_swarm_size_steps() {
    for n in [1usize, 2, 37] {
        let mut env = Env::new(cfg(1, n)).expect("env");
        for step in 0..50 {
            let actions: Vec<Action> = (0..n).map(|i| pattern(step, i)).collect();
            let r = env.step(&actions);
            assert_eq!(r.drones.len(), n);
            assert_eq!(r.frames.len(), n);
            assert!(r.inboxes.iter().all(|b| b.len() <= 3));
        }
    }
}

#[test]
fn reset_regenerates_the_world_and_restarts_reproducibly() {
    let mut env = Env::new(cfg(11, 3)).expect("env");
    let run = |env: &mut Env| {
        for step in 0..80 {
            let actions: Vec<Action> = (0..3).map(|i| pattern(step, i)).collect();
            let r = env.step(&actions);
            assert_eq!(r.states.len(), 3);
            assert_eq!(r.counters.len(), 3);
            assert!(r.drones.iter().all(|d| !d.done()));
        }
        env.state_hash()
    };
    let first = run(&mut env);
    let world_11 = env.world().hash();
    env.reset(12, 5).expect("valid");
    assert_ne!(env.world().hash(), world_11);
    assert_eq!(env.step_count(), 0);
    env.reset(11, 5).expect("valid");
    assert_eq!(env.world().hash(), world_11);
    assert!(
        env.counters()
            .iter()
            .all(|c| c.drops == 0 && c.cumulative_reward == 0.0)
    );
    assert_eq!(run(&mut env), first, "same seed after a reset: same bits");
    let err = env.reset(11, 11).expect_err("difficulty 11");
    assert!(err.to_string().contains("world.difficulty = 11"), "{err}");
    assert_eq!(
        env.world().hash(),
        world_11,
        "a refused reset changes nothing"
    );
}

#[test]
fn tracks_sample_every_drone_on_the_step_grid() {
    let mut env = Env::new(cfg(5, 2)).expect("env");
    let mut tracks = Tracks::new(2, 3);
    tracks.record(&env); // step 0: on the grid
    let mut at_grid = vec![env.drones()[1].flight.pos_enu_m];
    for step in 1..=7 {
        env.step(&[pattern(step, 0), pattern(step, 1)]);
        tracks.record(&env);
        if step % 3 == 0 {
            at_grid.push(env.drones()[1].flight.pos_enu_m);
        }
    }
    // Steps 0, 3 and 6, for each drone; the flying drone's samples are where it was then.
    assert_eq!(tracks.paths().len(), 2);
    assert!(tracks.paths().iter().all(|p| p.len() == 3));
    assert_eq!(tracks.paths()[1], at_grid);
    assert!(at_grid[0] != at_grid[2], "the drone moved: {at_grid:?}");
}

#[test]
fn explored_area_is_sampled_every_fifth_step() {
    use reforest_sim::world::env::COVERAGE_EVERY_STEPS;
    let mut env = Env::new(cfg(5, 1)).expect("env");
    let climb = 12 * COVERAGE_EVERY_STEPS as usize; // up from the pad first, the camera wide
    for step in 0..climb {
        env.step(&[pattern(step, 0)]);
    }
    let mut seen = vec![env.coverage().area_m2()];
    for step in climb..climb + 4 * COVERAGE_EVERY_STEPS as usize {
        env.step(&[pattern(step, 0)]);
        seen.push(env.coverage().area_m2());
    }
    // seen[k] is the area after step climb + k - 1: it can grow only at a step on the
    // sampling grid, that is at k = 1, 6, 11, ...
    for (k, w) in seen.windows(2).enumerate() {
        let on_grid = k as u64 % COVERAGE_EVERY_STEPS == 0;
        if !on_grid {
            assert_eq!(
                w[0],
                w[1],
                "grew off the grid at step {}: {seen:?}",
                climb + k
            );
        }
    }
    assert!(seen[0] > 0.0);
    assert!(
        seen.last() > seen.first(),
        "a flying drone sees new ground: {seen:?}"
    );
}
