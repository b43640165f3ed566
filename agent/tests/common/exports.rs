//! Checks shared by the backends' test binaries (`ort` binds one backend per process) on the
//! files ML-Agents' own exporter wrote (`tests/fixtures/mlagents/`, made by
//! `scripts/mlagents-fixtures`). Each `NAME.onnx` has a `NAME.json` beside it: inputs, and the
//! outputs ONNX Runtime (Python) gave on the original file.

use std::path::{Path, PathBuf};

use reforest_agent::observation::Observation;
use reforest_agent::onnx_policy::{Actions, Backend, OnnxPolicy, RawModel};
use reforest_agent::policy::{Policy, PolicyAction};
use serde_json::Value;

/// Deterministic outputs agree with ONNX Runtime on the original file to this (absolute).
pub const TOLERANCE: f64 = 1e-5;

pub fn fixtures_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/mlagents")
}

/// Every fixture: its file name, its .onnx path and its golden JSON.
pub fn fixtures() -> Vec<(String, PathBuf, Value)> {
    let mut out: Vec<(String, PathBuf, Value)> = std::fs::read_dir(fixtures_dir())
        .expect("tests/fixtures/mlagents exists")
        .map(|e| e.expect("dir entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .map(|json| {
            let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).expect("reads"))
                .unwrap_or_else(|e| panic!("{}: {e}", json.display()));
            let onnx = json.with_extension("onnx");
            let name = onnx
                .file_name()
                .expect("a file")
                .to_string_lossy()
                .into_owned();
            (name, onnx, v)
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    assert!(out.len() >= 16, "only {} fixtures", out.len());
    out
}

/// The numbers of a JSON array, each converted by `f`.
fn numbers<T>(v: &Value, f: impl Fn(&Value) -> Option<T>) -> Vec<T> {
    let items = v.as_array().expect("an array");
    items.iter().map(|x| f(x).expect("a number")).collect()
}

fn floats(v: &Value) -> Vec<f32> {
    numbers(v, |x| x.as_f64().map(|f| f as f32))
}

fn dims(v: &Value) -> Vec<usize> {
    numbers(v, |x| x.as_u64().map(|u| u as usize))
}

/// A case's inputs as (name, shape, data), each repeated `times` along the batch.
pub fn inputs(case: &Value, times: usize) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let mut out: Vec<_> = case["inputs"]
        .as_object()
        .expect("inputs")
        .iter()
        .map(|(name, t)| {
            let mut shape = dims(&t["shape"]);
            let data = floats(&t["data"]);
            shape[0] *= times;
            (name.clone(), shape, data.repeat(times))
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

fn run(
    model: &mut RawModel,
    feed: &[(String, Vec<usize>, Vec<f32>)],
) -> Vec<reforest_agent::onnx_policy::RawOutput> {
    let feed: Vec<(&str, &[usize], &[f32])> = feed
        .iter()
        .map(|(n, s, d)| (n.as_str(), s.as_slice(), d.as_slice()))
        .collect();
    model.run(&feed).expect("runs")
}

/// The rewritten graph's deterministic outputs equal ONNX Runtime's on the original file, and
/// its sampled outputs, run deterministically, are their mean and mode.
pub fn deterministic_outputs_match_onnxruntime(backend: Backend) {
    for (name, path, golden) in fixtures() {
        let mut model = RawModel::load(&path, backend, Actions::Deterministic)
            .unwrap_or_else(|e| panic!("{name} on {backend}: {e}"));
        for case in golden["cases"].as_array().expect("cases") {
            let outs = run(&mut model, &inputs(case, 1));
            let get = |n: &str| outs.iter().find(|o| o.name == n);
            let expected = case["outputs"].as_object().expect("outputs");
            assert!(!expected.is_empty());
            for (out_name, want) in expected {
                let got = get(out_name).unwrap_or_else(|| panic!("{name}: no output {out_name}"));
                let want_v = floats(&want["data"]);
                assert_eq!(got.shape, dims(&want["shape"]), "{name} {out_name}: shape");
                let worst = got
                    .values
                    .iter()
                    .zip(&want_v)
                    .map(|(g, w)| (g - f64::from(*w)).abs())
                    .fold(0.0, f64::max);
                assert!(
                    worst <= TOLERANCE,
                    "{name} on {backend}: {out_name} differs from ONNX Runtime by {worst}"
                );
            }
            for (sampled, det) in [
                ("continuous_actions", "deterministic_continuous_actions"),
                ("discrete_actions", "deterministic_discrete_actions"),
            ] {
                if let (Some(s), Some(d)) = (get(sampled), get(det)) {
                    assert_eq!(
                        s.values, d.values,
                        "{name}: {sampled} run deterministically"
                    );
                }
            }
        }
    }
}

/// Pearson's chi-square statistic of `counts` against `probs`.
pub fn chi_square(counts: &[u64], probs: &[f64]) -> f64 {
    let n: u64 = counts.iter().sum();
    counts
        .iter()
        .zip(probs)
        .map(|(&c, &p)| {
            let e = p * n as f64;
            (c as f64 - e).powi(2) / e
        })
        .sum()
}

/// Draws per check.
const DRAWS: usize = 4000;
/// The chi-square critical value for one degree of freedom at p = 0.001.
const CHI2_1DF_P001: f64 = 10.83;

/// The sampled discrete actions follow the model's probabilities (chi-square per branch over
/// DRAWS rows of the same input, each row its own stream), and the sampled continuous actions
/// the model's Gaussian (mean within 5 standard errors, standard deviation within 10 %).
pub fn sampled_actions_follow_the_model(backend: Backend) {
    let mut checked = 0;
    for (name, path, golden) in fixtures() {
        let case = &golden["cases"][0];
        let feed = inputs(case, DRAWS);
        let mut model = RawModel::load(&path, backend, Actions::Sampled { seed: 11 })
            .unwrap_or_else(|e| panic!("{name} sampled on {backend}: {e}"));
        let outs = run(&mut model, &feed);
        let get = |n: &str| outs.iter().find(|o| o.name == n);
        if let (Some(probs), Some(sampled)) = (case.get("discrete_probs"), get("discrete_actions"))
        {
            let branches = probs[0].as_array().expect("branches");
            let k = branches.len();
            assert_eq!(sampled.shape, vec![DRAWS, k], "{name}");
            for (b, p) in branches.iter().enumerate() {
                let p: Vec<f64> = p
                    .as_array()
                    .expect("probs")
                    .iter()
                    .map(|x| x.as_f64().expect("p"))
                    .collect();
                let mut counts = vec![0u64; p.len()];
                for row in 0..DRAWS {
                    counts[sampled.values[row * k + b] as usize] += 1;
                }
                let stat = chi_square(&counts, &p);
                assert!(
                    stat < CHI2_1DF_P001 * (p.len() - 1) as f64,
                    "{name} on {backend}: branch {b} drew {counts:?} against probabilities {p:?} (chi-square {stat:.1})"
                );
                checked += 1;
            }
        }
        // ML-Agents samples mean + std * N(0,1), clips to -3..3 and divides by 3.
        if let (Some(sampled), Some(mean), Some(std)) = (
            get("continuous_actions"),
            case.get("continuous_mean"),
            case.get("continuous_std"),
        ) {
            let (mean, std) = (floats(&mean[0]), floats(&std[0]));
            let width = sampled.shape[1];
            for (j, (&m, &s)) in mean.iter().zip(&std).enumerate() {
                if m.abs() + 4.0 * s > 3.0 {
                    continue; // the clip moves the mean
                }
                let column: Vec<f64> = (0..DRAWS).map(|r| sampled.values[r * width + j]).collect();
                let got_mean = column.iter().sum::<f64>() / DRAWS as f64;
                let got_sd = (column.iter().map(|v| (v - got_mean).powi(2)).sum::<f64>()
                    / DRAWS as f64)
                    .sqrt();
                let (want_mean, want_sd) = (f64::from(m) / 3.0, f64::from(s) / 3.0);
                assert!(
                    (got_mean - want_mean).abs() < 5.0 * want_sd / (DRAWS as f64).sqrt()
                        && (got_sd / want_sd - 1.0).abs() < 0.1,
                    "{name} on {backend}: continuous action {j} drew mean {got_mean:.4} sd {got_sd:.4}, the model's is {want_mean:.4} sd {want_sd:.4}"
                );
                checked += 1;
            }
        }
    }
    assert!(checked >= 16, "only {checked} action dimensions checked");
}

/// The camera and vector of a golden case's row 0 as an observation, if it fits `paper-v1`.
pub fn observation(case: &Value) -> Option<Observation> {
    let mut o = Observation::default();
    let cam = floats(&case["inputs"].get("obs_0")?["data"]);
    let vec = floats(&case["inputs"].get("obs_1")?["data"]);
    if cam.len() < o.camera.len() || vec.len() < o.vector.len() {
        return None;
    }
    let (nc, nv) = (o.camera.len(), o.vector.len());
    o.camera.copy_from_slice(&cam[..nc]);
    o.vector.copy_from_slice(&vec[..nv]);
    Some(o)
}

/// Every export of the drone's spec (hybrid, 16 px camera) loads as a policy and acts as ONNX
/// Runtime does; sampled acting repeats from the seed.
pub fn drone_exports_act_as_onnxruntime(backend: Backend) {
    let mut flown = 0;
    for (name, path, golden) in fixtures() {
        if golden["actions"] != "hybrid" || golden["camera_px"] != 16 {
            continue;
        }
        let case = &golden["cases"][0];
        let obs = observation(case).unwrap_or_else(|| panic!("{name}: no paper-v1 input"));
        let mut p = OnnxPolicy::load(&path, backend, Actions::Deterministic)
            .unwrap_or_else(|e| panic!("{name} as a policy on {backend}: {e}"));
        let mut out: Vec<PolicyAction> = Vec::new();
        p.act(std::slice::from_ref(&obs), &mut out).expect("acts");
        assert!(
            out[0].continuous.iter().all(|v| v.is_finite()),
            "{name}: {:?}",
            out[0]
        );
        // Without memory (the policy starts it at zero, the golden case did not) the actions
        // are ONNX Runtime's (masks: the batch-1 case allows everything, as the policy does).
        // A file without deterministic outputs flies on its sampled outputs' mean and mode.
        if case["inputs"].get("recurrent_in").is_none() {
            let outputs = &case["outputs"];
            let want_c = match outputs.get("deterministic_continuous_actions") {
                Some(t) => floats(&t["data"]),
                None => floats(&case["continuous_mean"][0])
                    .iter()
                    .map(|m| m.clamp(-3.0, 3.0) / 3.0)
                    .collect(),
            };
            let want_d: Vec<f32> = match outputs.get("deterministic_discrete_actions") {
                Some(t) => floats(&t["data"]),
                None => case["discrete_probs"][0]
                    .as_array()
                    .expect("branches")
                    .iter()
                    .map(|p| {
                        if floats(p)[1] > floats(p)[0] {
                            1.0
                        } else {
                            0.0
                        }
                    })
                    .collect(),
            };
            for (g, w) in out[0].continuous.iter().zip(&want_c) {
                assert!(
                    f64::from((g - w).abs()) <= TOLERANCE,
                    "{name}: {:?} against {want_c:?}",
                    out[0]
                );
            }
            assert_eq!(
                [out[0].drop_seed, out[0].save_location],
                [want_d[0] == 1.0, want_d[1] == 1.0],
                "{name}"
            );
        }
        let sampled = |seed| {
            let mut p =
                OnnxPolicy::load(&path, backend, Actions::Sampled { seed }).expect("sampled loads");
            let (mut all, mut one) = (Vec::new(), Vec::new());
            for _ in 0..20 {
                p.act(std::slice::from_ref(&obs), &mut one).expect("acts");
                all.push(one[0]);
            }
            all
        };
        let a = sampled(5);
        assert_eq!(a, sampled(5), "{name}: a sampled run repeats from its seed");
        assert_ne!(a, sampled(6), "{name}: another seed draws otherwise");
        flown += 1;
    }
    assert!(flown >= 5, "only {flown} drone-spec exports");
}
