//! ONNX policies in the ML-Agents interface, run through `ort` on tract or ONNX Runtime.
//!
//! One backend serves a process: `ort` keeps its API table in a process-wide cell, so
//! [`init_backend`] picks tract (pure Rust, always built) or ONNX Runtime (the `onnxruntime`
//! feature: `libonnxruntime.so` loaded at run time) once, and later calls must agree. Graph
//! optimisation is always level 3: without it tract runs the unoptimised graph, about 20x
//! slower.
//!
//! [`OnnxPolicy::load`] first rewrites the graph's random nodes ([`crate::onnx_rewrite`]:
//! ML-Agents' `Multinomial` becomes a Gumbel-max sub-graph, which tract can run), then checks
//! every name, rank, shape and dtype of the interface ([`crate::mlagents`]) and runs one test
//! inference to read the constants; a mismatch is one sentence that names what was expected
//! and what the file has. At run time the policy is batched over drones, feeds
//! `action_masks` (all allowed) when the model has them, and carries the recurrent memory per
//! drone (by agent id, see [`Policy::act_for`]). Sampled actions ([`Actions::Sampled`]) draw
//! their noise from one seeded stream per drone, fed to the graph as inputs, so a sampled run
//! repeats bit for bit and a drone's draws do not depend on which drones share its batch. A
//! NaN or infinite action is passed on as it is: the agent core, the one place actions become
//! MAVLink, counts it and sends 0, so a broken model never reaches an autopilot.

use std::borrow::Cow;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use ort::session::builder::GraphOptimizationLevel;
use ort::session::{Session, SessionInputValue};
use ort::value::{TensorElementType, TensorRef, ValueType};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::mlagents as ml;
use crate::observation::{Layout, Observation, VECTOR_LEN};
use crate::onnx_rewrite::{self as rewrite, Draws, Noise};
use crate::policy::{Policy, PolicyAction, PolicyError};
use reforest_bridge::image::IMAGE_PX;
use reforest_bridge::seed::sub_seed;

/// An inference backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Backend {
    /// tract, pure Rust, always available.
    Tract,
    /// ONNX Runtime, loaded from `libonnxruntime.so` (the `onnxruntime` feature).
    OnnxRuntime,
}

impl Backend {
    /// Every backend, tract first.
    pub const ALL: [Backend; 2] = [Backend::Tract, Backend::OnnxRuntime];

    /// Its command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Tract => "tract",
            Backend::OnnxRuntime => "onnxruntime",
        }
    }

    /// Whether this build can run it at all (ONNX Runtime needs the `onnxruntime` feature; the
    /// library itself is looked for only when [`init_backend`] runs).
    pub fn compiled_in(self) -> bool {
        match self {
            Backend::Tract => true,
            Backend::OnnxRuntime => cfg!(feature = "onnxruntime"),
        }
    }
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "tract" => Ok(Backend::Tract),
            "onnxruntime" | "ort" => Ok(Backend::OnnxRuntime),
            other => Err(format!(
                "unknown backend `{other}`: expected `tract` or `onnxruntime`"
            )),
        }
    }
}

/// Which of a model's outputs a policy acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Actions {
    /// The deterministic outputs (the mean and the arg-max); sampled-only exports give
    /// their mean and mode.
    Deterministic,
    /// The sampled outputs, every draw from a generator seeded by `seed`, one stream per drone
    /// (agent id).
    Sampled {
        /// The scenario seed.
        seed: u64,
    },
}

static ACTIVE: Mutex<Option<Backend>> = Mutex::new(None);
static ENVIRONMENT: OnceLock<ort::environment::Environment> = OnceLock::new();

/// Makes `backend` this process's ONNX backend. Idempotent; asking for a second, different
/// backend is an error, because `ort` binds one API table per process.
pub fn init_backend(backend: Backend) -> Result<(), PolicyError> {
    let mut active = ACTIVE.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(current) = *active {
        return if current == backend {
            Ok(())
        } else {
            Err(PolicyError::Backend(format!(
                "this process already runs the {current} backend; ONNX backends cannot be mixed in one process, so start another process for {backend}"
            )))
        };
    }
    match backend {
        Backend::Tract => {
            if !ort::set_api(crate::ort_patch::patch(ort_tract::api())) {
                return Err(PolicyError::Backend(
                    "an ort API table was installed outside reforest; cannot switch it to tract"
                        .into(),
                ));
            }
        }
        Backend::OnnxRuntime => load_onnxruntime()?,
    }
    // The API table is bound now, whatever happens next: no other backend may follow.
    *active = Some(backend);
    let env = ort::init().with_name("reforest").build().map_err(|e| {
        PolicyError::Backend(format!("{backend}: cannot create the environment: {e}"))
    })?;
    let _ = ENVIRONMENT.set(env);
    Ok(())
}

#[cfg(feature = "onnxruntime")]
fn load_onnxruntime() -> Result<(), PolicyError> {
    let path = crate::ort_dylib::find_library().map_err(PolicyError::Backend)?;
    crate::ort_dylib::install(&path).map_err(PolicyError::Backend)
}

#[cfg(not(feature = "onnxruntime"))]
fn load_onnxruntime() -> Result<(), PolicyError> {
    Err(PolicyError::Backend(
        "this build has no ONNX Runtime backend: rebuild with `--features onnxruntime` (it loads libonnxruntime.so at run time), or use `--backend tract`".into(),
    ))
}

/// Where a tensor of the interface lives in the model, with its checked shape.
#[derive(Debug, Clone, PartialEq)]
pub struct Port {
    /// Tensor name in the model.
    pub name: String,
    /// Shape as declared (-1 = free dimension).
    pub shape: Vec<i64>,
}

/// The model's interface, as found and checked at load.
#[derive(Debug, Clone, PartialEq)]
pub struct Interface {
    /// Camera input (rank 4).
    pub camera: Port,
    /// Vector input (rank 2).
    pub vector: Port,
    /// The observation layout the vector input's width asks for.
    pub layout: Layout,
    /// `action_masks`, if the model takes them.
    pub action_masks: Option<Port>,
    /// `recurrent_in`, if the model has memory.
    pub recurrent_in: Option<Port>,
    /// Deterministic continuous output.
    pub det_continuous: Port,
    /// Sampled continuous output, if exported.
    pub continuous: Option<Port>,
    /// Deterministic discrete output.
    pub det_discrete: Port,
    /// Sampled discrete output, if exported.
    pub discrete: Option<Port>,
    /// `version_number`.
    pub version: f32,
    /// `memory_size` (0 without memory).
    pub memory_size: usize,
    /// `continuous_action_output_shape`.
    pub continuous_actions: usize,
    /// `discrete_action_output_shape`.
    pub discrete_branches: Vec<usize>,
    /// Every other output, by name (ignored).
    pub extra_outputs: Vec<String>,
}

impl fmt::Display for Interface {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let port = |f: &mut fmt::Formatter<'_>, what: &str, p: &Port, ty: &str| {
            writeln!(
                f,
                "  {what:<26} {:<34} {} {ty}",
                p.name,
                shape_str(&p.shape)
            )
        };
        writeln!(f, "inputs:")?;
        port(f, "camera", &self.camera, "f32")?;
        port(f, "vector observation", &self.vector, self.layout.name())?;
        if let Some(p) = &self.action_masks {
            port(f, "action masks", p, "f32")?;
        }
        if let Some(p) = &self.recurrent_in {
            port(f, "recurrent memory", p, "f32")?;
        }
        writeln!(f, "outputs:")?;
        port(f, "continuous (deterministic)", &self.det_continuous, "f32")?;
        if let Some(p) = &self.continuous {
            port(f, "continuous (sampled)", p, "f32")?;
        }
        port(f, "discrete (deterministic)", &self.det_discrete, "i64")?;
        if let Some(p) = &self.discrete {
            port(f, "discrete (sampled)", p, "i64")?;
        }
        writeln!(
            f,
            "constants: version_number {}, memory_size {}, continuous actions {}, discrete branches {:?}",
            self.version, self.memory_size, self.continuous_actions, self.discrete_branches
        )?;
        if !self.extra_outputs.is_empty() {
            writeln!(
                f,
                "other outputs (unused): {}",
                self.extra_outputs.join(", ")
            )?;
        }
        Ok(())
    }
}

/// The vector inputs a policy may have, by layout: "[B,30] (`paper-v1`) or [B,48] (`paper-v2`)".
fn vector_widths() -> String {
    Layout::ALL
        .iter()
        .map(|l| format!("[B,{}] (`{l}`)", l.vector_len()))
        .collect::<Vec<_>>()
        .join(" or ")
}

fn shape_str(shape: &[i64]) -> String {
    let dims: Vec<String> = shape
        .iter()
        .map(|&d| if d < 0 { "B".to_owned() } else { d.to_string() })
        .collect();
    format!("[{}]", dims.join(","))
}

/// A policy loaded from an ONNX file.
pub struct OnnxPolicy {
    /// The model as it runs (random nodes rewritten, free batch dimension): interface checks,
    /// and the fallback.
    session: Session,
    /// Its bytes, to make fixed-batch copies from.
    bytes: Vec<u8>,
    /// Copies with the batch dimension fixed, by batch size (tract plans them much better);
    /// `None` where making one failed (the free-batch session serves that size).
    fixed: Vec<(usize, Option<Session>)>,
    /// The file fixes the batch at 1: larger batches run row by row.
    row_by_row: bool,
    interface: Interface,
    path: PathBuf,
    backend: Backend,
    actions: Actions,
    /// Per-drone recurrent memory (`memory_size` floats each), by agent id, grown on demand.
    memory: Vec<Vec<f32>>,
    /// The noise a sampled rewrite is fed.
    noise: NoiseStreams,
    // Reused input buffers.
    camera_buf: Vec<f32>,
    vector_buf: Vec<f32>,
    mask_buf: Vec<f32>,
    memory_buf: Vec<f32>,
}

impl fmt::Debug for OnnxPolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("OnnxPolicy")
            .field("path", &self.path)
            .field("backend", &self.backend)
            .field("actions", &self.actions)
            .field("memory_size", &self.interface.memory_size)
            .finish_non_exhaustive()
    }
}

/// What a load failed on.
fn load_error(path: &Path, msg: impl fmt::Display) -> PolicyError {
    PolicyError::Model(format!("{}: {msg}", path.display()))
}

impl OnnxPolicy {
    /// Loads and checks a model on `backend` (initialising it for this process).
    /// `actions` picks the sampled outputs where the model exports them.
    pub fn load(path: &Path, backend: Backend, actions: Actions) -> Result<Self, PolicyError> {
        let (session, bytes, noise) = open(path, backend, actions)?;
        let interface = find_interface(&session).map_err(|msg| load_error(path, msg))?;
        let batch = interface.camera.shape[0].max(interface.vector.shape[0]);
        if batch > 1 {
            return Err(load_error(
                path,
                format!(
                    "fixes the batch at {batch}; export it with a free (named) batch dimension"
                ),
            ));
        }
        let row_by_row = batch == 1;
        let mut policy = OnnxPolicy {
            session,
            bytes,
            fixed: Vec::new(),
            row_by_row,
            interface,
            path: path.to_owned(),
            backend,
            actions,
            memory: Vec::new(),
            noise,
            camera_buf: Vec::new(),
            vector_buf: Vec::new(),
            mask_buf: Vec::new(),
            memory_buf: Vec::new(),
        };
        policy.read_constants()?;
        Ok(policy)
    }

    /// The checked interface.
    pub fn interface(&self) -> &Interface {
        &self.interface
    }

    /// The backend running it.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// Runs a test inference on zero inputs to read and check the interface constants.
    fn read_constants(&mut self) -> Result<(), PolicyError> {
        // The memory width is known from `recurrent_in`'s shape before the constant is read.
        let mem = self
            .interface
            .recurrent_in
            .as_ref()
            .map_or(0, |p| p.shape.last().copied().unwrap_or(0).max(0) as usize);
        self.interface.memory_size = mem;
        let names = [
            ml::VERSION_NUMBER,
            ml::MEMORY_SIZE,
            ml::CONTINUOUS_SHAPE,
            ml::DISCRETE_SHAPE,
        ];
        let obs = [Observation::default()];
        // This test inference must not use up drone 0's first draws.
        let streams = self.noise.streams.clone();
        let values = self.run(&[0], &obs, &names)?.extras;
        self.noise.streams = streams;
        let path = self.path.clone();
        let get = |name: &str| -> Result<Vec<f32>, PolicyError> {
            values
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, v)| v.clone())
                .ok_or_else(|| load_error(&path, format!("has no `{name}` output; the ML-Agents interface exports it as a constant")))
        };
        let version = get(ml::VERSION_NUMBER)?;
        let memory = get(ml::MEMORY_SIZE)?;
        let cont = get(ml::CONTINUOUS_SHAPE)?;
        let disc = get(ml::DISCRETE_SHAPE)?;
        self.interface.version = version.first().copied().unwrap_or(f32::NAN);
        if !ml::READABLE_VERSIONS.contains(&self.interface.version) {
            return Err(load_error(
                &path,
                format!(
                    "`{}` is {}, expected {} (exports with `continuous_actions` / `discrete_actions` outputs: mlagents 0.23 and later)",
                    ml::VERSION_NUMBER,
                    self.interface.version,
                    ml::READABLE_VERSIONS.map(|v| v.to_string()).join(" or ")
                ),
            ));
        }
        let memory_size = memory.first().copied().unwrap_or(-1.0);
        if memory_size != mem as f32 {
            return Err(load_error(
                &path,
                format!(
                    "`{}` is {memory_size} but `{}` has width {mem}",
                    ml::MEMORY_SIZE,
                    ml::RECURRENT_IN
                ),
            ));
        }
        self.interface.continuous_actions = cont.first().copied().unwrap_or(0.0) as usize;
        self.interface.discrete_branches = disc.iter().map(|&v| v as usize).collect();
        if cont != [ml::CONTINUOUS_ACTIONS as f32] {
            return Err(load_error(
                &path,
                format!(
                    "`{}` is {cont:?}, expected [{}] (forward, yaw, climb)",
                    ml::CONTINUOUS_SHAPE,
                    ml::CONTINUOUS_ACTIONS
                ),
            ));
        }
        if self.interface.discrete_branches != ml::DISCRETE_BRANCHES {
            return Err(load_error(
                &path,
                format!(
                    "`{}` is {disc:?}, expected {:?} (drop seed, save location)",
                    ml::DISCRETE_SHAPE,
                    ml::DISCRETE_BRANCHES
                ),
            ));
        }
        Ok(())
    }

    /// Runs the model on a batch; `agents[k]` owns `obs[k]` (its memory is fed); `extra`
    /// names f32 outputs to return as well.
    fn run(
        &mut self,
        agents: &[usize],
        obs: &[Observation],
        extra: &[&str],
    ) -> Result<RunOutput, PolicyError> {
        let b = obs.len();
        let m = self.interface.memory_size;
        self.camera_buf.clear();
        self.vector_buf.clear();
        for o in obs {
            self.camera_buf.extend_from_slice(&o.camera);
            o.extend_vector(self.interface.layout, &mut self.vector_buf);
        }
        let backend_err = |e: ort::Error| PolicyError::Backend(e.to_string());
        let px = IMAGE_PX;
        let mut inputs: Vec<(Cow<'_, str>, SessionInputValue<'_>)> = vec![
            (
                Cow::from(self.interface.camera.name.as_str()),
                TensorRef::from_array_view(([b, 1, px, px], &self.camera_buf[..]))
                    .map_err(backend_err)?
                    .into(),
            ),
            (
                Cow::from(self.interface.vector.name.as_str()),
                TensorRef::from_array_view((
                    [b, self.interface.layout.vector_len()],
                    &self.vector_buf[..],
                ))
                .map_err(backend_err)?
                .into(),
            ),
        ];
        if let Some(port) = &self.interface.action_masks {
            self.mask_buf.clear();
            self.mask_buf.resize(b * ml::MASK_WIDTH, 1.0);
            inputs.push((
                Cow::from(port.name.as_str()),
                TensorRef::from_array_view(([b, ml::MASK_WIDTH], &self.mask_buf[..]))
                    .map_err(backend_err)?
                    .into(),
            ));
        }
        if let Some(port) = &self.interface.recurrent_in {
            let most = agents.iter().copied().max().map_or(0, |a| a + 1);
            if self.memory.len() < most {
                self.memory.resize(most, vec![0.0; m]);
            }
            self.memory_buf.clear();
            for &a in agents {
                self.memory_buf.extend_from_slice(&self.memory[a]);
            }
            inputs.push((
                Cow::from(port.name.as_str()),
                TensorRef::from_array_view(([b, 1, m], &self.memory_buf[..]))
                    .map_err(backend_err)?
                    .into(),
            ));
        }
        inputs.extend(self.noise.feed(agents).map_err(backend_err)?);
        let sampled = matches!(self.actions, Actions::Sampled { .. });
        let cont_name = match (&self.interface.continuous, sampled) {
            (Some(p), true) => p.name.clone(),
            _ => self.interface.det_continuous.name.clone(),
        };
        let disc_name = match (&self.interface.discrete, sampled) {
            (Some(p), true) => p.name.clone(),
            _ => self.interface.det_discrete.name.clone(),
        };
        let k = match self.fixed.iter().position(|(n, _)| *n == b) {
            Some(k) => k,
            None => {
                // A copy fixed to this batch size, made once; the free-batch model if not.
                let fixed = crate::onnx_writer::with_fixed_batch(&self.bytes, b as i64)
                    .map_err(|e| e.to_string())
                    .and_then(|bytes| {
                        let env = ENVIRONMENT.get().ok_or("backend not initialised")?;
                        new_session(env, &bytes).map_err(|e| e.to_string())
                    });
                if let Err(e) = &fixed {
                    tracing::warn!(model = %self.path.display(), batch = b, error = %e, "no fixed-batch copy; running the model as written");
                }
                self.fixed.push((b, fixed.ok()));
                self.fixed.len() - 1
            }
        };
        let session = match &mut self.fixed[k].1 {
            Some(s) => s,
            None => &mut self.session,
        };
        let outputs = session.run(inputs).map_err(backend_err)?;
        let f32s = |name: &str| -> Result<Vec<f32>, PolicyError> {
            let value = outputs
                .get(name)
                .ok_or_else(|| PolicyError::Backend(format!("output `{name}` missing")))?;
            let (_, data) = value.try_extract_tensor::<f32>().map_err(backend_err)?;
            Ok(data.to_vec())
        };
        let continuous = f32s(&cont_name)?;
        let discrete = {
            let value = outputs
                .get(disc_name.as_str())
                .ok_or_else(|| PolicyError::Backend(format!("output `{disc_name}` missing")))?;
            let (_, data) = value.try_extract_tensor::<i64>().map_err(backend_err)?;
            data.to_vec()
        };
        let memory = if m > 0 {
            Some(f32s(ml::RECURRENT_OUT)?)
        } else {
            None
        };
        let mut extras = Vec::new();
        for name in extra {
            extras.push(((*name).to_owned(), f32s(name)?));
        }
        let want = |what: &str, got: usize, per: usize| {
            if got == b * per {
                Ok(())
            } else {
                Err(PolicyError::Backend(format!(
                    "{what} output has {got} values for a batch of {b}, expected {}",
                    b * per
                )))
            }
        };
        want("continuous", continuous.len(), ml::CONTINUOUS_ACTIONS)?;
        want("discrete", discrete.len(), ml::DISCRETE_BRANCHES.len())?;
        if let Some(mem) = &memory {
            want("recurrent", mem.len(), m)?;
        }
        Ok(RunOutput {
            continuous,
            discrete,
            memory,
            extras,
        })
    }
}

/// A model run the way [`OnnxPolicy`] runs it (random nodes rewritten, optimisation level 3,
/// one thread), fed and read by tensor name, whatever its interface: for tests against another
/// runtime's outputs, and for models that do not fit `paper-v1`.
pub struct RawModel {
    session: Session,
    noise: NoiseStreams,
}

impl fmt::Debug for RawModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("RawModel")
            .field("noise_inputs", &self.noise.inputs.len())
            .finish_non_exhaustive()
    }
}

/// One output of [`RawModel::run`].
#[derive(Debug, Clone, PartialEq)]
pub struct RawOutput {
    /// Its name.
    pub name: String,
    /// Its shape.
    pub shape: Vec<usize>,
    /// Its values, row-major, widened to f64 (f32, i64 and i32 outputs).
    pub values: Vec<f64>,
}

impl RawModel {
    /// Loads `path` on `backend` (initialising it for this process).
    pub fn load(path: &Path, backend: Backend, actions: Actions) -> Result<Self, PolicyError> {
        let (session, _, noise) = open(path, backend, actions)?;
        Ok(RawModel { session, noise })
    }

    /// Runs once on f32 `inputs` (name, shape, row-major data). Row `r` of every noise input
    /// is drawn from drone `r`'s stream, the batch being the first input's first dimension.
    pub fn run(
        &mut self,
        inputs: &[(&str, &[usize], &[f32])],
    ) -> Result<Vec<RawOutput>, PolicyError> {
        let backend_err = |e: ort::Error| PolicyError::Backend(e.to_string());
        let rows = inputs
            .first()
            .and_then(|(_, shape, _)| shape.first())
            .copied()
            .unwrap_or(1);
        let agents: Vec<usize> = (0..rows).collect();
        let mut feed: Vec<(Cow<'_, str>, SessionInputValue<'_>)> = Vec::new();
        for (name, shape, data) in inputs {
            feed.push((
                Cow::from(*name),
                TensorRef::from_array_view((shape.to_vec(), *data))
                    .map_err(backend_err)?
                    .into(),
            ));
        }
        feed.extend(self.noise.feed(&agents).map_err(backend_err)?);
        let outputs = self.session.run(feed).map_err(backend_err)?;
        let mut out = Vec::new();
        for (name, value) in outputs.iter() {
            let (shape, values) = match value.dtype() {
                ValueType::Tensor { ty, .. } if *ty == TensorElementType::Float32 => {
                    widened(value.try_extract_tensor::<f32>(), f64::from)
                }
                ValueType::Tensor { ty, .. } if *ty == TensorElementType::Int64 => {
                    widened(value.try_extract_tensor::<i64>(), |v| v as f64)
                }
                ValueType::Tensor { ty, .. } if *ty == TensorElementType::Int32 => {
                    widened(value.try_extract_tensor::<i32>(), f64::from)
                }
                other => {
                    return Err(PolicyError::Backend(format!(
                        "output `{name}` is a {other:?}; only f32, i64 and i32 tensors are read"
                    )));
                }
            }
            .map_err(backend_err)?;
            out.push(RawOutput {
                name: name.to_owned(),
                shape,
                values,
            });
        }
        Ok(out)
    }
}

/// Reads `path`, rewrites it for `actions` ([`prepare`]) and opens a session on `backend`
/// (initialising it for this process): the session, the bytes it runs, and its noise.
fn open(
    path: &Path,
    backend: Backend,
    actions: Actions,
) -> Result<(Session, Vec<u8>, NoiseStreams), PolicyError> {
    init_backend(backend)?;
    let original =
        std::fs::read(path).map_err(|e| load_error(path, format!("cannot read: {e}")))?;
    let env = ENVIRONMENT
        .get()
        .ok_or_else(|| PolicyError::Backend("backend not initialised".into()))?;
    let (bytes, noise) =
        prepare(env, &original, actions).map_err(|e| load_error(path, e.for_backend(backend)))?;
    let session = new_session(env, &bytes)
        .map_err(|e| load_error(path, format!("not a loadable ONNX model ({backend}): {e}")))?;
    Ok((session, bytes, noise))
}

/// An extracted tensor's shape and values, widened to f64.
fn widened<T: Copy>(
    extracted: ort::Result<(&ort::value::Shape, &[T])>,
    to_f64: fn(T) -> f64,
) -> ort::Result<(Vec<usize>, Vec<f64>)> {
    let (shape, data) = extracted?;
    Ok((
        shape.iter().map(|&d| d as usize).collect(),
        data.iter().map(|&v| to_f64(v)).collect(),
    ))
}

/// One noise input of a sampled rewrite.
#[derive(Debug, Clone, PartialEq)]
struct NoiseInput {
    name: String,
    /// Values per row.
    width: usize,
    kind: Noise,
}

/// The sub-seed stream of policy sampling (`reforest_bridge::seed::sub_seed`).
const STREAM_SAMPLING: u64 = 0x5A4D_504C; // "SMPL"

/// The noise inputs of a rewritten model and the streams they are drawn from: one
/// generator per drone (agent id), seeded by a sub-seed of the scenario seed, so what a drone
/// draws does not depend on the other drones in its batch.
#[derive(Debug, Clone)]
struct NoiseStreams {
    seed: u64,
    inputs: Vec<NoiseInput>,
    /// By agent id, grown on demand.
    streams: Vec<ChaCha8Rng>,
    /// The last draws, one buffer per input, `[rows, width]`.
    bufs: Vec<Vec<f32>>,
}

impl NoiseStreams {
    fn new(seed: u64, inputs: Vec<NoiseInput>) -> Self {
        let bufs = vec![Vec::new(); inputs.len()];
        NoiseStreams {
            seed,
            inputs,
            streams: Vec::new(),
            bufs,
        }
    }

    /// Draws one step's noise for `agents`, row by row, each from its own drone's stream.
    fn fill(&mut self, agents: &[usize]) {
        if self.inputs.is_empty() {
            return;
        }
        let most = agents.iter().copied().max().map_or(0, |a| a + 1);
        while self.streams.len() < most {
            let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(self.seed, STREAM_SAMPLING));
            rng.set_stream(self.streams.len() as u64);
            self.streams.push(rng);
        }
        self.bufs.iter_mut().for_each(Vec::clear);
        for &a in agents {
            let rng = &mut self.streams[a];
            for (input, buf) in self.inputs.iter().zip(&mut self.bufs) {
                buf.extend((0..input.width).map(|_| draw(rng, input.kind)));
            }
        }
    }

    /// Draws one step's noise for `agents` and gives it as session inputs.
    fn feed(
        &mut self,
        agents: &[usize],
    ) -> Result<Vec<(Cow<'static, str>, SessionInputValue<'_>)>, ort::Error> {
        self.fill(agents);
        let rows = agents.len();
        self.inputs
            .iter()
            .zip(&self.bufs)
            .map(|(input, buf)| {
                Ok((
                    Cow::Owned(input.name.clone()),
                    TensorRef::from_array_view(([rows, input.width], &buf[..]))?.into(),
                ))
            })
            .collect()
    }
}

/// Why [`prepare`] failed: the rewrite, or the backend on the rewritten graph.
enum PrepareError {
    Rewrite(String),
    Backend(String),
}

impl PrepareError {
    fn for_backend(self, backend: Backend) -> String {
        match self {
            PrepareError::Rewrite(e) => format!("cannot rewrite its random nodes: {e}"),
            PrepareError::Backend(e) => format!("not a loadable ONNX model ({backend}): {e}"),
        }
    }
}

/// The graph a backend runs for `original` and `actions`, and the noise it is fed.
///
/// Random nodes are rewritten ([`crate::onnx_rewrite`]). For sampled actions the widths of the
/// noise inputs come from one run of the deterministic rewrite on zeros of the declared input
/// shapes (free dimensions 1), which outputs every tensor a node samples like.
fn prepare(
    env: &ort::environment::Environment,
    original: &[u8],
    actions: Actions,
) -> Result<(Vec<u8>, NoiseStreams), PrepareError> {
    // A file that is no ONNX protobuf at all is said to be one thing: not loadable.
    rewrite::describe(original)
        .map_err(|e| PrepareError::Backend(format!("not an ONNX protobuf ({e})")))?;
    let random = rewrite::random_nodes(original).map_err(PrepareError::Rewrite)?;
    let seed = match actions {
        Actions::Sampled { seed } if !random.is_empty() => seed,
        _ => {
            let bytes = if random.is_empty() {
                original.to_vec()
            } else {
                rewrite::rewrite(original, &random, Draws::Deterministic)
                    .map_err(PrepareError::Rewrite)?
            };
            return Ok((bytes, NoiseStreams::new(0, Vec::new())));
        }
    };
    let det = rewrite::rewrite(original, &random, Draws::Probe).map_err(PrepareError::Rewrite)?;
    let backend = |e: ort::Error| PrepareError::Backend(e.to_string());
    let mut probe = new_session(env, &det).map_err(backend)?;
    let zeros: Vec<(String, Vec<i64>, TensorElementType)> = probe
        .inputs()
        .iter()
        .map(|i| {
            let (ty, shape) =
                tensor_type(i.name(), "input", i.dtype()).map_err(PrepareError::Backend)?;
            Ok((
                i.name().to_owned(),
                shape.iter().map(|&d| d.max(1)).collect(),
                ty,
            ))
        })
        .collect::<Result<_, PrepareError>>()?;
    let mut inputs: Vec<(Cow<'_, str>, SessionInputValue<'_>)> = Vec::new();
    for (name, shape, ty) in &zeros {
        let n = shape.iter().product::<i64>() as usize;
        let value: SessionInputValue<'_> = match ty {
            TensorElementType::Float32 => {
                ort::value::Tensor::from_array((shape.clone(), vec![0.0f32; n]))
                    .map_err(backend)?
                    .into()
            }
            TensorElementType::Int64 => {
                ort::value::Tensor::from_array((shape.clone(), vec![0i64; n]))
                    .map_err(backend)?
                    .into()
            }
            other => {
                return Err(PrepareError::Backend(format!(
                    "input `{name}` is {other:?}; only Float32 and Int64 inputs are supported"
                )));
            }
        };
        inputs.push((Cow::from(name.clone()), value));
    }
    let outputs = probe.run(inputs).map_err(backend)?;
    let mut noise = Vec::new();
    for (k, node) in random.iter().enumerate() {
        let name = format!("{}{k}", rewrite::LIKE_PREFIX);
        let shape = outputs
            .get(name.as_str())
            .ok_or_else(|| PrepareError::Backend(format!("output `{name}` missing")))?
            .try_extract_tensor::<f32>()
            .map_err(backend)?
            .0
            .to_vec();
        let width = match shape[..] {
            [_, w] if w >= 1 => w as usize,
            _ => {
                return Err(PrepareError::Rewrite(format!(
                    "node `{}` ({}) samples like a tensor of shape {shape:?}; only [B,W] is supported",
                    node.name, node.op
                )));
            }
        };
        noise.push(NoiseInput {
            name: format!("{}{k}", rewrite::NOISE_PREFIX),
            width,
            kind: node.distribution.noise(),
        });
    }
    drop(outputs);
    let widths: Vec<usize> = noise.iter().map(|n| n.width).collect();
    let bytes = rewrite::rewrite(original, &random, Draws::Inputs(&widths))
        .map_err(PrepareError::Rewrite)?;
    Ok((bytes, NoiseStreams::new(seed, noise)))
}

/// One draw: uniform in the open interval (0, 1), or standard normal (Box-Muller, in f64
/// through `libm`, so every machine draws the same bits).
fn draw(rng: &mut ChaCha8Rng, kind: Noise) -> f32 {
    match kind {
        Noise::Uniform => open_unit_f32(rng.next_u32()),
        Noise::Normal => {
            let (u1, u2) = (open_unit_f64(rng.next_u32()), open_unit_f64(rng.next_u32()));
            (libm::sqrt(-2.0 * libm::log(u1)) * libm::cos(std::f64::consts::TAU * u2)) as f32
        }
    }
}

/// 23 random bits centred in their cell, `(k + 0.5) / 2^23`: exact in f32, so never 0 and
/// never 1 (with 24 bits the top cell rounds to 1.0, and a Gumbel draw of 1 is infinite).
fn open_unit_f32(bits: u32) -> f32 {
    ((bits >> 9) as f32 + 0.5) * (1.0 / (1u32 << 23) as f32)
}

/// 32 random bits centred in their cell, in f64: never 0, never 1.
fn open_unit_f64(bits: u32) -> f64 {
    (f64::from(bits) + 0.5) / 4_294_967_296.0
}

/// One inference's outputs, flattened row-major.
#[derive(Debug, Clone, PartialEq)]
struct RunOutput {
    continuous: Vec<f32>,
    discrete: Vec<i64>,
    memory: Option<Vec<f32>>,
    extras: Vec<(String, Vec<f32>)>,
}

impl Policy for OnnxPolicy {
    fn name(&self) -> String {
        self.path
            .file_stem()
            .map_or_else(|| "onnx".into(), |s| s.to_string_lossy().into_owned())
    }

    fn act(&mut self, obs: &[Observation], out: &mut Vec<PolicyAction>) -> Result<(), PolicyError> {
        let agents: Vec<usize> = (0..obs.len()).collect();
        self.act_for(&agents, obs, out)
    }

    /// Actions as the model gives them (finite values clamped to -1..1; a NaN or infinity is
    /// passed on, for the agent core to count and send as 0).
    fn act_for(
        &mut self,
        agents: &[usize],
        obs: &[Observation],
        out: &mut Vec<PolicyAction>,
    ) -> Result<(), PolicyError> {
        out.clear();
        if obs.is_empty() {
            return Ok(());
        }
        if self.row_by_row && obs.len() > 1 {
            let mut one = Vec::new();
            for k in 0..obs.len() {
                self.act_for(&agents[k..=k], &obs[k..=k], &mut one)?;
                out.extend_from_slice(&one);
            }
            return Ok(());
        }
        let run = self.run(agents, obs, &[])?;
        if let Some(mem) = &run.memory {
            let m = self.interface.memory_size;
            for (&a, new) in agents.iter().zip(mem.chunks_exact(m)) {
                let slot = &mut self.memory[a];
                slot.copy_from_slice(new);
                for v in slot.iter_mut().filter(|v| !v.is_finite()) {
                    *v = 0.0;
                }
            }
        }
        for (i, c) in run
            .continuous
            .chunks_exact(ml::CONTINUOUS_ACTIONS)
            .enumerate()
        {
            let mut continuous = [0.0f32; 3];
            for (dst, &v) in continuous.iter_mut().zip(c) {
                *dst = if v.is_finite() { v.clamp(-1.0, 1.0) } else { v };
            }
            let d = &run.discrete[2 * i..2 * i + 2];
            out.push(PolicyAction {
                continuous,
                drop_seed: d[0] == 1,
                save_location: d[1] == 1,
            });
        }
        Ok(())
    }

    fn reset(&mut self, agent: usize) {
        if let Some(mem) = self.memory.get_mut(agent) {
            mem.iter_mut().for_each(|v| *v = 0.0);
        }
    }
}

impl OnnxPolicy {
    /// One test inference on `obs`: the raw deterministic or sampled outputs (continuous
    /// flattened, then discrete), as `reforest model inspect` prints them.
    pub fn test_inference(
        &mut self,
        obs: &[Observation],
    ) -> Result<(Vec<f32>, Vec<i64>), PolicyError> {
        if self.row_by_row && obs.len() > 1 {
            let (mut c, mut d) = (Vec::new(), Vec::new());
            for (k, o) in obs.iter().enumerate() {
                let run = self.run(&[k], std::slice::from_ref(o), &[])?;
                c.extend(run.continuous);
                d.extend(run.discrete);
            }
            return Ok((c, d));
        }
        let agents: Vec<usize> = (0..obs.len()).collect();
        let run = self.run(&agents, obs, &[])?;
        Ok((run.continuous, run.discrete))
    }
}

/// A session on the process's backend: graph optimisation level 3, one thread.
fn new_session(env: &ort::environment::Environment, bytes: &[u8]) -> ort::Result<Session> {
    Session::builder(env)?
        .with_optimization_level(GraphOptimizationLevel::Level3)?
        .with_intra_threads(1)?
        .commit_from_memory(bytes)
}

/// Finds and checks the interface's tensors by name and rank.
fn find_interface(session: &Session) -> Result<Interface, String> {
    // An ML-Agents 1.x file fails every later check; say what it is instead.
    let outputs: Vec<&str> = session.outputs().iter().map(|o| o.name()).collect();
    let legacy: Vec<&str> = ml::LEGACY_OUTPUTS
        .into_iter()
        .filter(|l| outputs.contains(l))
        .collect();
    if !legacy.is_empty()
        && ![ml::CONTINUOUS, ml::DISCRETE]
            .iter()
            .any(|o| outputs.contains(o))
    {
        return Err(format!(
            "is an ML-Agents 1.x export (outputs `{}`): it has no `{}` / `{}` outputs, which this runtime reads; export the policy again with ML-Agents 2.0 or later",
            legacy.join("`, `"),
            ml::CONTINUOUS,
            ml::DISCRETE
        ));
    }
    let mut camera = None;
    let mut vector = None;
    let mut layout = Layout::PaperV1;
    let mut action_masks = None;
    let mut recurrent_in = None;
    for input in session.inputs() {
        let name = input.name();
        if name.starts_with(rewrite::NOISE_PREFIX) {
            continue; // the rewrite's, fed by the policy itself
        }
        let (ty, shape) = tensor_type(name, "input", input.dtype())?;
        expect_f32(name, "input", ty)?;
        let port = Port {
            name: name.to_owned(),
            shape: shape.clone(),
        };
        match (name, shape.len()) {
            (ml::ACTION_MASKS, _) => {
                expect_shape(name, &shape, &[-1, ml::MASK_WIDTH as i64])?;
                action_masks = Some(port);
            }
            (ml::RECURRENT_IN, _) => {
                if shape.len() != 3 || shape[1] != 1 || shape[2] <= 0 {
                    return Err(format!(
                        "input `{name}` has shape {}, expected [B,1,M] with M = memory_size",
                        shape_str(&shape)
                    ));
                }
                recurrent_in = Some(port);
            }
            (_, 4) => {
                if camera.is_some() {
                    return Err(format!(
                        "has two rank-4 (camera) inputs; a policy has one, [B,1,{IMAGE_PX},{IMAGE_PX}]"
                    ));
                }
                expect_shape(name, &shape, &[-1, 1, IMAGE_PX as i64, IMAGE_PX as i64])?;
                camera = Some(port);
            }
            (_, 2) => {
                if vector.is_some() {
                    return Err(format!(
                        "has two rank-2 (vector) inputs; a policy has one, {}",
                        vector_widths()
                    ));
                }
                let width = usize::try_from(shape.get(1).copied().unwrap_or(-1)).ok();
                match width.and_then(Layout::of_vector_len) {
                    Some(l) => {
                        expect_shape(name, &shape, &[-1, l.vector_len() as i64])?;
                        layout = l;
                    }
                    None => {
                        return Err(format!(
                            "`{name}` has shape {}, expected {}",
                            shape_str(&shape),
                            vector_widths()
                        ));
                    }
                }
                vector = Some(port);
            }
            (_, rank) => {
                return Err(format!(
                    "input `{name}` has rank {rank} ({}); expected a camera [B,1,{IMAGE_PX},{IMAGE_PX}], a vector [B,{VECTOR_LEN}], `{}` or `{}`",
                    shape_str(&shape),
                    ml::ACTION_MASKS,
                    ml::RECURRENT_IN
                ));
            }
        }
    }
    let camera = camera.ok_or_else(|| {
        format!("has no camera input: expected a rank-4 f32 input [B,1,{IMAGE_PX},{IMAGE_PX}] (ML-Agents names it `{}`)", ml::CAMERA_INPUT)
    })?;
    let vector = vector.ok_or_else(|| {
        format!("has no vector input: expected a rank-2 f32 input [B,{VECTOR_LEN}] (ML-Agents names it `{}`)", ml::VECTOR_INPUT)
    })?;

    let mut det_continuous = None;
    let mut continuous = None;
    let mut det_discrete = None;
    let mut discrete = None;
    let mut has_recurrent_out = false;
    let mut constants_seen = 0;
    let mut extra_outputs = Vec::new();
    for output in session.outputs() {
        let name = output.name();
        let (ty, shape) = tensor_type(name, "output", output.dtype())?;
        let port = || Port {
            name: name.to_owned(),
            shape: shape.clone(),
        };
        match name {
            ml::DET_CONTINUOUS | ml::CONTINUOUS => {
                expect_f32(name, "output", ty)?;
                expect_shape(name, &shape, &[-1, ml::CONTINUOUS_ACTIONS as i64])?;
                if name == ml::DET_CONTINUOUS {
                    det_continuous = Some(port());
                } else {
                    continuous = Some(port());
                }
            }
            ml::DET_DISCRETE | ml::DISCRETE => {
                if ty != TensorElementType::Int64 {
                    return Err(format!("output `{name}` is {ty:?}, expected Int64"));
                }
                expect_shape(name, &shape, &[-1, ml::DISCRETE_BRANCHES.len() as i64])?;
                if name == ml::DET_DISCRETE {
                    det_discrete = Some(port());
                } else {
                    discrete = Some(port());
                }
            }
            ml::RECURRENT_OUT => {
                expect_f32(name, "output", ty)?;
                has_recurrent_out = true;
            }
            ml::VERSION_NUMBER | ml::MEMORY_SIZE | ml::CONTINUOUS_SHAPE | ml::DISCRETE_SHAPE => {
                expect_f32(name, "output", ty)?;
                constants_seen += 1;
            }
            _ => extra_outputs.push(name.to_owned()),
        }
    }
    if recurrent_in.is_some() != has_recurrent_out {
        return Err(format!(
            "has `{}` without `{}` (or the other way round); a memory model needs both",
            ml::RECURRENT_IN,
            ml::RECURRENT_OUT
        ));
    }
    if constants_seen < 4 {
        return Err(format!(
            "lacks the interface constants: expected outputs `{}`, `{}`, `{}` and `{}`",
            ml::VERSION_NUMBER,
            ml::MEMORY_SIZE,
            ml::CONTINUOUS_SHAPE,
            ml::DISCRETE_SHAPE
        ));
    }
    // Either output of a kind will do; the deterministic one is the default.
    let det_continuous = det_continuous
        .or_else(|| continuous.clone())
        .ok_or_else(|| {
            format!(
                "has no continuous action output: expected `{}` or `{}` [B,3] f32",
                ml::DET_CONTINUOUS,
                ml::CONTINUOUS
            )
        })?;
    let det_discrete = det_discrete.or_else(|| discrete.clone()).ok_or_else(|| {
        format!(
            "has no discrete action output: expected `{}` or `{}` [B,2] i64",
            ml::DET_DISCRETE,
            ml::DISCRETE
        )
    })?;
    Ok(Interface {
        camera,
        vector,
        layout,
        action_masks,
        recurrent_in,
        det_continuous,
        continuous,
        det_discrete,
        discrete,
        version: f32::NAN,
        memory_size: 0,
        continuous_actions: 0,
        discrete_branches: Vec::new(),
        extra_outputs,
    })
}

fn tensor_type(
    name: &str,
    what: &str,
    ty: &ValueType,
) -> Result<(TensorElementType, Vec<i64>), String> {
    match ty {
        ValueType::Tensor { ty, shape, .. } => Ok((*ty, shape.iter().copied().collect())),
        other => Err(format!("{what} `{name}` is a {other:?}, expected a tensor")),
    }
}

fn expect_f32(name: &str, what: &str, ty: TensorElementType) -> Result<(), String> {
    if ty == TensorElementType::Float32 {
        Ok(())
    } else {
        Err(format!("{what} `{name}` is {ty:?}, expected Float32"))
    }
}

/// Checks `shape` against `expected`, where -1 in `expected` is the free batch dimension
/// (which the model may also fix).
fn expect_shape(name: &str, shape: &[i64], expected: &[i64]) -> Result<(), String> {
    let fits = shape.len() == expected.len()
        && shape
            .iter()
            .zip(expected)
            .all(|(&got, &want)| want < 0 || got == want);
    if fits {
        Ok(())
    } else {
        Err(format!(
            "`{name}` has shape {}, expected {}",
            shape_str(shape),
            shape_str(expected)
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_match_with_a_free_batch() {
        assert!(expect_shape("x", &[-1, 30], &[-1, 30]).is_ok());
        assert!(expect_shape("x", &[1, 30], &[-1, 30]).is_ok());
        let err = expect_shape("obs_1", &[-1, 31], &[-1, 30]).expect_err("31 is not 30");
        assert_eq!(err, "`obs_1` has shape [B,31], expected [B,30]");
    }

    #[test]
    fn uniform_noise_is_never_0_nor_1() {
        // With 24 bits the top cell, 1 - 2^-25, rounded to 1.0 in f32: a Gumbel draw of +inf.
        for bits in [0, 1 << 9, u32::MAX - (1 << 9), u32::MAX] {
            let u = open_unit_f32(bits);
            assert!(
                u > 0.0 && u < 1.0 && (-(-u.ln()).ln()).is_finite(),
                "{bits}: {u}"
            );
            let w = open_unit_f64(bits);
            assert!(w > 0.0 && w < 1.0, "{bits}: {w}");
        }
    }

    #[test]
    fn each_drone_draws_from_its_own_stream_whatever_the_batch() {
        let input = |name: &str, width, kind| NoiseInput {
            name: name.into(),
            width,
            kind,
        };
        let inputs = vec![input("n", 3, Noise::Normal), input("u", 2, Noise::Uniform)];
        let mut batched = NoiseStreams::new(5, inputs.clone());
        batched.fill(&[2, 0]);
        let mut alone = NoiseStreams::new(5, inputs);
        alone.fill(&[0]);
        assert_eq!(
            batched.bufs[0][3..6],
            alone.bufs[0][..3],
            "drone 0's normals"
        );
        assert_eq!(
            batched.bufs[1][2..4],
            alone.bufs[1][..2],
            "drone 0's uniforms"
        );
        assert_ne!(
            batched.bufs[0][..3],
            alone.bufs[0][..3],
            "drone 2 draws otherwise"
        );
        alone.fill(&[0]);
        assert_ne!(
            batched.bufs[0][3..6],
            alone.bufs[0][..3],
            "the next step draws anew"
        );
    }

    #[test]
    fn backends_parse_by_name() {
        assert_eq!("tract".parse::<Backend>(), Ok(Backend::Tract));
        assert_eq!("onnxruntime".parse::<Backend>(), Ok(Backend::OnnxRuntime));
        assert!("cuda".parse::<Backend>().is_err());
    }
}
