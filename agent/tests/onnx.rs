//! ONNX policies on the tract backend: the interface checks at load, batching, memory, masks,
//! sampling, and what a broken model does. Models are written by the crate's ONNX writer.
//! (One backend per process: the tract/ONNX Runtime agreement test lives in the root
//! package's `tests/policy.rs`, which runs `reforest model inspect` once per backend.)

use std::path::PathBuf;

use reforest_agent::mlagents::{self as ml, ModelSpec, build_graph, build_model};
use reforest_agent::observation::{Layout, Observation, v2};
use reforest_agent::onnx_policy::{Actions, Backend, OnnxPolicy, RawModel};
use reforest_agent::onnx_writer::DType;
use reforest_agent::policy::{Policy, PolicyAction, PolicyError};

fn write(dir: &tempfile::TempDir, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.path().join(name);
    std::fs::write(&p, bytes).expect("write model");
    p
}

fn load(dir: &tempfile::TempDir, name: &str, spec: &ModelSpec) -> Result<OnnxPolicy, PolicyError> {
    OnnxPolicy::load(
        &write(dir, name, &build_model(spec)),
        Backend::Tract,
        Actions::Deterministic,
    )
}

fn load_err(dir: &tempfile::TempDir, name: &str, bytes: &[u8]) -> String {
    let p = write(dir, name, bytes);
    match OnnxPolicy::load(&p, Backend::Tract, Actions::Deterministic) {
        Ok(_) => panic!("{name} loaded but should not"),
        Err(e) => e.to_string(),
    }
}

/// Distinct observations: drone `i` sees a camera and vector that depend on `i`.
fn observations(n: usize) -> Vec<Observation> {
    (0..n)
        .map(|i| {
            let mut o = Observation::default();
            for (k, v) in o.camera.iter_mut().enumerate() {
                *v = ((k * 7 + i * 13) % 17) as f32 / 16.0;
            }
            for (k, v) in o.vector.iter_mut().enumerate() {
                *v = ((k + 3 * i) % 11) as f32 / 5.0 - 1.0;
            }
            o
        })
        .collect()
}

fn act(p: &mut OnnxPolicy, obs: &[Observation]) -> Vec<PolicyAction> {
    let mut out = Vec::new();
    p.act(obs, &mut out).expect("act");
    out
}

#[test]
fn the_reference_model_loads_and_its_interface_is_read() {
    let dir = tempfile::tempdir().expect("tmp");
    let p = load(&dir, "ref.onnx", &ModelSpec::default()).expect("load");
    let i = p.interface();
    assert_eq!(i.camera.name, ml::CAMERA_INPUT);
    assert_eq!(i.camera.shape, vec![-1, 1, 16, 16]);
    assert_eq!(i.vector.name, ml::VECTOR_INPUT);
    assert_eq!(i.vector.shape, vec![-1, 30]);
    assert!(i.action_masks.is_none() && i.recurrent_in.is_none());
    assert_eq!(i.det_continuous.name, ml::DET_CONTINUOUS);
    assert_eq!(
        i.continuous.as_ref().map(|p| p.name.as_str()),
        Some(ml::CONTINUOUS)
    );
    assert_eq!(i.det_discrete.name, ml::DET_DISCRETE);
    assert_eq!((i.version, i.memory_size), (3.0, 0));
    assert_eq!(i.continuous_actions, 3);
    assert_eq!(i.discrete_branches, vec![2, 2]);
}

/// A model with a 48-wide vector is `paper-v2`: it is fed each neighbour's message apart, so
/// what a neighbour says changes its action; a `paper-v1` model is fed the same observation
/// without the message slots.
#[test]
fn a_48_wide_vector_is_paper_v2_and_is_fed_the_messages() {
    let dir = tempfile::tempdir().expect("tmp");
    let spec = ModelSpec {
        vector_len: v2::VECTOR_LEN,
        conv_encoder: false,
        ..ModelSpec::default()
    };
    let mut p = load(&dir, "v2.onnx", &spec).expect("load");
    assert_eq!(p.interface().layout, Layout::PaperV2);
    assert_eq!(p.interface().vector.shape, vec![-1, 48]);
    let quiet = observations(1).remove(0);
    let mut heard = quiet.clone();
    let slot = v2::message(0) - v2::OWN_FEATURES;
    heard.messages[1][slot + v2::PRESENT] = 1.0;
    heard.messages[1][slot + v2::FORWARD] = 0.4;
    heard.messages[1][slot + v2::RIGHT] = -0.3;
    let one = std::slice::from_ref;
    let (a, b) = (act(&mut p, one(&quiet)), act(&mut p, one(&heard)));
    assert_ne!(
        a[0].continuous, b[0].continuous,
        "a message changes the action"
    );
    let mut v1 = load(&dir, "v1.onnx", &ModelSpec::default()).expect("load");
    assert_eq!(v1.interface().layout, Layout::PaperV1);
    assert_eq!(
        act(&mut v1, &[quiet]),
        act(&mut v1, &[heard]),
        "paper-v1 has no slots"
    );
}

#[test]
fn a_batch_gives_what_each_drone_gets_alone() {
    let dir = tempfile::tempdir().expect("tmp");
    let mut p = load(&dir, "ref.onnx", &ModelSpec::default()).expect("load");
    let obs = observations(10);
    let batch = act(&mut p, &obs);
    assert_eq!(batch.len(), 10);
    let mut distinct = std::collections::HashSet::new();
    for (o, b) in obs.iter().zip(&batch) {
        let alone = act(&mut p, std::slice::from_ref(o));
        for (x, y) in alone[0].continuous.iter().zip(&b.continuous) {
            assert!((x - y).abs() <= 1e-6, "batch {y} vs alone {x}");
        }
        assert_eq!(
            (alone[0].drop_seed, alone[0].save_location),
            (b.drop_seed, b.save_location)
        );
        assert!(b.continuous.iter().all(|v| v.is_finite() && v.abs() <= 1.0));
        distinct.insert(b.continuous.map(f32::to_bits));
    }
    assert!(
        distinct.len() > 1,
        "different observations, different actions"
    );
    // Deterministic by default: the same input, the same bits.
    assert_eq!(act(&mut p, &obs), batch);
}

#[test]
fn sampling_repeats_from_the_seed_and_each_drone_has_its_own_stream() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = write(&dir, "ref.onnx", &build_model(&ModelSpec::default()));
    let sampled = |seed| {
        OnnxPolicy::load(&path, Backend::Tract, Actions::Sampled { seed }).expect("load sampled")
    };
    let obs = observations(4);
    let (mut p, mut q) = (sampled(7), sampled(7));
    let a = act(&mut p, &obs);
    let b = act(&mut p, &obs);
    assert_ne!(a, b, "sampled actions differ from call to call");
    assert_eq!(
        (act(&mut q, &obs), act(&mut q, &obs)),
        (a.clone(), b),
        "the same seed, the same draws"
    );
    assert_ne!(act(&mut sampled(8), &obs), a, "another seed, other draws");
    // Drone 2 alone draws what it drew in the batch of four: streams are per drone, not per row.
    let mut alone = sampled(7);
    let mut out = Vec::new();
    alone.act_for(&[2], &obs[2..3], &mut out).expect("acts");
    // The same draw; the network's outputs may differ in the last bit between a batch of one
    // and of four (tract picks other matrix kernels for them on AVX-512 machines).
    assert_eq!(
        (out[0].drop_seed, out[0].save_location),
        (a[2].drop_seed, a[2].save_location)
    );
    for (x, y) in out[0].continuous.iter().zip(a[2].continuous) {
        assert!((x - y).abs() <= 1e-6, "{:?} against {:?}", out[0], a[2]);
    }
}

#[test]
fn a_memory_model_carries_its_memory_per_drone_and_resets_it() {
    let dir = tempfile::tempdir().expect("tmp");
    let spec = ModelSpec {
        memory_size: 8,
        ..ModelSpec::default()
    };
    let mut p = load(&dir, "lstm.onnx", &spec).expect("load");
    assert_eq!(p.interface().memory_size, 8);
    assert_eq!(
        p.interface().recurrent_in.as_ref().map(|r| r.shape.clone()),
        Some(vec![-1, 1, 8])
    );
    let obs = observations(2);
    let first = act(&mut p, &obs);
    let second = act(&mut p, &obs);
    assert_ne!(first, second, "the memory changed the answer");
    // Drone 0's episode restarts; drone 1 keeps its memory.
    p.reset(0);
    let third = act(&mut p, &obs);
    assert_eq!(
        third[0], first[0],
        "a reset memory answers like the first step"
    );
    assert_ne!(third[1], first[1]);
}

#[test]
fn action_masks_are_fed_when_the_model_has_them() {
    let dir = tempfile::tempdir().expect("tmp");
    let spec = ModelSpec {
        action_masks: true,
        ..ModelSpec::default()
    };
    let masked = load(&dir, "masked.onnx", &spec).expect("load");
    assert_eq!(
        masked
            .interface()
            .action_masks
            .as_ref()
            .map(|m| m.shape.clone()),
        Some(vec![-1, 4])
    );
    // All actions allowed: the mask changes nothing against the same weights without it.
    let mut masked = masked;
    let mut plain = load(&dir, "plain.onnx", &ModelSpec::default()).expect("load");
    let obs = observations(5);
    assert_eq!(act(&mut masked, &obs), act(&mut plain, &obs));
}

#[test]
fn a_nan_model_passes_its_nan_on_to_the_core() {
    // The agent core is the one place actions become MAVLink: it counts a NaN and sends 0
    // (core::tests::bring_up_sequence_then_flying). The policy does not hide it.
    let dir = tempfile::tempdir().expect("tmp");
    let spec = ModelSpec {
        nan_actions: true,
        ..ModelSpec::default()
    };
    let mut p = load(&dir, "nan.onnx", &spec).expect("a NaN model still loads");
    let out = act(&mut p, &observations(3));
    assert!(out.iter().all(|a| a.continuous.iter().all(|v| v.is_nan())));
    let sp = out[0].setpoint(&reforest_bridge::vocab::CommandScale::PAPER);
    assert_eq!(
        (sp.forward_m_s, sp.yaw_rate_rad_s, sp.climb_m_s),
        (0.0, 0.0, 0.0)
    );
}

#[test]
fn memory_follows_the_drone_whatever_the_batch_holds() {
    let dir = tempfile::tempdir().expect("tmp");
    let spec = ModelSpec {
        memory_size: 8,
        ..ModelSpec::default()
    };
    let obs = observations(2);
    let mut mixed = load(&dir, "a.onnx", &spec).expect("load");
    let mut alone = load(&dir, "b.onnx", &spec).expect("load");
    let mut out = Vec::new();
    // Drone 1 decides with drone 0, then alone; elsewhere it decides alone twice.
    mixed.act_for(&[0, 1], &obs, &mut out).expect("act");
    mixed.act_for(&[1], &obs[1..2], &mut out).expect("act");
    let second_mixed = out[0];
    alone.act_for(&[1], &obs[1..2], &mut out).expect("act");
    alone.act_for(&[1], &obs[1..2], &mut out).expect("act");
    for (x, y) in second_mixed.continuous.iter().zip(&out[0].continuous) {
        assert!(
            (x - y).abs() <= 1e-6,
            "drone 1 was fed another drone's memory: {x} vs {y}"
        );
    }
}

#[test]
fn a_model_with_batch_one_runs_row_by_row_and_other_fixed_batches_are_refused() {
    let dir = tempfile::tempdir().expect("tmp");
    let free = build_model(&ModelSpec::default());
    let one = reforest_agent::onnx_writer::with_fixed_batch(&free, 1).expect("rewrite");
    let mut p1 = OnnxPolicy::load(
        &write(&dir, "one.onnx", &one),
        Backend::Tract,
        Actions::Deterministic,
    )
    .expect("batch-1 model loads");
    let mut pf = OnnxPolicy::load(
        &write(&dir, "free.onnx", &free),
        Backend::Tract,
        Actions::Deterministic,
    )
    .expect("load");
    let obs = observations(3);
    let (a, b) = (act(&mut p1, &obs), act(&mut pf, &obs));
    for (x, y) in a.iter().zip(&b) {
        for (u, v) in x.continuous.iter().zip(&y.continuous) {
            assert!((u - v).abs() <= 1e-6);
        }
    }
    let four = reforest_agent::onnx_writer::with_fixed_batch(&free, 4).expect("rewrite");
    let err = load_err(&dir, "four.onnx", &four);
    assert!(err.contains("fixes the batch at 4"), "{err}");
}

#[test]
fn wrong_shapes_names_and_dtypes_are_refused_with_one_sentence() {
    let dir = tempfile::tempdir().expect("tmp");
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "vector31.onnx",
            build_model(&ModelSpec {
                vector_len: 31,
                ..ModelSpec::default()
            }),
            "`obs_1` has shape [B,31], expected [B,30] (`paper-v1`) or [B,48] (`paper-v2`)",
        ),
        (
            "int32.onnx",
            build_model(&ModelSpec {
                discrete_dtype: DType::I32,
                stochastic_outputs: false,
                ..ModelSpec::default()
            }),
            "output `deterministic_discrete_actions` is Int32, expected Int64",
        ),
        (
            "no_actions.onnx",
            {
                let mut g = build_graph(&ModelSpec {
                    stochastic_outputs: false,
                    ..ModelSpec::default()
                });
                g.rename_value(ml::DET_CONTINUOUS, "mean_actions");
                g.to_model_bytes(ml::OPSET)
            },
            "has no continuous action output: expected `deterministic_continuous_actions` or `continuous_actions` [B,3] f32",
        ),
        (
            "no_constants.onnx",
            {
                let mut g = build_graph(&ModelSpec::default());
                g.rename_value(ml::VERSION_NUMBER, "version");
                g.to_model_bytes(ml::OPSET)
            },
            "lacks the interface constants",
        ),
        (
            "renamed_camera.onnx",
            {
                // Found by rank, not by name: a camera called `camera` is fine...
                let mut g = build_graph(&ModelSpec::default());
                g.rename_value(ml::CAMERA_INPUT, "camera");
                g.rename_value(ml::VECTOR_INPUT, "camera2");
                g.to_model_bytes(ml::OPSET)
            },
            "",
        ),
        (
            "garbage.onnx",
            b"not a model at all".to_vec(),
            "not a loadable ONNX model",
        ),
    ];
    for (name, bytes, expected) in cases {
        if expected.is_empty() {
            let p = write(&dir, name, &bytes);
            let policy = OnnxPolicy::load(&p, Backend::Tract, Actions::Deterministic)
                .expect("renamed inputs load");
            assert_eq!(policy.interface().camera.name, "camera");
            continue;
        }
        let err = load_err(&dir, name, &bytes);
        assert!(err.contains(expected), "{name}: {err}");
        assert!(err.contains(name), "the error names the file: {err}");
        assert_eq!(err.lines().count(), 1, "one sentence: {err}");
    }
}

#[test]
fn a_second_backend_in_one_process_is_refused_clearly() {
    reforest_agent::onnx_policy::init_backend(Backend::Tract).expect("tract");
    let err = reforest_agent::onnx_policy::init_backend(Backend::OnnxRuntime)
        .expect_err("one backend per process");
    assert!(err.to_string().contains("cannot be mixed"), "{err}");
}

#[test]
fn the_first_sampled_decision_of_drone_0_is_its_first_draw() {
    // Regression: the test inference at load drew drone 0's noise, so drone 0 ran one draw
    // behind every other drone and behind a `RawModel` of the same seed.
    let dir = tempfile::tempdir().expect("tmp");
    let path = write(&dir, "ref.onnx", &build_model(&ModelSpec::default()));
    let obs = observations(1);
    let mut p =
        OnnxPolicy::load(&path, Backend::Tract, Actions::Sampled { seed: 9 }).expect("load");
    let first = act(&mut p, &obs)[0];
    let mut raw =
        RawModel::load(&path, Backend::Tract, Actions::Sampled { seed: 9 }).expect("load");
    let outs = raw
        .run(&[
            (ml::CAMERA_INPUT, &[1, 1, 16, 16], &obs[0].camera[..]),
            (ml::VECTOR_INPUT, &[1, 30], &obs[0].vector[..]),
        ])
        .expect("runs");
    let sampled = outs
        .iter()
        .find(|o| o.name == ml::CONTINUOUS)
        .expect("sampled output");
    for (p, r) in first.continuous.iter().zip(&sampled.values) {
        assert!(
            (f64::from(*p) - r).abs() < 1e-5,
            "{:?} against {:?}",
            first.continuous,
            sampled.values
        );
    }
}

#[test]
fn gumbel_max_over_uniform_noise_samples_the_softmax() {
    // The trainer's exports sample discrete actions as argmax(logits - log(-log U)) with
    // U from RandomUniformLike; rewritten, U is the policy's seeded noise.
    use reforest_agent::onnx_writer::{Attr, Dim, Graph};
    let mut g = Graph::new();
    let l = g.input("logits", DType::F32, &[Dim::Named("batch"), Dim::Fixed(3)]);
    let u = g.node(
        "RandomUniformLike",
        &[&l],
        vec![("low", Attr::Float(1e-6)), ("high", Attr::Float(0.999_999))],
        None,
    );
    let a = g.node("Log", &[&u], vec![], None);
    let b = g.node("Neg", &[&a], vec![], None);
    let c = g.node("Log", &[&b], vec![], None);
    let gumbel = g.node("Neg", &[&c], vec![], None);
    let z = g.node("Add", &[&l, &gumbel], vec![], None);
    g.node(
        "ArgMax",
        &[&z],
        vec![("axis", Attr::Int(1)), ("keepdims", Attr::Int(1))],
        Some("y"),
    );
    g.output("y", DType::I64, &[Dim::Named("batch"), Dim::Fixed(1)]);
    let dir = tempfile::tempdir().expect("tmp");
    let path = write(&dir, "gumbel.onnx", &g.to_model_bytes(13));
    let probs = [0.2f64, 0.3, 0.5];
    let rows = 6000;
    let logits: Vec<f32> = (0..rows)
        .flat_map(|_| probs.map(|p| p.ln() as f32))
        .collect();
    let mut raw =
        RawModel::load(&path, Backend::Tract, Actions::Sampled { seed: 3 }).expect("load");
    let outs = raw
        .run(&[("logits", &[rows, 3], &logits[..])])
        .expect("runs");
    let mut counts = [0u64; 3];
    for &v in &outs[0].values {
        counts[v as usize] += 1;
    }
    let chi2: f64 = counts
        .iter()
        .zip(probs)
        .map(|(&c, p)| (c as f64 - p * rows as f64).powi(2) / (p * rows as f64))
        .sum();
    // Two degrees of freedom, p = 0.001.
    assert!(
        chi2 < 13.82,
        "drew {counts:?} against {probs:?}: chi-square {chi2:.1}"
    );
    // Deterministically the same graph gives the mode.
    let mut det = RawModel::load(&path, Backend::Tract, Actions::Deterministic).expect("load");
    let outs = det
        .run(&[("logits", &[rows, 3], &logits[..])])
        .expect("runs");
    assert!(
        outs[0].values.iter().all(|&v| v == 2.0),
        "the arg-max is class 2"
    );
}
