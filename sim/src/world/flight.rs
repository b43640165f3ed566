//! Multirotor flight model under a cascaded PID layer, integrated at the physics rate.
//!
//! Each decision step the paper's command (forward speed, yaw rate, climb rate) becomes an
//! earth-frame velocity setpoint, rotated once by the yaw at that instant, exactly as
//! ArduPilot treats a body-frame velocity in GUIDED. Then, per physics step, in a fixed order:
//!
//! 1. envelope: the setpoint is shaped by the ceiling and the geofence (a P-law toward each
//!    limit, so the drone slows and stops at it rather than bouncing off);
//! 2. velocity loop: PI on the velocity error plus drag feed-forward gives an acceleration
//!    demand;
//! 3. limits: vertical first (thrust-to-weight 2, at most 0.8 g down), then the horizontal
//!    demand is cut to what the lean limit (30 degrees, ArduPilot's ANGLE_MAX) and the
//!    remaining thrust allow;
//! 4. attitude and motor lag: the achieved acceleration follows the demand through first-order
//!    lags (attitude 0.12 s, thrust 0.05 s, yaw rate 0.1 s);
//! 5. dynamics: linear drag, semi-implicit Euler for velocity then position, yaw;
//! 6. contact: the map edge is a wall; touching the ground is a landing, or a crash when the
//!    closing speed exceeds the crash speed.
//!
//! Step response (see the tests): a 0 -> 10 m/s forward step reaches 90% in under 3 s and
//! overshoots by less than 2%; climb steps overshoot by less than 2%.

use nalgebra::Vector3;
use reforest_bridge::geo::{body_to_enu, heading_enu, wrap_pi};
use reforest_bridge::vocab::normalised;

use crate::world::terrain::{HALF_MAP_M, Terrain};

/// Standard gravity, m/s^2.
pub const GRAVITY_M_S2: f64 = 9.80665;
/// Lean-angle limit, radians (ArduPilot ANGLE_MAX default 30 degrees).
pub const MAX_TILT_RAD: f64 = 30.0 * std::f64::consts::PI / 180.0;
/// `tan(MAX_TILT_RAD)`, i.e. 1 / sqrt(3).
const TAN_MAX_TILT: f64 = 0.577_350_269_189_625_8;
/// Maximum thrust over weight.
pub const THRUST_TO_WEIGHT: f64 = 2.0;
/// Strongest downward acceleration demand, as a fraction of g (motors never stop).
pub const MAX_DOWN_ACCEL_G: f64 = 0.8;
/// Time constant of the attitude loop seen as horizontal acceleration, s.
pub const ATTITUDE_TAU_S: f64 = 0.12;
/// Time constant of collective thrust, s.
pub const THRUST_TAU_S: f64 = 0.05;
/// Time constant of the yaw-rate loop, s.
pub const YAW_TAU_S: f64 = 0.1;
/// Linear aerodynamic drag, 1/s (a 10 m/s cruise costs 2.5 m/s^2, about 14 degrees of lean).
pub const DRAG_PER_S: f64 = 0.25;
/// Horizontal velocity loop gains (P 1/s, I 1/s^2); ArduPilot's PSC_VELXY_P is 2.
pub const VEL_XY_P: f64 = 1.6;
/// Horizontal velocity integral gain.
pub const VEL_XY_I: f64 = 0.3;
/// Vertical velocity loop gains; ArduPilot's PSC_VELZ_P is 5 on a stiffer thrust path.
pub const VEL_Z_P: f64 = 3.0;
/// Vertical velocity integral gain.
pub const VEL_Z_I: f64 = 0.5;
/// Integrator clamp, m/s of accumulated error.
pub const VEL_INT_MAX: f64 = 2.0;
/// The integrators run only while the velocity error is below this, m/s (integral
/// separation): a large step does not wind them up, so it settles without a slow tail.
pub const VEL_INT_ZONE_M_S: f64 = 0.5;
/// Gain of the approach laws toward the ceiling and the fence, 1/s.
pub const ENVELOPE_GAIN_PER_S: f64 = 0.8;
/// The geofence, metres inside the map edge.
pub const FENCE_MARGIN_M: f64 = 5.0;

/// Limits that turn the normalised paper command into physical setpoints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightLimits {
    /// Forward speed at command 1, m/s.
    pub max_forward_m_s: f64,
    /// Yaw rate at command 1, rad/s.
    pub max_yaw_rate_rad_s: f64,
    /// Climb rate at command 1, m/s.
    pub max_climb_m_s: f64,
    /// Ceiling above ground, m.
    pub ceiling_agl_m: f64,
    /// Closing speed with the ground above which contact is a crash, m/s.
    pub crash_speed_m_s: f64,
}

impl FlightLimits {
    /// From the scenario's drone config.
    pub fn from_config(d: &crate::world::config::DroneConfig) -> Self {
        FlightLimits {
            max_forward_m_s: d.max_forward_m_s,
            max_yaw_rate_rad_s: d.max_yaw_rate_deg_s.to_radians(),
            max_climb_m_s: d.max_climb_m_s,
            ceiling_agl_m: d.ceiling_agl_m,
            crash_speed_m_s: d.crash_speed_m_s,
        }
    }

    /// Physical setpoint of a normalised command (each axis clamped to -1..1, NaN = 0, by
    /// [`reforest_bridge::vocab::normalised`]).
    pub fn command(&self, forward: f32, yaw: f32, climb: f32) -> Command {
        let [forward, yaw, climb] = normalised([forward, yaw, climb]).map(f64::from);
        Command {
            horizontal: Horizontal::Body {
                forward_m_s: forward * self.max_forward_m_s,
                right_m_s: 0.0,
            },
            yaw_rate_rad_s: yaw * self.max_yaw_rate_rad_s,
            climb_m_s: climb * self.max_climb_m_s,
        }
    }
}

/// The horizontal velocity setpoint, in the frame it was given in: the paper's command and a
/// GUIDED body-frame velocity are body-frame (rotated into the earth frame by the yaw at the
/// start of the step, as ArduPilot does on receipt); the autopilot's own modes (holds,
/// take-off, RTL, LAND) and earth-frame setpoints are earth-frame, with no round trip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Horizontal {
    /// Body frame, m/s.
    Body {
        /// Forward (negative = backward).
        forward_m_s: f64,
        /// Rightward: never part of the paper's command (always 0 there).
        right_m_s: f64,
    },
    /// Earth frame, m/s.
    Earth {
        /// East.
        east_m_s: f64,
        /// North.
        north_m_s: f64,
    },
}

impl Default for Horizontal {
    fn default() -> Self {
        Horizontal::Body {
            forward_m_s: 0.0,
            right_m_s: 0.0,
        }
    }
}

impl Horizontal {
    /// A body-frame forward speed, m/s.
    pub fn forward(forward_m_s: f64) -> Horizontal {
        Horizontal::Body {
            forward_m_s,
            right_m_s: 0.0,
        }
    }

    /// In the earth frame, ENU (east, north), for a drone with NED yaw `yaw_rad`.
    pub fn to_enu(self, yaw_rad: f64) -> (f64, f64) {
        match self {
            Horizontal::Body {
                forward_m_s,
                right_m_s,
            } => body_to_enu(yaw_rad, forward_m_s, right_m_s),
            Horizontal::Earth {
                east_m_s,
                north_m_s,
            } => (east_m_s, north_m_s),
        }
    }
}

/// A command in physical units: horizontal velocity, yaw rate (clockwise seen from above,
/// i.e. NED), climb rate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// Horizontal velocity, body or earth frame.
    pub horizontal: Horizontal,
    /// Yaw rate, rad/s, positive turns right.
    pub yaw_rate_rad_s: f64,
    /// Climb rate, m/s, positive up.
    pub climb_m_s: f64,
}

/// One vehicle's dynamic state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightState {
    /// Position, m, earth frame ENU, origin at the map centre.
    pub pos_enu_m: Vector3<f64>,
    /// Velocity, m/s, earth frame ENU.
    pub vel_enu_m_s: Vector3<f64>,
    /// Achieved thrust acceleration beyond hover, m/s^2, earth frame ENU.
    pub accel_enu_m_s2: Vector3<f64>,
    /// Yaw, radians, NED convention (0 = north, clockwise positive), in (-pi, pi].
    pub yaw_rad: f64,
    /// Yaw rate, rad/s, clockwise positive.
    pub yaw_rate_rad_s: f64,
    /// Velocity-loop integrator, m/s, earth frame ENU.
    pub vel_int_enu_m_s: Vector3<f64>,
    /// On the ground (motors idle, no horizontal motion).
    pub landed: bool,
}

impl FlightState {
    /// A vehicle sitting on the ground at `pos_enu_m`, facing `yaw_rad`.
    pub fn landed_at(pos_enu_m: Vector3<f64>, yaw_rad: f64) -> Self {
        FlightState {
            pos_enu_m,
            vel_enu_m_s: Vector3::zeros(),
            accel_enu_m_s2: Vector3::zeros(),
            yaw_rad,
            yaw_rate_rad_s: 0.0,
            vel_int_enu_m_s: Vector3::zeros(),
            landed: true,
        }
    }

    /// Forward unit vector, ENU, horizontal.
    pub fn heading_enu(&self) -> Vector3<f64> {
        let (e, n) = heading_enu(self.yaw_rad);
        Vector3::new(e, n, 0.0)
    }
}

/// What happened during one decision step of flight.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FlightOutcome {
    /// Hit the ground at this closing speed, m/s (faster than the crash speed).
    pub crash_speed_m_s: Option<f64>,
    /// Touched down gently this step.
    pub touched_down: bool,
    /// Pressed against the map edge this step.
    pub fence_hit: bool,
    /// Path length flown this step (its chord), m.
    pub distance_m: f64,
}

/// First-order lag factor for one step `dt` with time constant `tau` (exact discretisation
/// would need `exp`; this form is stable for any `dt` and needs no transcendental).
#[inline]
fn lag(dt: f64, tau: f64) -> f64 {
    dt / (tau + dt)
}

/// Flies one decision step: `substeps` physics steps of `dt_s` each under `cmd`.
pub fn fly(
    state: &mut FlightState,
    cmd: &Command,
    limits: &FlightLimits,
    terrain: &Terrain,
    substeps: u32,
    dt_s: f64,
) -> FlightOutcome {
    let mut step = FlightStep::begin(state, cmd, terrain, substeps, dt_s);
    for _ in 0..substeps {
        step.substep(state, limits, terrain);
    }
    step.finish(state)
}

/// Flies one decision step for a whole swarm: `states[i]` under `cmds[i]` where `fly[i]`,
/// giving `outcomes[i]`. The arithmetic per drone is exactly [`fly`]'s (same bits); the
/// sub-steps of a few drones are interleaved so that their independent dependency chains
/// overlap in the CPU, which a single drone's strictly serial sub-steps cannot.
// The arguments are [`fly`]'s, per drone and shared; bundling them would only hide that.
#[allow(clippy::too_many_arguments)]
pub fn fly_swarm(
    states: &mut [FlightState],
    cmds: &[Command],
    fly: &[bool],
    limits: &FlightLimits,
    terrain: &Terrain,
    substeps: u32,
    dt_s: f64,
    outcomes: &mut [FlightOutcome],
) {
    const LANES: usize = 4;
    let n = states.len();
    let mut base = 0;
    while base < n {
        let lanes = LANES.min(n - base);
        let mut steps: [Option<FlightStep>; LANES] = [None; LANES];
        for (l, slot) in steps.iter_mut().enumerate().take(lanes) {
            let i = base + l;
            if fly[i] {
                *slot = Some(FlightStep::begin(
                    &states[i], &cmds[i], terrain, substeps, dt_s,
                ));
            }
        }
        for _ in 0..substeps {
            for (l, slot) in steps.iter_mut().enumerate().take(lanes) {
                if let Some(step) = slot {
                    step.substep(&mut states[base + l], limits, terrain);
                }
            }
        }
        for (l, slot) in steps.iter().enumerate().take(lanes) {
            outcomes[base + l] = slot
                .map(|s| s.finish(&states[base + l]))
                .unwrap_or_default();
        }
        base += lanes;
    }
}

/// One decision step of flight in progress: what stays fixed across its sub-steps.
#[derive(Debug, Clone, Copy)]
struct FlightStep {
    /// Earth-frame velocity setpoint, m/s, ENU.
    sp: Vector3<f64>,
    /// Yaw-rate setpoint, rad/s.
    yaw_rate_sp: f64,
    /// Climb setpoint, m/s (take-off when positive).
    climb_sp: f64,
    dt_s: f64,
    k_att: f64,
    k_thr: f64,
    k_yaw: f64,
    /// Ground under the drone, m (fixed when contact is impossible this step).
    ground_m: f64,
    contact_possible: bool,
    start_enu_m: Vector3<f64>,
    /// A crash ended the step early.
    done: bool,
    out: FlightOutcome,
}

impl FlightStep {
    fn begin(
        state: &FlightState,
        cmd: &Command,
        terrain: &Terrain,
        substeps: u32,
        dt_s: f64,
    ) -> Self {
        // A body-frame setpoint is rotated into the earth frame once, as ArduPilot does on
        // receipt.
        let (sp_east, sp_north) = cmd.horizontal.to_enu(state.yaw_rad);
        let ground_m = terrain.height_at(state.pos_enu_m.x, state.pos_enu_m.y);
        // Ground contact is impossible this step if the drone cannot close the gap: it moves
        // at most (|v| + a_max t) t, and the ground rises at most sqrt(2) max_gradient per
        // metre of that. Then the ground under the start stands in for every sub-step (the
        // ceiling law is soft anyway) and the per-sub-step terrain queries are skipped: most
        // of a flight.
        let step_s = dt_s * f64::from(substeps);
        let reach_m =
            (state.vel_enu_m_s.norm() + THRUST_TO_WEIGHT * GRAVITY_M_S2 * step_s) * step_s;
        let contact_possible = state.landed
            || state.pos_enu_m.z - ground_m <= 1.0 + reach_m * (1.0 + 1.5 * terrain.max_gradient());
        FlightStep {
            sp: Vector3::new(sp_east, sp_north, cmd.climb_m_s),
            yaw_rate_sp: cmd.yaw_rate_rad_s,
            climb_sp: cmd.climb_m_s,
            dt_s,
            k_att: lag(dt_s, ATTITUDE_TAU_S),
            k_thr: lag(dt_s, THRUST_TAU_S),
            k_yaw: lag(dt_s, YAW_TAU_S),
            ground_m,
            contact_possible,
            start_enu_m: state.pos_enu_m,
            done: false,
            out: FlightOutcome::default(),
        }
    }

    /// One physics step, in the module's fixed order.
    #[inline]
    fn substep(&mut self, state: &mut FlightState, limits: &FlightLimits, terrain: &Terrain) {
        if self.done {
            return;
        }
        let dt_s = self.dt_s;
        if state.landed {
            if self.climb_sp <= 0.0 {
                state.vel_enu_m_s = Vector3::zeros();
                state.accel_enu_m_s2 = Vector3::zeros();
                state.yaw_rate_rad_s = 0.0;
                state.pos_enu_m.z = self.ground_m;
                return;
            }
            state.landed = false; // Take-off.
        }
        let p = state.pos_enu_m;
        let agl_m = p.z - self.ground_m;
        let fence = HALF_MAP_M - FENCE_MARGIN_M;

        // 1. Envelope: approach laws toward the ceiling and the fence.
        let mut v_sp = self.sp;
        v_sp.z = v_sp
            .z
            .min(ENVELOPE_GAIN_PER_S * (limits.ceiling_agl_m - agl_m));
        v_sp.x = v_sp.x.clamp(
            ENVELOPE_GAIN_PER_S * (-fence - p.x),
            ENVELOPE_GAIN_PER_S * (fence - p.x),
        );
        v_sp.y = v_sp.y.clamp(
            ENVELOPE_GAIN_PER_S * (-fence - p.y),
            ENVELOPE_GAIN_PER_S * (fence - p.y),
        );

        // 2. Velocity loop.
        let err = v_sp - state.vel_enu_m_s;
        let int = state.vel_int_enu_m_s.zip_map(&err, |i, e| {
            if e.abs() < VEL_INT_ZONE_M_S {
                (i + e * dt_s).clamp(-VEL_INT_MAX, VEL_INT_MAX)
            } else {
                i
            }
        });
        let mut demand = Vector3::new(
            VEL_XY_P * err.x + VEL_XY_I * int.x,
            VEL_XY_P * err.y + VEL_XY_I * int.y,
            VEL_Z_P * err.z + VEL_Z_I * int.z,
        ) + v_sp * DRAG_PER_S;

        // 3. Limits: vertical first, then what lean and thrust leave for horizontal.
        let az = demand.z.clamp(
            -MAX_DOWN_ACCEL_G * GRAVITY_M_S2,
            (THRUST_TO_WEIGHT - 1.0) * GRAVITY_M_S2,
        );
        let lift = GRAVITY_M_S2 + az;
        let thrust_max = THRUST_TO_WEIGHT * GRAVITY_M_S2;
        // Below 1.7 g of lift the lean limit binds before the thrust limit: skip the root.
        let ah_max = if lift < 1.7 * GRAVITY_M_S2 {
            lift * TAN_MAX_TILT
        } else {
            (lift * TAN_MAX_TILT).min((thrust_max * thrust_max - lift * lift).max(0.0).sqrt())
        };
        let ah2 = demand.x * demand.x + demand.y * demand.y;
        let saturated = ah2 > ah_max * ah_max || az != demand.z;
        if ah2 > ah_max * ah_max {
            let s = ah_max / ah2.sqrt();
            demand.x *= s;
            demand.y *= s;
        }
        demand.z = az;
        // Conditional integration: a saturated loop does not wind up.
        if !saturated {
            state.vel_int_enu_m_s = int;
        }

        // 4. Attitude and motor lag.
        let a = &mut state.accel_enu_m_s2;
        a.x += (demand.x - a.x) * self.k_att;
        a.y += (demand.y - a.y) * self.k_att;
        a.z += (demand.z - a.z) * self.k_thr;
        state.yaw_rate_rad_s += (self.yaw_rate_sp - state.yaw_rate_rad_s) * self.k_yaw;

        // 5. Dynamics.
        let acc = state.accel_enu_m_s2 - state.vel_enu_m_s * DRAG_PER_S;
        state.vel_enu_m_s += acc * dt_s;
        state.pos_enu_m += state.vel_enu_m_s * dt_s;
        state.yaw_rad = wrap_pi(state.yaw_rad + state.yaw_rate_rad_s * dt_s);

        // 6. Contact: the map edge, then the ground.
        for axis in 0..2 {
            if state.pos_enu_m[axis].abs() > HALF_MAP_M {
                state.pos_enu_m[axis] = state.pos_enu_m[axis].clamp(-HALF_MAP_M, HALF_MAP_M);
                state.vel_enu_m_s[axis] = 0.0;
                state.accel_enu_m_s2[axis] = 0.0;
                self.out.fence_hit = true;
            }
        }
        if !self.contact_possible {
            return;
        }
        self.ground_m = terrain.height_at(state.pos_enu_m.x, state.pos_enu_m.y);
        let agl_new = state.pos_enu_m.z - self.ground_m;
        if agl_new <= 0.0 {
            let closing_m_s = (agl_m - agl_new) / dt_s;
            state.pos_enu_m.z = self.ground_m;
            state.vel_enu_m_s = Vector3::zeros();
            state.accel_enu_m_s2 = Vector3::zeros();
            state.vel_int_enu_m_s = Vector3::zeros();
            state.yaw_rate_rad_s = 0.0;
            state.landed = true;
            if closing_m_s > limits.crash_speed_m_s {
                self.out.crash_speed_m_s = Some(closing_m_s);
                self.done = true;
                return;
            }
            self.out.touched_down = true;
        }
    }

    fn finish(self, state: &FlightState) -> FlightOutcome {
        let mut out = self.out;
        // The chord of one 0.1 s step is the arc to within 0.1 % at full yaw rate.
        out.distance_m = (state.pos_enu_m - self.start_enu_m).norm();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::config::DroneConfig;

    fn flat() -> Terrain {
        // Difficulty 1 at a coarse grid: 10 m of gentle relief; tests fly high above it.
        Terrain::generate(7, 1, 10.0)
    }

    fn airborne(terrain: &Terrain, agl: f64) -> FlightState {
        let mut s = FlightState::landed_at(
            Vector3::new(0.0, 0.0, terrain.height_at(0.0, 0.0) + agl),
            0.0,
        );
        s.landed = false;
        s
    }

    fn limits() -> FlightLimits {
        FlightLimits::from_config(&DroneConfig::default())
    }

    /// One 0.1 s decision step at 100 Hz under the default limits.
    fn step(s: &mut FlightState, t: &Terrain, cmd: Command) -> FlightOutcome {
        fly(s, &cmd, &limits(), t, 10, 0.01)
    }

    /// Flies `steps` decision steps of 0.1 s at 100 Hz, returning a sampled signal.
    fn run(
        s: &mut FlightState,
        t: &Terrain,
        cmd: Command,
        steps: usize,
        probe: impl Fn(&FlightState) -> f64,
    ) -> Vec<f64> {
        (0..steps)
            .map(|_| {
                fly(s, &cmd, &limits(), t, 10, 0.01);
                probe(s)
            })
            .collect()
    }

    #[test]
    fn forward_step_settles_without_overshoot() {
        let t = flat();
        let mut s = airborne(&t, 50.0);
        let cmd = Command {
            horizontal: Horizontal::forward(10.0),
            ..Default::default()
        };
        let v = run(&mut s, &t, cmd, 100, |s| s.vel_enu_m_s.y);
        let peak = v.iter().cloned().fold(0.0, f64::max);
        let t90 = v.iter().position(|&x| x >= 9.0).expect("reaches 90%") as f64 * 0.1;
        assert!(peak < 10.2, "overshoot: peak {peak}");
        assert!(t90 < 3.0, "90% after {t90} s");
        assert!((v[99] - 10.0).abs() < 0.05, "settled at {}", v[99]);
        // Facing north, so all of it is north: no sideways drift.
        assert!(s.vel_enu_m_s.x.abs() < 1e-9);
        // The lean limit holds: the achieved acceleration never exceeds g tan(30 deg).
    }

    #[test]
    fn climb_and_descent_steps_settle() {
        let t = flat();
        for climb in [5.0, -5.0, 2.0] {
            let mut s = airborne(&t, 60.0);
            let v = run(
                &mut s,
                &t,
                Command {
                    climb_m_s: climb,
                    ..Default::default()
                },
                40,
                |s| s.vel_enu_m_s.z,
            );
            let peak = v.iter().map(|x| x * climb.signum()).fold(0.0, f64::max);
            assert!(peak < climb.abs() * 1.02, "climb {climb}: peak {peak}");
            assert!(
                (v[39] - climb).abs() < 0.05,
                "climb {climb}: settled at {}",
                v[39]
            );
        }
    }

    #[test]
    fn yaw_rate_tracks_and_turns_right() {
        let t = flat();
        let mut s = airborne(&t, 50.0);
        let rate = 50f64.to_radians();
        let r = run(
            &mut s,
            &t,
            Command {
                yaw_rate_rad_s: rate,
                ..Default::default()
            },
            20,
            |s| s.yaw_rate_rad_s,
        );
        assert!((r[19] - rate).abs() < 1e-3);
        // Two seconds at ~50 deg/s from north: heading about 95 degrees clockwise (east-ish).
        assert!(
            s.yaw_rad > 80f64.to_radians() && s.yaw_rad < 100f64.to_radians(),
            "{}",
            s.yaw_rad.to_degrees()
        );
        assert!(s.heading_enu().x > 0.9);
    }

    #[test]
    fn lean_limit_caps_acceleration() {
        let t = flat();
        let mut s = airborne(&t, 50.0);
        let lim = FlightLimits {
            max_forward_m_s: 30.0,
            ..limits()
        };
        for _ in 0..30 {
            fly(&mut s, &lim.command(1.0, 0.0, 0.0), &lim, &t, 10, 0.01);
            let ah = s.accel_enu_m_s2.xy().norm();
            assert!(ah <= GRAVITY_M_S2 * libm::tan(MAX_TILT_RAD) + 1e-9, "{ah}");
        }
    }

    #[test]
    fn ceiling_holds() {
        let t = flat();
        let mut s = airborne(&t, 100.0);
        run(
            &mut s,
            &t,
            Command {
                climb_m_s: 5.0,
                ..Default::default()
            },
            300,
            |_| 0.0,
        );
        let agl = s.pos_enu_m.z - t.height_at(s.pos_enu_m.x, s.pos_enu_m.y);
        assert!(
            agl <= limits().ceiling_agl_m + 0.5 && agl > limits().ceiling_agl_m - 1.0,
            "agl {agl}"
        );
    }

    #[test]
    fn geofence_stops_the_drone_inside_the_map() {
        let t = flat();
        let mut s = airborne(&t, 50.0);
        s.pos_enu_m.y = 500.0;
        let out: Vec<_> = (0..400)
            .map(|_| step(&mut s, &t, limits().command(1.0, 0.0, 0.0)))
            .collect();
        assert!(
            s.pos_enu_m.y <= HALF_MAP_M && s.pos_enu_m.y > HALF_MAP_M - FENCE_MARGIN_M - 1.0,
            "y {}",
            s.pos_enu_m.y
        );
        assert!(s.vel_enu_m_s.y.abs() < 0.1);
        assert!(
            out.iter().all(|o| !o.fence_hit),
            "the approach law stops it before the wall"
        );
        // A drone placed beyond the edge is pushed back inside and the hit reported.
        s.pos_enu_m.y = 700.0;
        let o = step(&mut s, &t, Command::default());
        assert!(o.fence_hit && s.pos_enu_m.y <= HALF_MAP_M);
    }

    #[test]
    fn gentle_touchdown_lands_and_fast_impact_crashes() {
        let t = flat();
        // Descending at 1 m/s from 3 m: a landing.
        let mut s = airborne(&t, 3.0);
        let mut landed = false;
        for _ in 0..60 {
            let o = step(
                &mut s,
                &t,
                Command {
                    climb_m_s: -1.0,
                    ..Default::default()
                },
            );
            assert!(o.crash_speed_m_s.is_none());
            landed |= o.touched_down;
        }
        assert!(landed && s.landed);
        assert_eq!(s.pos_enu_m.z, t.height_at(s.pos_enu_m.x, s.pos_enu_m.y));
        // Landed drones stay put under forward commands, and take off on a climb command.
        let before = s.pos_enu_m;
        step(&mut s, &t, limits().command(1.0, 0.0, 0.0));
        assert_eq!(s.pos_enu_m, before);
        step(&mut s, &t, limits().command(0.0, 0.0, 1.0));
        assert!(!s.landed && s.pos_enu_m.z > before.z);
        // Full descent from 40 m: a crash, reported with its speed.
        let mut s = airborne(&t, 40.0);
        let crash = (0..200).find_map(|_| {
            step(
                &mut s,
                &t,
                Command {
                    climb_m_s: -5.0,
                    ..Default::default()
                },
            )
            .crash_speed_m_s
        });
        let speed = crash.expect("crashes");
        assert!(speed > 4.0 && speed < 6.0, "{speed}");
        // Never below the ground.
        assert!(s.pos_enu_m.z >= t.height_at(s.pos_enu_m.x, s.pos_enu_m.y));
    }

    #[test]
    fn swarm_flight_is_bit_identical_to_one_by_one() {
        let t = Terrain::generate(3, 8, 4.0);
        let lim = limits();
        let starts: Vec<FlightState> = (0..7)
            .map(|i| {
                let (x, y) = (i as f64 * 40.0 - 120.0, 30.0 * i as f64);
                let mut s = FlightState::landed_at(
                    Vector3::new(x, y, t.height_at(x, y) + 2.0 * i as f64),
                    0.3 * i as f64,
                );
                s.landed = i == 0;
                s
            })
            .collect();
        let cmds: Vec<Command> = (0..7)
            .map(|i| {
                lim.command(
                    1.0 - 0.3 * i as f32,
                    0.5 - 0.2 * i as f32,
                    0.4 - 0.25 * i as f32,
                )
            })
            .collect();
        let active: Vec<bool> = (0..7).map(|i| i != 5).collect();
        let mut one = starts.clone();
        let mut swarm = starts.clone();
        for _ in 0..120 {
            let mut outs = vec![FlightOutcome::default(); 7];
            fly_swarm(&mut swarm, &cmds, &active, &lim, &t, 10, 0.01, &mut outs);
            for i in 0..7 {
                let o = if active[i] {
                    fly(&mut one[i], &cmds[i], &lim, &t, 10, 0.01)
                } else {
                    FlightOutcome::default()
                };
                assert_eq!(o, outs[i], "drone {i}");
                assert_eq!(one[i], swarm[i], "drone {i}");
            }
        }
        assert_eq!(swarm[5], starts[5], "an inactive drone does not move");
    }

    #[test]
    fn nan_commands_are_zero() {
        let c = limits().command(f32::NAN, f32::INFINITY, -7.0);
        assert_eq!(
            c,
            Command {
                horizontal: Horizontal::forward(0.0),
                yaw_rate_rad_s: 0.0,
                climb_m_s: -5.0
            }
        );
    }
}
