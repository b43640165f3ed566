//! Policies ML-Agents' own exporter wrote (`agent/tests/fixtures/mlagents/`) fly the swarm on
//! the default backend: deterministically, and sampled with draws that repeat from the seed,
//! batched or one policy per drone; `reforest model inspect` tells what a file is when it does
//! not fit. (Batched and per-drone runs draw the same noise, but tract's sums differ in the
//! last bits between batch sizes, so their flights are not compared bit for bit.)

mod common;

use std::path::{Path, PathBuf};

use common::{json_of, output, reforest, text};
use reforest::inprocess::Swarm;
use reforest_agent::onnx_policy::{Actions, Backend, OnnxPolicy};
use reforest_agent::policy::Policy;
use reforest_sim::world::config::ScenarioConfig;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("agent/tests/fixtures/mlagents")
        .join(name)
}

fn policy(name: &str, actions: Actions) -> Box<dyn Policy> {
    Box::new(
        OnnxPolicy::load(&fixture(name), Backend::Tract, actions)
            .unwrap_or_else(|e| panic!("{name}: {e}")),
    )
}

/// Flies `make()` on seed 3 with 3 drones for 400 steps; the per-drone counters, as text
/// (every field, bit for bit), and how far the drones ended from the station, summed.
fn fly(per_drone: bool, make: &dyn Fn() -> Box<dyn Policy>) -> (String, f64) {
    let mut cfg = ScenarioConfig::default();
    cfg.world.seed = 3;
    cfg.drones.count = 3;
    let mut swarm = if per_drone {
        Swarm::per_drone(cfg, (0..3).map(|_| make()).collect())
    } else {
        Swarm::new(cfg, make())
    }
    .expect("valid");
    swarm.run(400);
    let counters = format!("{:?}", swarm.env().counters());
    let home = swarm.env().world().station.pos_enu_m;
    let away: f64 = swarm
        .env()
        .drones()
        .iter()
        .map(|d| (d.flight.pos_enu_m - home).xy().norm())
        .sum();
    (counters, away)
}

#[test]
fn ml_agents_exports_fly_and_sampled_flights_repeat_from_the_seed() {
    for name in [
        "resnet_hybrid_lstm.onnx",
        "match3_hybrid.onnx",
        "legacy_v3_nodet.onnx",
    ] {
        let det = fly(false, &|| policy(name, Actions::Deterministic));
        let sampled = || policy(name, Actions::Sampled { seed: 3 });
        let a = fly(false, &sampled);
        assert!(a.1 > 1.0, "{name}: the drones left the station ({} m)", a.1);
        assert_eq!(a, fly(false, &sampled), "{name}: a sampled flight repeats");
        assert_ne!(a.0, det.0, "{name}: sampling changes the flight");
        let per_drone = fly(true, &sampled);
        assert_eq!(
            per_drone,
            fly(true, &sampled),
            "{name}: one policy per drone repeats too"
        );
        let other = fly(false, &|| policy(name, Actions::Sampled { seed: 4 }));
        assert_ne!(a.0, other.0, "{name}: another seed, another flight");
    }
}

fn inspect(file: &Path) -> (bool, String, String) {
    let out = output(reforest().args(["model", "inspect"]).arg(file));
    (out.status.success(), text(&out.stdout), text(&out.stderr))
}

#[test]
fn inspect_prints_any_ml_agents_interface_and_says_why_it_does_not_fit() {
    let (ok, out, err) = inspect(&fixture("3dball_like.onnx"));
    assert!(!ok, "a 3DBall-like model fits no layout");
    assert!(
        out.contains("obs_0") && out.contains("[batch,8]") && out.contains("continuous_actions"),
        "the declared interface is printed: {out}"
    );
    assert!(out.contains("RandomNormalLike"), "{out}");
    assert!(
        err.contains("does not fit an observation layout")
            && err.contains("paper-v1 [B,30], paper-v2 [B,48]")
            && err.contains("obs_0"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "one sentence: {err}");

    let (ok, _, err) = inspect(&fixture("legacy_v1.onnx"));
    assert!(!ok);
    assert!(
        err.contains("ML-Agents 1.x export") && err.contains("`action`"),
        "{err}"
    );

    let (ok, out, err) = inspect(&fixture("resnet_hybrid_lstm.onnx"));
    assert!(ok, "{err}");
    assert!(
        out.contains("Multinomial") && out.contains("fits observation layout paper-v1"),
        "{out}"
    );
}

/// `reforest eval --stochastic` on an ML-Agents export, the default backend: every run is
/// flown, and the same command gives the same figures, bit for bit.
#[test]
fn a_sampled_eval_of_a_real_export_repeats() {
    let eval = || {
        json_of(
            reforest()
                .args([
                    "eval", "--drones", "2", "--steps", "300", "--runs", "2", "--json",
                ])
                .arg("--model")
                .arg(fixture("match3_hybrid.onnx"))
                .arg("--stochastic"),
        )
    };
    let a = eval();
    assert_eq!(a["runs"], 2, "a sampled policy flies every run: {a}");
    let explored = &a["per_episode"]["explored area (km2)"]["mean"];
    assert!(
        explored.as_f64().is_some_and(|km2| km2 > 0.0),
        "the drones flew: {a}"
    );
    assert_eq!(
        a["per_episode"],
        eval()["per_episode"],
        "the same draws, the same figures"
    );
}
