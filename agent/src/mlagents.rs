//! The policy file interface: Unity ML-Agents' ONNX export, and a builder for models in it.
//!
//! | tensor | shape, dtype |
//! |---|---|
//! | camera input (rank 4, usually `obs_0`) | `[B,1,16,16]` f32, NCHW, row 0 = top |
//! | vector input (rank 2, usually `obs_1`) | `[B,30]` f32, `paper-v1` |
//! | `action_masks` (optional) | `[B,4]` f32, 1 = allowed, two branches of 2 |
//! | `recurrent_in` / `recurrent_out` (optional) | `[B,1,M]` f32, M = `memory_size` |
//! | `deterministic_continuous_actions`, `continuous_actions` | `[B,3]` f32, -1..1 |
//! | `deterministic_discrete_actions`, `discrete_actions` | `[B,2]` i64 |
//! | `version_number`, `memory_size`, `continuous_action_output_shape`, `discrete_action_output_shape` | f32 constants 3, M, 3, `[[2,2]]` |
//!
//! [`build_model`] writes models in this interface with the [`crate::onnx_writer`]: the
//! reference architecture (a convolutional camera encoder, heavier than the trainer's current
//! pooled one, which `reforest bench policy` times as an upper bound) and deliberately broken
//! variants for the loader's tests.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::observation::VECTOR_LEN;
use crate::onnx_writer::{Attr, DType, Dim, Graph, Tensor};
use reforest_bridge::image::IMAGE_PX;

/// The vector input's usual name.
pub const VECTOR_INPUT: &str = "obs_1";
/// The camera input's usual name.
pub const CAMERA_INPUT: &str = "obs_0";
/// The optional action-mask input.
pub const ACTION_MASKS: &str = "action_masks";
/// The optional recurrent memory input.
pub const RECURRENT_IN: &str = "recurrent_in";
/// The recurrent memory output.
pub const RECURRENT_OUT: &str = "recurrent_out";
/// Deterministic (mean) continuous actions.
pub const DET_CONTINUOUS: &str = "deterministic_continuous_actions";
/// Sampled continuous actions.
pub const CONTINUOUS: &str = "continuous_actions";
/// Deterministic (arg-max) discrete actions.
pub const DET_DISCRETE: &str = "deterministic_discrete_actions";
/// Sampled discrete actions.
pub const DISCRETE: &str = "discrete_actions";
/// Interface version constant.
pub const VERSION_NUMBER: &str = "version_number";
/// Memory size constant (0 without memory).
pub const MEMORY_SIZE: &str = "memory_size";
/// Continuous action count constant.
pub const CONTINUOUS_SHAPE: &str = "continuous_action_output_shape";
/// Discrete branch sizes constant.
pub const DISCRETE_SHAPE: &str = "discrete_action_output_shape";

/// The ML-Agents export version this runtime writes.
pub const INTERFACE_VERSION: f32 = 3.0;
/// The `version_number`s this runtime reads: 3 (ML-Agents 2.x; the deterministic outputs came
/// in a later 2.x release, and a file without them flies on its sampled outputs' mean and mode)
/// and 2 when it already has the 2.x outputs.
pub const READABLE_VERSIONS: [f32; 2] = [3.0, 2.0];
/// Outputs of the ML-Agents 1.x export (`version_number` 2), which predates separate
/// continuous and discrete actions.
pub const LEGACY_OUTPUTS: [&str; 3] = ["action", "action_probs", "is_continuous_control"];
/// Continuous actions: forward, yaw, climb.
pub const CONTINUOUS_ACTIONS: usize = 3;
/// Discrete branches (drop seed, save location), two choices each.
pub const DISCRETE_BRANCHES: [usize; 2] = [2, 2];
/// Total action-mask width.
pub const MASK_WIDTH: usize = 4;

/// What [`build_model`] writes. The default is the reference architecture.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelSpec {
    /// Seed of the random weights.
    pub seed: u64,
    /// Width of the hidden layers.
    pub hidden: usize,
    /// Two strided 3 x 3 convolutions on the camera (16 and 32 channels); otherwise the camera
    /// is flattened straight into the first dense layer.
    pub conv_encoder: bool,
    /// Declare and use an `action_masks` input.
    pub action_masks: bool,
    /// Recurrent memory width (0 = none).
    pub memory_size: usize,
    /// Also write the sampled outputs (`continuous_actions` through a `RandomNormalLike` node,
    /// `discrete_actions` as the arg-max).
    pub stochastic_outputs: bool,
    /// Make every continuous action NaN (0/0) — a broken model for the runtime's tests.
    pub nan_actions: bool,
    /// Width of the vector input (30 in `paper-v1`).
    pub vector_len: usize,
    /// Name of the vector input.
    pub vector_name: String,
    /// Element type of the deterministic discrete output (i64 in the interface).
    pub discrete_dtype: DType,
}

impl Default for ModelSpec {
    fn default() -> Self {
        ModelSpec {
            seed: 0,
            hidden: 128,
            conv_encoder: true,
            action_masks: false,
            memory_size: 0,
            stochastic_outputs: true,
            nan_actions: false,
            vector_len: VECTOR_LEN,
            vector_name: VECTOR_INPUT.into(),
            discrete_dtype: DType::I64,
        }
    }
}

/// Writes a random-weight policy in the ML-Agents interface as ONNX bytes.
///
/// Architecture: camera → (two stride-2 convs, ReLU | flatten) → dense + ReLU; concatenated
/// with the vector observation (and the memory) → two dense + ReLU layers → a continuous head
/// (`clip(mu, -3, 3) / 3`, as ML-Agents does) and a discrete head (masked logits, arg-max per
/// branch). With memory, `recurrent_out = tanh(dense(h) + recurrent_in)`.
pub fn build_model(spec: &ModelSpec) -> Vec<u8> {
    build_graph(spec).to_model_bytes(OPSET)
}

/// The ONNX opset the builder writes.
pub const OPSET: i64 = 13;

/// The graph [`build_model`] serialises, for tests that edit it first.
pub fn build_graph(spec: &ModelSpec) -> Graph {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let mut weights = |k: usize, n: usize| -> (Vec<f32>, Vec<f32>) {
        let bound = 1.0 / (k as f32).sqrt();
        let w = (0..k * n)
            .map(|_| rng.random_range(-bound..bound))
            .collect();
        let b = (0..n).map(|_| rng.random_range(-0.1..0.1)).collect();
        (w, b)
    };
    let batch = Dim::Named("batch");
    let px = IMAGE_PX as i64;
    let h = spec.hidden;
    let mut g = Graph::new();

    let camera = g.input(
        CAMERA_INPUT,
        DType::F32,
        &[batch.clone(), Dim::Fixed(1), Dim::Fixed(px), Dim::Fixed(px)],
    );
    let vector = g.input(
        &spec.vector_name,
        DType::F32,
        &[batch.clone(), Dim::Fixed(spec.vector_len as i64)],
    );
    let masks = spec.action_masks.then(|| {
        g.input(
            ACTION_MASKS,
            DType::F32,
            &[batch.clone(), Dim::Fixed(MASK_WIDTH as i64)],
        )
    });
    let m = spec.memory_size;
    let memory_in = (m > 0).then(|| {
        g.input(
            RECURRENT_IN,
            DType::F32,
            &[batch.clone(), Dim::Fixed(1), Dim::Fixed(m as i64)],
        )
    });

    // Camera encoder.
    let (cam_features, cam_width) = if spec.conv_encoder {
        let mut x = camera;
        let mut channels = 1usize;
        let mut side = IMAGE_PX;
        for out_ch in [16usize, 32] {
            let (w, b) = weights(channels * 9, out_ch);
            let c = g.constant(Tensor::f32(
                &format!("conv{out_ch}.w"),
                &[out_ch as i64, channels as i64, 3, 3],
                &w,
            ));
            let bias = g.constant(Tensor::f32(
                &format!("conv{out_ch}.b"),
                &[out_ch as i64],
                &b,
            ));
            let conv = g.node(
                "Conv",
                &[&x, &c, &bias],
                vec![
                    ("kernel_shape", Attr::Ints(vec![3, 3])),
                    ("strides", Attr::Ints(vec![2, 2])),
                    ("pads", Attr::Ints(vec![1, 1, 1, 1])),
                ],
                None,
            );
            x = g.node("Relu", &[&conv], vec![], None);
            channels = out_ch;
            side /= 2;
        }
        let flat = g.node("Flatten", &[&x], vec![("axis", Attr::Int(1))], None);
        (flat, channels * side * side)
    } else {
        let flat = g.node("Flatten", &[&camera], vec![("axis", Attr::Int(1))], None);
        (flat, IMAGE_PX * IMAGE_PX)
    };
    let (w, b) = weights(cam_width, h);
    let enc = g.dense(&cam_features, &w, &b, cam_width, h);
    let enc = g.node("Relu", &[&enc], vec![], None);

    // Trunk.
    let mut parts = vec![enc.clone(), vector.clone()];
    let mut width = h + spec.vector_len;
    if let Some(mem) = &memory_in {
        let flat = g.node("Flatten", &[mem], vec![("axis", Attr::Int(1))], None);
        parts.push(flat);
        width += m;
    }
    let refs: Vec<&str> = parts.iter().map(String::as_str).collect();
    let mut x = g.node("Concat", &refs, vec![("axis", Attr::Int(1))], None);
    for _ in 0..2 {
        let (w, b) = weights(width, h);
        let d = g.dense(&x, &w, &b, width, h);
        x = g.node("Relu", &[&d], vec![], None);
        width = h;
    }

    // Continuous head: clip(mu, -3, 3) / 3.
    let (w, b) = weights(h, CONTINUOUS_ACTIONS);
    let mu = g.dense(&x, &w, &b, h, CONTINUOUS_ACTIONS);
    let lo = g.constant(Tensor::f32("clip_lo", &[], &[-3.0]));
    let hi = g.constant(Tensor::f32("clip_hi", &[], &[3.0]));
    let three = g.constant(Tensor::f32("three", &[1], &[3.0]));
    let clipped = g.node("Clip", &[&mu, &lo, &hi], vec![], None);
    if spec.nan_actions {
        // (clip(mu) / 3) + 0/0: NaN after the clip, which would otherwise swallow it.
        let scaled = g.node("Div", &[&clipped, &three], vec![], None);
        let zero = g.constant(Tensor::f32("zero", &[1], &[0.0]));
        let nan = g.node("Div", &[&zero, &zero], vec![], None);
        g.node("Add", &[&scaled, &nan], vec![], Some(DET_CONTINUOUS));
    } else {
        g.node("Div", &[&clipped, &three], vec![], Some(DET_CONTINUOUS));
    }
    let action_dims = |n: usize| [Dim::Named("batch"), Dim::Fixed(n as i64)];
    g.output(DET_CONTINUOUS, DType::F32, &action_dims(CONTINUOUS_ACTIONS));
    if spec.stochastic_outputs {
        // mu + 0.5 * N(0, 1), clipped and scaled like the mean.
        let noise = g.node(
            "RandomNormalLike",
            &[&mu],
            vec![("mean", Attr::Float(0.0)), ("scale", Attr::Float(0.5))],
            None,
        );
        g.name_last_node("action_noise_RandomNormalLike");
        let sample = g.node("Add", &[&mu, &noise], vec![], None);
        let clipped = g.node("Clip", &[&sample, &lo, &hi], vec![], None);
        g.node("Div", &[&clipped, &three], vec![], Some(CONTINUOUS));
        g.output(CONTINUOUS, DType::F32, &action_dims(CONTINUOUS_ACTIONS));
    }

    // Discrete head: masked logits, arg-max per branch of two.
    let (w, b) = weights(h, MASK_WIDTH);
    let mut logits = g.dense(&x, &w, &b, h, MASK_WIDTH);
    if let Some(mask) = &masks {
        // logits * mask + (mask - 1) * 1e8
        let one = g.constant(Tensor::f32("one", &[1], &[1.0]));
        let big = g.constant(Tensor::f32("big", &[1], &[1e8]));
        let kept = g.node("Mul", &[&logits, mask], vec![], None);
        let off = g.node("Sub", &[mask, &one], vec![], None);
        let penalty = g.node("Mul", &[&off, &big], vec![], None);
        logits = g.node("Add", &[&kept, &penalty], vec![], None);
    }
    let mut branches = Vec::new();
    for (i, _) in DISCRETE_BRANCHES.iter().enumerate() {
        let start = g.constant(Tensor::i64(&format!("b{i}.start"), &[1], &[2 * i as i64]));
        let end = g.constant(Tensor::i64(&format!("b{i}.end"), &[1], &[2 * i as i64 + 2]));
        let axes = g.constant(Tensor::i64(&format!("b{i}.axes"), &[1], &[1]));
        let slice = g.node("Slice", &[&logits, &start, &end, &axes], vec![], None);
        branches.push(g.node(
            "ArgMax",
            &[&slice],
            vec![("axis", Attr::Int(1)), ("keepdims", Attr::Int(1))],
            None,
        ));
    }
    let refs: Vec<&str> = branches.iter().map(String::as_str).collect();
    let argmax = g.node("Concat", &refs, vec![("axis", Attr::Int(1))], None);
    let discrete_out = if spec.discrete_dtype == DType::I64 {
        g.node("Identity", &[&argmax], vec![], Some(DET_DISCRETE))
    } else {
        g.node(
            "Cast",
            &[&argmax],
            vec![("to", Attr::Int(spec.discrete_dtype as i64))],
            Some(DET_DISCRETE),
        )
    };
    g.output(&discrete_out, spec.discrete_dtype, &action_dims(2));
    if spec.stochastic_outputs {
        g.node("Identity", &[&argmax], vec![], Some(DISCRETE));
        g.output(DISCRETE, DType::I64, &action_dims(2));
    }

    // Memory: recurrent_out = tanh(dense(h) + recurrent_in).
    if let Some(mem) = &memory_in {
        let (w, b) = weights(h, m);
        let d = g.dense(&x, &w, &b, h, m);
        let shape = g.constant(Tensor::i64("mem_shape", &[3], &[-1, 1, m as i64]));
        let d = g.node("Reshape", &[&d, &shape], vec![], None);
        let sum = g.node("Add", &[&d, mem], vec![], None);
        g.node("Tanh", &[&sum], vec![], Some(RECURRENT_OUT));
        g.output(
            RECURRENT_OUT,
            DType::F32,
            &[Dim::Named("batch"), Dim::Fixed(1), Dim::Fixed(m as i64)],
        );
    }

    // The interface constants.
    let constants: [(&str, Vec<i64>, Vec<f32>); 4] = [
        (VERSION_NUMBER, vec![1], vec![INTERFACE_VERSION]),
        (MEMORY_SIZE, vec![1], vec![m as f32]),
        (CONTINUOUS_SHAPE, vec![1], vec![CONTINUOUS_ACTIONS as f32]),
        (
            DISCRETE_SHAPE,
            vec![1, 2],
            DISCRETE_BRANCHES.iter().map(|&n| n as f32).collect(),
        ),
    ];
    for (name, dims, values) in constants {
        g.constant_node(Tensor::f32(name, &dims, &values), name);
        let dims: Vec<Dim> = dims.iter().map(|&d| Dim::Fixed(d)).collect();
        g.output(name, DType::F32, &dims);
    }
    g
}
