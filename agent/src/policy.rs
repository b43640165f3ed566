//! Policies behind one trait: given a batch of observations, one action per drone.
//!
//! The ONNX policy (ML-Agents interface) lives in `crate::onnx_policy` (feature `onnx`); here
//! are the trait, `from_spec` (a policy from its command-line spelling, feature `onnx`), and
//! the two policies that need no model: [`ScriptedPolicy`], the baseline that plays the task from the observation alone, and
//! [`RandomPolicy`].

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use reforest_bridge::Setpoint;
use reforest_bridge::geo::{wrap_pi, yaw_of_enu};
use reforest_bridge::image::IMAGE_PX;
use reforest_bridge::vocab::CommandScale;
use thiserror::Error;

use crate::observation::{CURRENT_FRAME, HEIGHT_SCALE_M, Observation, POSITION_SCALE_M, feature};

/// One drone's decision: the paper's three continuous actions (-1..1) and two discrete ones.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PolicyAction {
    /// Forward, yaw (right positive), climb, each -1..1.
    pub continuous: [f32; 3],
    /// Discrete action 0: release the seed.
    pub drop_seed: bool,
    /// Discrete action 1: store the current position in the memory slot.
    pub save_location: bool,
}

impl PolicyAction {
    /// The setpoint this action asks for (clamped, NaN as 0).
    pub fn setpoint(&self, scale: &CommandScale) -> Setpoint {
        scale.setpoint(self.continuous)
    }
}

/// A policy could not act.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PolicyError {
    /// The backend failed, or cannot be started.
    #[error("policy backend: {0}")]
    Backend(String),
    /// The model file does not fit the interface (the message names expected and actual).
    #[error("{0}")]
    Model(String),
}

/// A decision maker for a batch of drones.
pub trait Policy: std::fmt::Debug + Send {
    /// A short name for logs and result tables.
    fn name(&self) -> String;

    /// One action per observation, in order, written to `out` (cleared first).
    fn act(&mut self, obs: &[Observation], out: &mut Vec<PolicyAction>) -> Result<(), PolicyError>;

    /// Like [`Policy::act`], where `agents[k]` is the drone `obs[k]` belongs to: policies
    /// with per-drone state (a recurrent memory) keep it by this id, so a batch may hold any
    /// subset of the drones in any order.
    fn act_for(
        &mut self,
        _agents: &[usize],
        obs: &[Observation],
        out: &mut Vec<PolicyAction>,
    ) -> Result<(), PolicyError> {
        self.act(obs, out)
    }

    /// Drone `agent`'s episode restarted (respawn, new take-off).
    fn reset(&mut self, _agent: usize) {}
}

#[cfg(feature = "onnx")]
/// A policy from its command-line spelling: `scripted`, `random`, or a path to an `.onnx` file
/// run on `backend`, acting on its deterministic or (seeded) sampled outputs as `actions`
/// says. `seed` seeds the random policy.
pub fn from_spec(
    spec: &str,
    backend: crate::onnx_policy::Backend,
    actions: crate::onnx_policy::Actions,
    seed: u64,
) -> Result<Box<dyn Policy>, PolicyError> {
    let builtin = |what: &str| -> Result<(), PolicyError> {
        if actions == crate::onnx_policy::Actions::Deterministic {
            Ok(())
        } else {
            Err(PolicyError::Model(format!(
                "{what}: sampling (--stochastic) applies to ONNX policies only"
            )))
        }
    };
    match spec {
        "scripted" => {
            builtin(spec)?;
            Ok(Box::new(ScriptedPolicy::default()))
        }
        "random" => {
            builtin(spec)?;
            Ok(Box::new(RandomPolicy::new(seed)))
        }
        path => {
            let path = std::path::Path::new(path);
            if !path.exists() {
                return Err(PolicyError::Model(format!(
                    "{}: no such file (expected `scripted`, `random`, or an .onnx file)",
                    path.display()
                )));
            }
            Ok(Box::new(crate::onnx_policy::OnnxPolicy::load(
                path, backend, actions,
            )?))
        }
    }
}

/// Uniform random continuous actions and rare discrete ones, from a seed.
#[derive(Debug, Clone)]
pub struct RandomPolicy {
    rng: ChaCha8Rng,
    /// Chance per step of releasing the seed.
    pub drop_prob: f64,
    /// Chance per step of saving the location.
    pub save_prob: f64,
}

impl RandomPolicy {
    /// A random policy drawing from `seed`.
    pub fn new(seed: u64) -> Self {
        RandomPolicy {
            rng: ChaCha8Rng::seed_from_u64(seed),
            drop_prob: 0.002,
            save_prob: 0.01,
        }
    }
}

impl Policy for RandomPolicy {
    fn name(&self) -> String {
        "random".into()
    }

    fn act(&mut self, obs: &[Observation], out: &mut Vec<PolicyAction>) -> Result<(), PolicyError> {
        out.clear();
        for _ in obs {
            let continuous = [
                self.rng.random_range(-1.0..=1.0),
                self.rng.random_range(-1.0..=1.0),
                self.rng.random_range(-1.0..=1.0),
            ];
            let drop_seed = self.rng.random_bool(self.drop_prob);
            let save_location = self.rng.random_bool(self.save_prob);
            out.push(PolicyAction {
                continuous,
                drop_seed,
                save_location,
            });
        }
        Ok(())
    }
}

/// Canopy is darker than this on the camera (the world renders it at 0.18 +- shading).
pub const CANOPY_BELOW: f32 = 0.32;
/// Grass lies between these grey levels (0.50 +- shading).
pub const GRASS_RANGE: (f32, f32) = (0.36, 0.64);

/// What the scripted pilot reads off the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraSummary {
    /// Canopy pixels in the frame.
    pub canopy: usize,
    /// Share of grass in the central 4 x 4 pixels.
    pub grass_centre: f32,
    /// Mean column of the canopy pixels, -1 (left edge) .. 1 (right edge); 0 without canopy.
    pub canopy_side: f32,
}

/// Reads the camera: how much forest there is, and on which side.
pub fn summarize_camera(camera: &[f32]) -> CameraSummary {
    let (mut canopy, mut col_sum, mut grass_c) = (0usize, 0.0f32, 0usize);
    for (i, &v) in camera.iter().enumerate() {
        let (row, col) = (i / IMAGE_PX, i % IMAGE_PX);
        if v < CANOPY_BELOW && v > 0.0 {
            canopy += 1;
            col_sum += col as f32;
        }
        if (6..10).contains(&row)
            && (6..10).contains(&col)
            && (GRASS_RANGE.0..=GRASS_RANGE.1).contains(&v)
        {
            grass_c += 1;
        }
    }
    let half = (IMAGE_PX as f32 - 1.0) / 2.0;
    let canopy_side = if canopy > 0 {
        (col_sum / canopy as f32 - half) / half
    } else {
        0.0
    };
    CameraSummary {
        canopy,
        grass_centre: grass_c as f32 / 16.0,
        canopy_side,
    }
}

/// The baseline pilot, from the observation alone: climb to a cruise height, fly out
/// turning toward forest the camera sees, drop over grass with trees in view, fly home on
/// the station vector and descend onto the pad to be serviced; drop anyway and head home
/// when the battery runs low.
#[derive(Debug, Clone)]
pub struct ScriptedPolicy {
    /// Cruise height above ground, m.
    pub cruise_agl_m: f32,
    /// Canopy pixels in view that make a spot worth a drop.
    pub min_canopy_px: usize,
    /// Below this battery the drone drops and returns.
    pub return_battery: f32,
}

impl Default for ScriptedPolicy {
    fn default() -> Self {
        ScriptedPolicy {
            cruise_agl_m: 20.0,
            min_canopy_px: 12,
            return_battery: 0.45,
        }
    }
}

impl ScriptedPolicy {
    /// The action for one observation.
    pub fn decide(&self, o: &Observation) -> PolicyAction {
        use feature::*;
        let f = &o.vector[CURRENT_FRAME..];
        let agl = f[AGL] * HEIGHT_SCALE_M;
        let (px, py) = (
            f[POSITION_EAST] * POSITION_SCALE_M,
            f[POSITION_NORTH] * POSITION_SCALE_M,
        );
        let heading = yaw_of_enu(f[HEADING_EAST], f[HEADING_NORTH]);
        let (to_e, to_n) = (
            f[STATION_EAST] * POSITION_SCALE_M,
            f[STATION_NORTH] * POSITION_SCALE_M,
        );
        let (has_seed, battery) = (f[HAS_SEED] > 0.5, f[BATTERY]);
        let dist = to_e.hypot(to_n);
        let steer = |bearing: f32| (wrap_pi(bearing - heading) / 0.6).clamp(-1.0, 1.0);
        let hold_height = |target: f32| ((target - agl) / 5.0).clamp(-1.0, 1.0);

        if !has_seed {
            // Home: fly the station vector at cruise height, then let down onto the pad.
            let bearing = yaw_of_enu(to_e, to_n);
            let yaw = steer(bearing);
            if dist > 6.0 {
                let forward = (dist / 40.0).clamp(0.15, 1.0)
                    * libm::cosf(wrap_pi(bearing - heading)).max(0.0);
                return PolicyAction {
                    continuous: [forward, yaw, hold_height(self.cruise_agl_m)],
                    ..Default::default()
                };
            }
            let forward = (dist / 20.0) * libm::cosf(wrap_pi(bearing - heading)).max(0.0);
            let climb = if agl > 6.0 { -0.5 } else { -0.12 };
            return PolicyAction {
                continuous: [forward, yaw, climb],
                ..Default::default()
            };
        }
        if agl < self.cruise_agl_m * 0.75 {
            return PolicyAction {
                continuous: [0.2, 0.0, 1.0],
                ..Default::default()
            };
        }
        let cam = summarize_camera(&o.camera);
        let worth_it = cam.canopy >= self.min_canopy_px && cam.grass_centre >= 0.75;
        if worth_it || battery < self.return_battery {
            return PolicyAction {
                continuous: [0.0, 0.0, hold_height(self.cruise_agl_m)],
                drop_seed: true,
                save_location: worth_it,
            };
        }
        // Search: keep inside the map, turn toward forest the camera sees, else a wide spiral.
        let yaw = if px.abs() > 500.0 || py.abs() > 500.0 {
            steer(yaw_of_enu(-px, -py))
        } else if cam.canopy > 0 {
            cam.canopy_side.clamp(-1.0, 1.0) * 0.8
        } else {
            0.12
        };
        PolicyAction {
            continuous: [1.0, yaw, hold_height(self.cruise_agl_m)],
            ..Default::default()
        }
    }
}

impl Policy for ScriptedPolicy {
    fn name(&self) -> String {
        "scripted".into()
    }

    fn act(&mut self, obs: &[Observation], out: &mut Vec<PolicyAction>) -> Result<(), PolicyError> {
        out.clear();
        out.extend(obs.iter().map(|o| self.decide(o)));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::VECTOR_LEN;

    /// An observation with the current frame's features set as given.
    fn obs(
        agl_m: f32,
        heading_deg: f32,
        to_station_en: (f32, f32),
        seed: bool,
        battery: f32,
        camera: [f32; 256],
    ) -> Observation {
        use feature::*;
        let mut vector = [0.0f32; VECTOR_LEN];
        let f = &mut vector[CURRENT_FRAME..];
        f[AGL] = agl_m / HEIGHT_SCALE_M;
        let h = heading_deg.to_radians();
        f[HEADING_EAST] = h.sin();
        f[HEADING_NORTH] = h.cos();
        f[STATION_EAST] = to_station_en.0 / POSITION_SCALE_M;
        f[STATION_NORTH] = to_station_en.1 / POSITION_SCALE_M;
        f[HAS_SEED] = if seed { 1.0 } else { 0.0 };
        f[BATTERY] = battery;
        Observation {
            vector,
            camera,
            ..Observation::default()
        }
    }

    fn grass_with_trees_on_the_left() -> [f32; 256] {
        let mut c = [0.5f32; 256];
        for row in 0..16 {
            for col in 0..3 {
                c[row * 16 + col] = 0.18;
            }
        }
        c
    }

    #[test]
    fn camera_summary_finds_the_forest_side() {
        let s = summarize_camera(&grass_with_trees_on_the_left());
        assert_eq!(s.canopy, 48);
        assert_eq!(s.grass_centre, 1.0);
        assert!(s.canopy_side < -0.8, "{}", s.canopy_side);
        let bare = summarize_camera(&[0.8; 256]);
        assert_eq!((bare.canopy, bare.grass_centre), (0, 0.0));
    }

    #[test]
    fn scripted_decisions_table() {
        let p = ScriptedPolicy::default();
        let grass = [0.5f32; 256];
        // Low with a seed: climb first.
        let a = p.decide(&obs(3.0, 0.0, (0.0, 0.0), true, 1.0, grass));
        assert_eq!(a.continuous[2], 1.0);
        assert!(!a.drop_seed);
        // Over grass with forest in view: drop, and remember the spot.
        let a = p.decide(&obs(
            20.0,
            0.0,
            (300.0, 0.0),
            true,
            0.9,
            grass_with_trees_on_the_left(),
        ));
        assert!(a.drop_seed && a.save_location);
        // Forest ahead-left but the centre is forest too: no drop, turn toward it (left).
        let mut cam = [0.5f32; 256];
        for (i, v) in cam.iter_mut().enumerate() {
            if i % 16 < 9 {
                *v = 0.18;
            }
        }
        let a = p.decide(&obs(20.0, 0.0, (300.0, 0.0), true, 0.9, cam));
        assert!(!a.drop_seed && a.continuous[1] < 0.0 && a.continuous[0] == 1.0);
        // Battery low: drop wherever it is.
        let a = p.decide(&obs(20.0, 0.0, (300.0, 0.0), true, 0.3, [0.8; 256]));
        assert!(a.drop_seed && !a.save_location);
        // No seed, station due east while facing north: turn right, fly on.
        let a = p.decide(&obs(20.0, 0.0, (200.0, 0.0), false, 0.8, grass));
        assert!(a.continuous[1] > 0.9 && !a.drop_seed);
        // No seed, over the pad, high: descend.
        let a = p.decide(&obs(15.0, 0.0, (1.0, 1.0), false, 0.8, grass));
        assert!(a.continuous[2] < -0.3);
    }

    #[test]
    fn random_policy_is_seeded_and_in_range() {
        let batch = vec![obs(10.0, 0.0, (0.0, 0.0), true, 1.0, [0.5; 256]); 4];
        let run = |seed| {
            let mut p = RandomPolicy::new(seed);
            let mut all = Vec::new();
            let mut out = Vec::new();
            for _ in 0..50 {
                p.act(&batch, &mut out).expect("acts");
                all.extend(out.iter().copied());
            }
            all
        };
        let a = run(3);
        assert_eq!(a, run(3));
        assert_ne!(a, run(4));
        assert_eq!(a.len(), 200);
        assert!(
            a.iter()
                .all(|x| x.continuous.iter().all(|v| (-1.0..=1.0).contains(v)))
        );
    }
}
