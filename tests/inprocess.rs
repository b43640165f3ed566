//! The agent core flying the vehicle core over an in-memory MAVLink link (real frames,
//! no sockets, no processes): the scripted baseline bringing a swarm up, planting seeds and
//! coming home, step for step like SITL would.

use reforest::inprocess::Swarm;
use reforest_agent::core::Phase;
use reforest_agent::policy::ScriptedPolicy;
use reforest_sim::world::config::{ScenarioConfig, WorldConfig};

/// A scenario of `drones` on the world `(seed, difficulty)` with a `cell_m` terrain grid.
fn scenario(seed: u64, difficulty: u8, cell_m: f64, drones: usize) -> ScenarioConfig {
    let mut cfg = ScenarioConfig {
        world: WorldConfig::new(seed, difficulty, cell_m),
        ..Default::default()
    };
    cfg.drones.count = drones;
    cfg
}

#[test]
fn scripted_swarm_comes_up_plants_and_returns_over_mavlink() {
    let cfg = scenario(23, 5, 1.0, 4);
    let mut swarm = Swarm::new(cfg, Box::new(ScriptedPolicy::default())).expect("valid");
    swarm.run(4000);
    let c = swarm.env().counters();
    let drops: u64 = c.iter().map(|c| c.drops).sum();
    let planted: f64 = c.iter().map(|c| c.drop_proximity_reward).sum();
    let recharges: u64 = c.iter().map(|c| c.recharges).sum();
    let crashes: u64 = c.iter().map(|c| c.crashes).sum();
    assert!(
        swarm.agents().iter().all(|a| a.stats.takeoffs >= 1),
        "every drone took off"
    );
    assert!(drops >= 4, "the scripted baseline drops seeds: {drops}");
    assert!(planted > 0.0, "some drops are worth something");
    assert!(
        recharges >= 1,
        "and it comes home to be serviced: {recharges}"
    );
    assert_eq!(crashes, 0);
    assert!(swarm.agents().iter().any(|a| a.phase() == Phase::Flying));
}

#[test]
fn in_process_runs_are_deterministic() {
    let run = || {
        let cfg = scenario(5, 4, 2.0, 3);
        let mut swarm = Swarm::new(cfg, Box::new(ScriptedPolicy::default())).expect("valid");
        swarm.run(1500);
        (swarm.env().state_hash(), swarm.env().counters().to_vec())
    };
    let (a, ca) = run();
    let (b, cb) = run();
    assert_eq!(a, b, "same seed, same bits");
    assert_eq!(ca, cb);
}

#[test]
fn a_restarted_swarm_flies_its_next_episode_as_a_fresh_one_and_explores() {
    let cfg = || scenario(9, 5, 2.0, 3);
    let mut fresh = Swarm::new(cfg(), Box::new(ScriptedPolicy::default())).expect("valid");
    fresh.run(800);
    let mut reused = Swarm::new(cfg(), Box::new(ScriptedPolicy::default())).expect("valid");
    reused.run(300);
    let first_area = reused.env().coverage().area_m2();
    assert!(
        first_area > 0.0,
        "flying drones see ground: the explored area grows"
    );
    reused.run(200);
    assert!(
        reused.env().coverage().area_m2() >= first_area,
        "and never shrinks"
    );
    reused.restart();
    assert_eq!(
        reused.env().coverage().cells(),
        0,
        "a new episode has seen nothing"
    );
    assert!(reused.env().counters().iter().all(|c| c.drops == 0));
    reused.run(800);
    assert_eq!(
        reused.env().state_hash(),
        fresh.env().state_hash(),
        "the episode after a restart is bit for bit a fresh swarm's"
    );
    assert_eq!(reused.env().counters(), fresh.env().counters());
    assert_eq!(reused.env().coverage(), fresh.env().coverage());
}
