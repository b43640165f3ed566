//! The Python module `reforest_train._native`: [`crate::VecEnv`] over the buffer protocol.
//! Python owns the arrays (numpy, C-contiguous); Rust copies into and out of them. The
//! friendly wrappers (numpy allocation, PettingZoo) live in `train/python/reforest_train`.

use pyo3::buffer::PyBuffer;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::vec_env::{Buffers, Potential, VecEnv, VecEnvConfig};
use reforest_agent::mlagents::{CONTINUOUS_ACTIONS, DISCRETE_BRANCHES};
use reforest_agent::observation::{Layout, VECTOR_LEN};
use reforest_bridge::image::IMAGE_BYTES;

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// Batched training env: `worlds` worlds of `drones` drones, flat arrays.
#[pyclass(name = "VecEnv", module = "reforest_train._native", unsendable)]
struct PyVecEnv {
    inner: VecEnv,
    continuous: Vec<f32>,
    discrete: Vec<i64>,
    out: Buffers,
}

fn read<T: pyo3::buffer::Element + Copy + Default>(
    py: Python<'_>,
    buf: &PyBuffer<T>,
    into: &mut [T],
    what: &str,
) -> PyResult<()> {
    if buf.item_count() != into.len() {
        return Err(value_error(format!(
            "{what}: {} values, expected {}",
            buf.item_count(),
            into.len()
        )));
    }
    buf.copy_to_slice(py, into)
}

fn write<T: pyo3::buffer::Element + Copy>(
    py: Python<'_>,
    buf: &PyBuffer<T>,
    from: &[T],
    what: &str,
) -> PyResult<()> {
    if buf.item_count() != from.len() || buf.readonly() {
        return Err(value_error(format!(
            "{what}: a writable buffer of {} values expected, got {}",
            from.len(),
            buf.item_count()
        )));
    }
    buf.copy_from_slice(py, from)
}

fn bytes(flags: &[bool]) -> Vec<u8> {
    flags.iter().map(|&b| u8::from(b)).collect()
}

impl PyVecEnv {
    fn write_observations(
        &self,
        py: Python<'_>,
        camera: &PyBuffer<f32>,
        vector: &PyBuffer<f32>,
        active: &PyBuffer<u8>,
    ) -> PyResult<()> {
        write(py, camera, &self.out.camera, "camera")?;
        write(py, vector, &self.out.vector, "vector")?;
        write(py, active, &bytes(&self.out.active), "active")
    }
}

#[pymethods]
impl PyVecEnv {
    #[new]
    #[pyo3(signature = (seeds, worlds=1, drones=10, difficulty=5, communication=true, episode_steps=5000, respawn=true, layout="paper-v1"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        seeds: Vec<u64>,
        worlds: usize,
        drones: usize,
        difficulty: u8,
        communication: bool,
        episode_steps: u64,
        respawn: bool,
        layout: &str,
    ) -> PyResult<Self> {
        let layout = Layout::parse(layout).ok_or_else(|| {
            let known: Vec<&str> = Layout::ALL.iter().map(|l| l.name()).collect();
            value_error(format!("layout {layout:?}: expected one of {known:?}"))
        })?;
        let inner = VecEnv::new(VecEnvConfig {
            seeds,
            worlds,
            drones,
            difficulty,
            communication,
            episode_steps,
            respawn,
            layout,
            ..VecEnvConfig::default()
        })
        .map_err(value_error)?;
        let n = inner.num_agents();
        Ok(PyVecEnv {
            inner,
            continuous: vec![0.0; n * CONTINUOUS_ACTIONS],
            discrete: vec![0; n * DISCRETE_BRANCHES.len()],
            out: Buffers::with_layout(n, layout),
        })
    }

    /// Agents in all worlds (worlds x drones).
    #[getter]
    fn num_agents(&self) -> usize {
        self.inner.num_agents()
    }

    /// The seed world `w` currently flies.
    /// The world of every episode that starts from now on (terrain difficulty 1..10, the
    /// station's least distance to any tree in m, 0..300, the paper's 100; the height above
    /// the pad a seedless drone is serviced from, m, 0..100, the paper's 3).
    fn set_curriculum(
        &mut self,
        difficulty: u8,
        station_clearance_m: f64,
        service_max_agl_m: f64,
    ) -> PyResult<()> {
        self.inner
            .set_curriculum(difficulty, station_clearance_m, service_max_agl_m)
            .map_err(value_error)
    }

    /// Seeds released in every world since the env was made, over all episodes.
    fn drops_total(&self) -> u64 {
        self.inner.drops_total()
    }

    fn seed_of(&self, w: usize) -> PyResult<u64> {
        if w >= self.inner.config().worlds {
            return Err(value_error(format!("world {w} does not exist")));
        }
        Ok(self.inner.seed_of(w))
    }

    /// Restarts every world on its next seed; writes camera (N*CAMERA_PIXELS f32) and vector
    /// (N*VECTOR_LEN f32).
    fn reset(
        &mut self,
        py: Python<'_>,
        camera: PyBuffer<f32>,
        vector: PyBuffer<f32>,
        active: PyBuffer<u8>,
    ) -> PyResult<()> {
        self.inner.reset(&mut self.out).map_err(value_error)?;
        self.write_observations(py, &camera, &vector, &active)
    }

    /// One step of every world: reads continuous (N*3 f32) and discrete (N*2 i64), writes
    /// camera, vector, active, reward (N f32), terminated and truncated (N u8).
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        py: Python<'_>,
        continuous: PyBuffer<f32>,
        discrete: PyBuffer<i64>,
        camera: PyBuffer<f32>,
        vector: PyBuffer<f32>,
        active: PyBuffer<u8>,
        reward: PyBuffer<f32>,
        terminated: PyBuffer<u8>,
        truncated: PyBuffer<u8>,
    ) -> PyResult<()> {
        read(py, &continuous, &mut self.continuous, "continuous")?;
        read(py, &discrete, &mut self.discrete, "discrete")?;
        let Self {
            inner,
            continuous: c,
            discrete: d,
            out,
        } = self;
        py.allow_threads(|| inner.step(c, d, out))
            .map_err(value_error)?;
        self.write_observations(py, &camera, &vector, &active)?;
        write(py, &reward, &self.out.reward, "reward")?;
        write(py, &terminated, &bytes(&self.out.terminated), "terminated")?;
        write(py, &truncated, &bytes(&self.out.truncated), "truncated")
    }

    /// The last observations of the episodes the last `step` truncated, as that step would
    /// have returned them had the episodes gone on: writes camera, vector, active and the
    /// potentials (N x len(POTENTIALS)) as `step` and `potentials` do; zeros and inactive
    /// for the agents of every other world. For a bootstrap at truncation.
    fn final_observations(
        &self,
        py: Python<'_>,
        camera: PyBuffer<f32>,
        vector: PyBuffer<f32>,
        active: PyBuffer<u8>,
        potentials: PyBuffer<f32>,
    ) -> PyResult<()> {
        write(py, &camera, &self.out.final_camera, "camera")?;
        write(py, &vector, &self.out.final_vector, "vector")?;
        write(py, &active, &bytes(&self.out.final_active), "active")?;
        write(py, &potentials, &self.out.final_potentials, "potentials")
    }

    /// The shaping potentials of every agent's current state (the last `reset` or `step`):
    /// writes N x len(POTENTIALS) f32, agent-major, in the order of `POTENTIALS`
    /// (`reforest_sim`'s `Env::*_potential`), for potential-based shaping.
    fn potentials(&self, py: Python<'_>, into: PyBuffer<f32>) -> PyResult<()> {
        write(py, &into, &self.out.potentials, "potentials")
    }

    /// The scripted baseline's actions for the current observations (the last `reset` or
    /// `step`): writes continuous (N*3 f32, -1..1) and discrete (N*2 i64). A teacher for
    /// behaviour cloning.
    fn scripted_actions(
        &self,
        py: Python<'_>,
        continuous: PyBuffer<f32>,
        discrete: PyBuffer<i64>,
    ) -> PyResult<()> {
        let n = self.inner.num_agents();
        let (mut c, mut d) = (vec![0.0f32; 3 * n], vec![0i64; 2 * n]);
        self.out.scripted_actions(&mut c, &mut d);
        write(py, &continuous, &c, "continuous")?;
        write(py, &discrete, &d, "discrete")
    }

    /// Per world, per drone: the paper's counters as dicts.
    fn counters(&self, py: Python<'_>) -> PyResult<Vec<Vec<PyObject>>> {
        self.inner
            .counters()
            .iter()
            .map(|world| {
                world
                    .iter()
                    .map(|c| {
                        let d = pyo3::types::PyDict::new(py);
                        d.set_item("cumulative_reward", c.cumulative_reward)?;
                        d.set_item("drops", c.drops)?;
                        d.set_item("drop_proximity_reward", c.drop_proximity_reward)?;
                        d.set_item("distance_bonus_reward", c.distance_bonus_reward)?;
                        d.set_item("out_of_energy", c.out_of_energy)?;
                        d.set_item("recharges", c.recharges)?;
                        d.set_item("crashes", c.crashes)?;
                        Ok(d.into_any().unbind())
                    })
                    .collect()
            })
            .collect()
    }
}

/// The observation layout's numbers, from the constants the builder writes with, so the
/// trainer never re-types an index: `OBSERVATION_FEATURES` maps each feature's name to its
/// index within a frame (`vector[CURRENT_FRAME + i]` is feature `i` now, `vector[i]` the step
/// before).
fn add_layout(m: &Bound<'_, PyModule>) -> PyResult<()> {
    use reforest_agent::observation::{
        CURRENT_FRAME, FRAME_FEATURES, HEIGHT_SCALE_M, POSITION_SCALE_M, STACK, feature,
    };
    use reforest_bridge::image::IMAGE_PX;
    m.add("OBSERVATION_LAYOUT", reforest_agent::OBSERVATION_LAYOUT)?;
    let features = pyo3::types::PyDict::new(m.py());
    for (name, index) in feature::ALL {
        features.set_item(name, index)?;
    }
    m.add("OBSERVATION_FEATURES", features)?;
    m.add("FRAME_FEATURES", FRAME_FEATURES)?;
    m.add("FRAME_STACK", STACK)?;
    m.add("VECTOR_LEN", VECTOR_LEN)?;
    m.add("CURRENT_FRAME", CURRENT_FRAME)?;
    m.add("CAMERA_SHAPE", (1usize, IMAGE_PX, IMAGE_PX))?;
    m.add("CAMERA_PIXELS", IMAGE_BYTES)?;
    m.add("HEIGHT_SCALE_M", HEIGHT_SCALE_M)?;
    m.add("POSITION_SCALE_M", POSITION_SCALE_M)?;
    // paper-v2: per frame the first V2_OWN_FEATURES of paper-v1's frame, then V2_MESSAGES
    // slots of V2_MESSAGE_FEATURES (named V2_MESSAGE_NAMES).
    use reforest_agent::observation::v2;
    m.add("V2_LAYOUT", v2::LAYOUT)?;
    m.add("V2_OWN_FEATURES", v2::OWN_FEATURES)?;
    m.add("V2_MESSAGES", v2::MESSAGES)?;
    m.add("V2_MESSAGE_FEATURES", v2::MESSAGE_FEATURES)?;
    m.add("V2_MESSAGE_NAMES", v2::MESSAGE_NAMES.to_vec())?;
    m.add("V2_FRAME_FEATURES", v2::FRAME_FEATURES)?;
    m.add("V2_VECTOR_LEN", v2::VECTOR_LEN)?;
    m.add("V2_CURRENT_FRAME", v2::CURRENT_FRAME)?;
    Ok(())
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyVecEnv>()?;
    let potentials: Vec<&str> = Potential::ALL.iter().map(|p| p.name()).collect();
    m.add("POTENTIALS", potentials)?;
    // The paper's station clearance, where a curriculum ends.
    m.add(
        "STATION_TREE_CLEARANCE_M",
        reforest_sim::world::STATION_TREE_CLEARANCE_M,
    )?;
    // The paper's service ceiling above the pad, where a service curriculum ends.
    m.add(
        "STATION_SERVICE_MAX_AGL_M",
        reforest_sim::world::STATION_SERVICE_MAX_AGL_M,
    )?;
    // How this module was compiled: `maturin develop` without `--release` builds the
    // workspace's own crates (agent, bridge, this one) unoptimised, and the env steps two to
    // three times slower. The trainer warns and says so in the model card.
    m.add(
        "BUILD_PROFILE",
        if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        },
    )?;
    add_layout(m)
}
