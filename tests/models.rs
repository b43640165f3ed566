//! The bundled policies in models/: every one loads on the built-in backend, fits the
//! observation layout the agent builds, has its card, and the default one plants seeds.

mod common;

use std::path::PathBuf;

use common::{json_of, reforest};

use reforest::inprocess::Swarm;
use reforest_agent::onnx_policy::{Actions, Backend, OnnxPolicy};
use reforest_agent::policy::Policy;
use reforest_sim::world::config::ScenarioConfig;

/// The paper's four experiments, as bundled.
const BUNDLED: [&str; 4] = ["ma_0", "ma_0-99", "mac_0", "mac_0-99"];

fn model(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("models")
        .join(format!("{name}.onnx"))
}

#[test]
fn every_bundled_model_loads_fits_the_paper_v2_layout_and_learnt_from_the_reward_alone() {
    for name in BUNDLED {
        let path = model(name);
        let policy = OnnxPolicy::load(&path, Backend::Tract, Actions::Deterministic)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let i = policy.interface();
        assert_eq!(i.camera.shape[1..], [1, 16, 16], "{name}: camera");
        assert_eq!(
            i.vector.shape[1..],
            [48],
            "{name}: the 48-value paper-v2 vector (each neighbour's message apart)"
        );
        assert_eq!(i.continuous_actions, 3, "{name}: forward, yaw, climb");
        assert_eq!(
            i.discrete_branches,
            [2, 2],
            "{name}: drop seed, save location"
        );
        assert_eq!(i.memory_size, 0, "{name}: no recurrent memory");
        assert!(
            i.continuous.is_some() && i.discrete.is_some(),
            "{name}: sampled outputs for --stochastic"
        );
        // Sampling works on the built-in backend too.
        OnnxPolicy::load(&path, Backend::Tract, Actions::Sampled { seed: 1 })
            .unwrap_or_else(|e| panic!("{name} --stochastic: {e}"));

        let card = path.with_extension("card.json");
        let text =
            std::fs::read_to_string(&card).unwrap_or_else(|e| panic!("{}: {e}", card.display()));
        let card: serde_json::Value = serde_json::from_str(&text).expect("card is JSON");
        assert_eq!(card["experiment"], name, "{}", card);
        assert_eq!(card["layout"], "paper-v2");
        // PPO from the reward alone (issue 16): no cloning, no kickstarting, and so flown
        // sampled: its drops are never the mode.
        assert_eq!(card["teacher"], serde_json::Value::Null, "{name}: {card}");
        assert_eq!(card["config"]["bc_steps"], 0, "{name}");
        assert_eq!(card["config"]["kickstart"], 0.0, "{name}");
        assert_eq!(card["actions"], "sampled", "{name}");
        assert!(
            card["agent_steps"].as_u64().unwrap_or(0) >= 1_000_000,
            "{name}: {card}"
        );
        assert!(card["command"].as_str().unwrap_or("").contains(name));
        let comm = name.starts_with("mac");
        assert_eq!(
            card["communication"], comm,
            "{name}: MAC talks, MA does not"
        );
        let curve = path.with_extension("curve.png");
        assert!(curve.is_file(), "{}: the learning curve", curve.display());
    }
}

/// Flown as its card asks (sampled, the draws from the scenario seed).
#[test]
fn the_default_policy_flies_out_and_plants_on_the_unseen_seed() {
    let policy: Box<dyn Policy> = Box::new(
        OnnxPolicy::load(
            &model("mac_0-99"),
            Backend::Tract,
            Actions::Sampled { seed: 111 },
        )
        .expect("loads"),
    );
    let mut cfg = ScenarioConfig::default();
    cfg.world.seed = 111;
    // One evaluation episode of the paper's swarm: a learnt drone comes home about once in
    // two episodes, so fewer drones or a shorter flight might see none.
    cfg.drones.count = 10;
    let mut swarm = Swarm::new(cfg, policy).expect("valid");
    swarm.run(5000);
    let c = swarm.env().counters();
    let planted: f64 = c.iter().map(|c| c.drop_proximity_reward).sum();
    let recharges: u64 = c.iter().map(|c| c.recharges).sum();
    assert!(
        swarm.agents().iter().all(|a| a.stats.takeoffs >= 1),
        "every drone took off"
    );
    assert!(planted > 0.0, "seeds dropped near trees: {c:?}");
    assert!(recharges >= 1, "and it came home for another: {c:?}");
    assert_eq!(c.iter().map(|c| c.crashes).sum::<u64>(), 0);
}

/// The stored evaluations are what the bundled models fly today: the default model, flown
/// again on one of the worlds `models/eval_seeds100-109.json` keeps, with as many runs, gives
/// that file's figures for it bit for bit (its sampled actions draw from the scenario seed, so
/// a run repeats exactly). So a model, a world or a flight-stack change that moves the results
/// cannot land with stale tables (`tests/docs.rs` checks the tables against the files).
#[test]
fn a_bundled_model_flies_its_stored_figures_again() {
    let file = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/eval_seeds100-109.json");
    let stored: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&file).expect("stored results"))
            .expect("JSON");
    let name = "mac_0-99";
    let kept = stored["policies"]
        .as_array()
        .expect("policies")
        .iter()
        .find(|p| p["model"] == name)
        .unwrap_or_else(|| panic!("{} has no {name}", file.display()));
    let seed = &kept["per_seed"][0];
    let steps = kept["steps"].to_string();
    let runs = kept["runs"].to_string();
    let again = json_of(reforest().args([
        "eval",
        "--model",
        name,
        "--seed",
        &seed["seed"].to_string(),
        "--steps",
        &steps,
        "--runs",
        &runs,
        "--json",
    ]));
    let flown = &again["per_seed"][0];
    let figures = seed.as_object().expect("per-seed figures");
    assert!(figures.len() > 10, "{seed}");
    for (metric, want) in figures {
        assert_eq!(
            &flown[metric],
            want,
            "{name} on seed {}: {metric} is {} now, {want} in {}",
            seed["seed"],
            flown[metric],
            file.display()
        );
    }
}
