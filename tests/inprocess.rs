//! The agent core flying the vehicle core over an in-memory MAVLink link (real frames,
//! no sockets, no processes): the scripted baseline bringing a swarm up, planting seeds and
//! coming home, step for step like SITL would.

use reforest::inprocess::Swarm;
use reforest_agent::core::Phase;
use reforest_agent::policy::ScriptedPolicy;
use reforest_sim::config::{ScenarioConfig, WorldConfig};

#[test]
fn scripted_swarm_comes_up_plants_and_returns_over_mavlink() {
    let mut cfg = ScenarioConfig {
        world: WorldConfig {
            seed: 23,
            difficulty: 5,
            cell_m: 1.0,
        },
        ..Default::default()
    };
    cfg.drones.count = 4;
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
        let mut cfg = ScenarioConfig {
            world: WorldConfig {
                seed: 5,
                difficulty: 4,
                cell_m: 2.0,
            },
            ..Default::default()
        };
        cfg.drones.count = 3;
        let mut swarm = Swarm::new(cfg, Box::new(ScriptedPolicy::default())).expect("valid");
        swarm.run(1500);
        (swarm.env().state_hash(), swarm.env().counters().to_vec())
    };
    let (a, ca) = run();
    let (b, cb) = run();
    assert_eq!(a, b, "same seed, same bits");
    assert_eq!(ca, cb);
}
