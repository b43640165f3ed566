//! The PX4 personality (`reforest sim --autopilot px4`): PX4's custom modes and their rules,
//! arming, take-off, reposition, the offboard-loss and battery failsafes and auto-disarm, as
//! a PX4 v1.14-1.15 multicopter answers over MAVLink (`docs/px4.md` names the sources).
//!
//! Navigation is the shared flight stack: each PX4 mode flies one of the internal behaviours
//! (the ArduCopter modes, [`CopterMode`]):
//!
//! | PX4 mode (main, sub) | flies as | rules here |
//! |---|---|---|
//! | AUTO.LOITER "Hold" (4, 3), the boot mode | LOITER | reposition target (DO_REPOSITION) |
//! | AUTO.TAKEOFF (4, 2) | LOITER climbing | NAV_TAKEOFF param 7 AMSL, NaN: MIS_TAKEOFF_ALT above here; then Hold |
//! | AUTO.MISSION (4, 4) | AUTO | needs a mission |
//! | AUTO.RTL "Return" (4, 5) | RTL | RTL_RETURN_ALT |
//! | AUTO.LAND (4, 6) | LAND | |
//! | OFFBOARD (6) | GUIDED | armed: only while setpoints stream (the last within COM_OF_LOSS_T, none slower than 2 Hz); setpoints fly on the ground too (a climb takes off) |
//! | POSCTL (3), ALTCTL (2), STABILIZED (7) | POSHOLD, ALT_HOLD, STABILIZE | need manual control (RC), which SITL here has not: set while disarmed only, never armable |
//! | MANUAL, ACRO, AUTO.READY, FOLLOW, PRECLAND, RTGS | — | refused |
//!
//! While disarmed every mode it flies is accepted (PX4's `UserModeIntention`); refusals are
//! TEMPORARILY_REJECTED with "Switching to … is currently not available".

use super::*;

const MAIN_MANUAL: u32 = 1;
const MAIN_ALTCTL: u32 = 2;
const MAIN_POSCTL: u32 = 3;
const MAIN_AUTO: u32 = 4;
const MAIN_ACRO: u32 = 5;
const MAIN_OFFBOARD: u32 = reforest_bridge::vocab::PX4_MAIN_MODE_OFFBOARD;
const MAIN_STABILIZED: u32 = 7;
const SUB_READY: u32 = 1;
const SUB_TAKEOFF: u32 = 2;
const SUB_LOITER: u32 = 3;
const SUB_MISSION: u32 = 4;
const SUB_RTL: u32 = 5;
const SUB_LAND: u32 = 6;

/// PX4 1.15.0, official release: what AUTOPILOT_VERSION reports.
pub(super) const PX4_FLIGHT_SW_VERSION: u32 = (1 << 24) | (15 << 16) | 255;
/// OFFBOARD needs setpoints faster than this (PX4's documented rule), Hz.
const OFFBOARD_MIN_RATE_HZ: f64 =
    reforest_bridge::Autopilot::Px4.min_setpoint_rate_before_mode_hz() as f64;

/// How far back the setpoint rate is judged, s.
const STREAM_WINDOW_S: f64 = 2.0;

/// What a PX4 (main, sub) mode is here.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Px4Mode {
    /// A mode flown by this internal behaviour.
    Flies(CopterMode),
    /// AUTO.TAKEOFF.
    Takeoff,
    /// A PX4 mode this vehicle does not fly, by its PX4 name.
    NotHere(&'static str),
}

fn decode(main: u32, sub: u32) -> Option<Px4Mode> {
    use Px4Mode::*;
    Some(match (main, sub) {
        (MAIN_ALTCTL, _) => Flies(CopterMode::AltHold),
        (MAIN_POSCTL, _) => Flies(CopterMode::PosHold),
        (MAIN_STABILIZED, _) => Flies(CopterMode::Stabilize),
        (MAIN_OFFBOARD, _) => Flies(CopterMode::Guided),
        (MAIN_AUTO, SUB_LOITER) => Flies(CopterMode::Loiter),
        // Sub mode 0 means MISSION (Commander's rule).
        (MAIN_AUTO, 0 | SUB_MISSION) => Flies(CopterMode::Auto),
        (MAIN_AUTO, SUB_RTL) => Flies(CopterMode::Rtl),
        (MAIN_AUTO, SUB_LAND) => Flies(CopterMode::Land),
        (MAIN_AUTO, SUB_TAKEOFF) => Takeoff,
        (MAIN_MANUAL, _) => NotHere("Manual"),
        (MAIN_ACRO, _) => NotHere("Acro"),
        (MAIN_AUTO, SUB_READY) => NotHere("Ready"),
        (MAIN_AUTO, 7) => NotHere("Return to groundstation"),
        (MAIN_AUTO, 8) => NotHere("Follow Target"),
        (MAIN_AUTO, 9) => NotHere("Precision Landing"),
        _ => return None,
    })
}

/// The (main, sub) PX4 reports for an internal mode.
fn encode(mode: CopterMode, taking_off: bool) -> (u32, u32) {
    match mode {
        CopterMode::Stabilize => (MAIN_STABILIZED, 0),
        CopterMode::AltHold => (MAIN_ALTCTL, 0),
        CopterMode::PosHold => (MAIN_POSCTL, 0),
        CopterMode::Guided => (MAIN_OFFBOARD, 0),
        CopterMode::Loiter if taking_off => (MAIN_AUTO, SUB_TAKEOFF),
        CopterMode::Loiter | CopterMode::Brake => (MAIN_AUTO, SUB_LOITER),
        CopterMode::Auto => (MAIN_AUTO, SUB_MISSION),
        CopterMode::Rtl => (MAIN_AUTO, SUB_RTL),
        CopterMode::Land => (MAIN_AUTO, SUB_LAND),
    }
}

/// PX4's name (`mode_util::nav_state_names`) of a `custom_mode` (main mode in bits 16..24, sub in 24..32), as a HEARTBEAT
/// carries it: what a ground station shows.
pub fn px4_mode_name_of(custom_mode: u32) -> &'static str {
    let (main, sub) = ((custom_mode >> 16) & 0xFF, custom_mode >> 24);
    match decode(main, sub) {
        Some(Px4Mode::NotHere(name)) => name,
        Some(_) => name_of(main, sub),
        None => "Unknown",
    }
}

fn name_of(main: u32, sub: u32) -> &'static str {
    match (main, sub) {
        (MAIN_STABILIZED, _) => "Stabilized",
        (MAIN_ALTCTL, _) => "Altitude",
        (MAIN_POSCTL, _) => "Position",
        (MAIN_OFFBOARD, _) => "Offboard",
        (_, SUB_TAKEOFF) => "Takeoff",
        // Sub mode 0 means MISSION (Commander's rule).
        (MAIN_AUTO, 0) | (_, SUB_MISSION) => "Mission",
        (_, SUB_RTL) => "Return",
        (_, SUB_LAND) => "Land",
        _ => "Hold",
    }
}

/// PX4's name of an internal mode.
fn name(mode: CopterMode, taking_off: bool) -> &'static str {
    let (main, sub) = encode(mode, taking_off);
    name_of(main, sub)
}

/// Modes that need manual control (RC), which this SITL has not.
fn needs_manual_control(mode: CopterMode) -> bool {
    matches!(
        mode,
        CopterMode::Stabilize | CopterMode::AltHold | CopterMode::PosHold
    )
}

impl Vehicle {
    /// The PX4 `custom_mode` of the current mode: main mode in bits 16..24, sub in 24..32.
    pub(super) fn px4_custom_mode(&self) -> u32 {
        let (main, sub) = encode(self.mode, self.takeoff_z.is_some());
        reforest_bridge::vocab::px4_custom_mode(main, sub)
    }

    /// PX4's name of the current mode (Hold, Takeoff, Offboard, …).
    pub(super) fn px4_mode_name(&self) -> &'static str {
        name(self.mode, self.takeoff_z.is_some())
    }

    /// The PX4 HEARTBEAT's base mode flags of the current mode (MAVSDK reads only the custom
    /// mode; a ground station shows these).
    pub(super) fn px4_base_mode(&self) -> MavModeFlag {
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
        match encode(self.mode, self.takeoff_z.is_some()).0 {
            MAIN_AUTO => {
                base |= MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
            }
            // PX4's OFFBOARD with velocity setpoints reports base mode 17: no AUTO flag.
            MAIN_OFFBOARD => {}
            _ => base |= MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
        }
        base
    }

    fn px4_reject(&mut self, mode_name: &str, out: &mut Vec<Outgoing>) -> MavResult {
        out.push(status_text(
            MavSeverity::MAV_SEVERITY_CRITICAL,
            &format!("Switching to {mode_name} is currently not available"),
        ));
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    }

    /// A mode change to PX4's (main, sub), from SET_MODE or DO_SET_MODE.
    pub(super) fn px4_set_mode(
        &mut self,
        now: SimTime,
        main: u32,
        sub: u32,
        view: &View<'_>,
        out: &mut Vec<Outgoing>,
    ) -> MavResult {
        let mode = match decode(main, sub) {
            None => {
                out.push(status_text(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    "Unsupported auto mode",
                ));
                return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
            }
            Some(Px4Mode::NotHere(n)) => return self.px4_reject(n, out),
            Some(Px4Mode::Takeoff) => return self.px4_takeoff(now, None, view, out),
            Some(Px4Mode::Flies(m)) => m,
        };
        if self.armed && mode != self.mode {
            let refused = match mode {
                CopterMode::Guided => !self.offboard_signal(now),
                m => needs_manual_control(m),
            };
            if refused {
                return self.px4_reject(name(mode, false), out);
            }
        }
        match self.set_mode(mode.number(), now, view, out) {
            MavResult::MAV_RESULT_ACCEPTED => MavResult::MAV_RESULT_ACCEPTED,
            _ => self.px4_reject(name(mode, false), out),
        }
    }

    /// A valid setpoint arrived (any mode, armed or not): the offboard signal.
    pub(super) fn note_offboard_setpoint(&mut self, now: SimTime) {
        self.offboard_setpoints = [Some(now), self.offboard_setpoints[0]];
    }

    /// Whether setpoints stream: the last within COM_OF_LOSS_T (PX4's check), and not
    /// slower than 2 Hz (PX4's documented rule): the one before it, if it came within the last
    /// two seconds, less than 0.5 s before it. One fresh setpoint starts a stream (MAVSDK sends
    /// one, then asks for OFFBOARD).
    pub(super) fn offboard_signal(&self, now: SimTime) -> bool {
        let loss = f64::from(self.params.get("COM_OF_LOSS_T"));
        let [Some(last), before] = self.offboard_setpoints else {
            return false;
        };
        let slow = before.is_some_and(|b| {
            now.saturating_since(b).as_secs_f64() <= STREAM_WINDOW_S
                && last.saturating_since(b).as_secs_f64() >= 1.0 / OFFBOARD_MIN_RATE_HZ
        });
        now.saturating_since(last).as_secs_f64() <= loss && !slow
    }

    /// Why PX4 would not arm now (its preflight checks; the force code changes nothing for
    /// an external arm request).
    pub(super) fn px4_arm_refusal(&self, now: SimTime, view: &View<'_>) -> Option<String> {
        let d = view.drone;
        let mode = name(self.mode, self.takeoff_z.is_some());
        if self.down || d.battery_units == 0 || self.battery_low {
            Some("Preflight Fail: low battery".to_string())
        } else if !d.flight.landed {
            Some("Arming denied: not landed".to_string())
        } else if matches!(self.mode, CopterMode::Rtl | CopterMode::Land) {
            Some(format!(
                "Preflight Fail: {mode} mode not suitable for arming"
            ))
        } else if self.mode == CopterMode::Guided && !self.offboard_signal(now) {
            Some("Preflight Fail: No offboard signal".to_string())
        } else if needs_manual_control(self.mode) {
            Some("Preflight Fail: No manual control input".to_string())
        } else if self.mode == CopterMode::Auto && self.missions.items.is_empty() {
            Some("Preflight Fail: No valid mission".to_string())
        } else {
            None
        }
    }

    /// NAV_TAKEOFF (or AUTO.TAKEOFF): climb to `alt_amsl_m` (None: MIS_TAKEOFF_ALT above
    /// here) over the spot, then Hold.
    pub(super) fn px4_takeoff(
        &mut self,
        now: SimTime,
        alt_amsl_m: Option<f64>,
        view: &View<'_>,
        out: &mut Vec<Outgoing>,
    ) -> MavResult {
        let d = view.drone;
        let f = &d.flight;
        if !self.armed || self.down {
            return self.px4_reject("Takeoff", out);
        }
        let z = match alt_amsl_m {
            Some(a) => a - self.geo.alt_m,
            None => {
                let climb = f64::from(self.params.get("MIS_TAKEOFF_ALT"));
                out.push(status_text(
                    MavSeverity::MAV_SEVERITY_INFO,
                    &format!("Using default takeoff altitude: {climb:.1} m"),
                ));
                f.pos_enu_m.z + climb
            }
        };
        let ceiling = f.pos_enu_m.z - d.agl_m + view.limits.ceiling_agl_m;
        let z = z.min(ceiling);
        self.set_mode(CopterMode::Loiter.number(), now, view, out);
        if z <= f.pos_enu_m.z + TAKEOFF_DONE_M {
            out.push(status_text(
                MavSeverity::MAV_SEVERITY_INFO,
                "Already higher than takeoff altitude",
            ));
        } else {
            self.takeoff_z = Some(z);
            self.hold = Some((f.pos_enu_m, f.yaw_rad));
            self.guided = None;
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// DO_REPOSITION as PX4's Commander and Navigator take it: param 2 must be exactly the
    /// change-mode flag; the mode becomes Hold, and armed the vehicle flies to param 5 and 6
    /// (NaN: here) at param 7 AMSL (NaN: this altitude), facing param 4 radians (NaN: as now),
    /// at param 1 m/s (<= 0 or NaN: MPC_XY_CRUISE).
    pub(super) fn px4_reposition(
        &mut self,
        now: SimTime,
        p: [f32; 7],
        at: Option<services::Location>,
        view: &View<'_>,
        out: &mut Vec<Outgoing>,
    ) -> MavResult {
        if p[1] != 1.0 {
            return MavResult::MAV_RESULT_UNSUPPORTED;
        }
        let f = &view.drone.flight;
        let alt = if p[6].is_finite() {
            p[6]
        } else {
            (f.pos_enu_m.z + self.geo.alt_m) as f32
        };
        // NaN latitude and longitude arrive as 0, 0 in COMMAND_INT: "here" either way.
        let deg_e7 = |v: f32| {
            if v.is_finite() {
                (f64::from(v) * 1e7).round() as i32
            } else {
                0
            }
        };
        let at = at.unwrap_or(services::Location {
            lat_e7: deg_e7(p[4]),
            lon_e7: deg_e7(p[5]),
            frame: MavFrame::MAV_FRAME_GLOBAL,
        });
        let Some(target) = self.location_point(at, alt, view) else {
            return MavResult::MAV_RESULT_FAILED;
        };
        let r = self.px4_set_mode(now, MAIN_AUTO, SUB_LOITER, view, out);
        if r != MavResult::MAV_RESULT_ACCEPTED || !self.armed || f.landed {
            return r;
        }
        if p[0] > 0.0 && p[0].is_finite() {
            self.speed_override[0] = Some(f64::from(p[0]));
        }
        let yaw = if p[3].is_finite() {
            wrap_pi(f64::from(p[3]))
        } else {
            f.yaw_rad
        };
        self.takeoff_z = None;
        self.hold = Some((target, yaw));
        self.stats.setpoints += 1;
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// PX4's failsafes, before the step's control: offboard loss (COM_OBL_RC_ACT, falling
    /// back to NAV_RCL_ACT without RC) and the battery (COM_LOW_BAT_ACT at BAT_CRIT_THR and
    /// BAT_EMERGEN_THR, a warning at BAT_LOW_THR).
    pub(super) fn px4_failsafes(&mut self, now: SimTime, view: &View<'_>, out: &mut Vec<Outgoing>) {
        let f = &view.drone.flight;
        if self.armed && self.mode == CopterMode::Guided && !self.offboard_signal(now) {
            let act = match self.params.get("COM_OBL_RC_ACT") as u8 {
                // Position, Altitude and Stabilized need RC: NAV_RCL_ACT decides.
                0..=2 => match self.params.get("NAV_RCL_ACT") as u8 {
                    2 => CopterMode::Rtl,
                    3 => CopterMode::Land,
                    _ => CopterMode::Loiter,
                },
                3 => CopterMode::Rtl,
                4 => CopterMode::Land,
                _ => CopterMode::Loiter,
            };
            // On the ground there is nowhere to return to or land from: Hold, then the
            // auto-disarm.
            let act = if f.landed { CopterMode::Loiter } else { act };
            out.push(status_text(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                &format!(
                    "Failsafe activated: no offboard signal, {}",
                    name(act, false)
                ),
            ));
            self.set_mode(act.number(), now, view, out);
        }

        let frac = view.drone.battery_frac();
        let thr = |n: &str| f64::from(self.params.get(n));
        let level = if frac <= thr("BAT_EMERGEN_THR") {
            3
        } else if frac <= thr("BAT_CRIT_THR") {
            2
        } else if frac <= thr("BAT_LOW_THR") {
            1
        } else {
            0
        };
        if level <= self.battery_level {
            if level < self.battery_level && level <= 1 {
                // Recharged at the station.
                self.battery_level = level;
                self.battery_low = false;
            }
            return;
        }
        self.battery_level = level;
        self.battery_low = level >= 2;
        let (severity, text) = match level {
            1 => (MavSeverity::MAV_SEVERITY_WARNING, "Low battery level!"),
            2 => (
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "Critical battery level!",
            ),
            _ => (
                MavSeverity::MAV_SEVERITY_EMERGENCY,
                "Emergency battery level!",
            ),
        };
        out.push(status_text(severity, text));
        if !self.armed || f.landed {
            return;
        }
        let act = match (self.params.get("COM_LOW_BAT_ACT") as u8, level) {
            (1 | 3, 2) => Some(CopterMode::Rtl),
            (2, 2..) | (3, 3) => Some(CopterMode::Land),
            _ => None,
        };
        if let Some(m) = act.filter(|&m| m != self.mode && self.mode != CopterMode::Land) {
            self.set_mode(m.number(), now, view, out);
        }
    }

    /// PX4's auto-disarm, on the ground: COM_DISARM_LAND after a take-off, COM_DISARM_PRFLT
    /// when it never took off. After a landing (Land, Return) the mode becomes Hold.
    pub(super) fn px4_auto_disarm(&mut self, now: SimTime, out: &mut Vec<Outgoing>) {
        let since = *self.on_ground_since.get_or_insert(now);
        let (delay, reason) = if self.took_off {
            (self.params.get("COM_DISARM_LAND"), "landing")
        } else {
            (
                self.params.get("COM_DISARM_PRFLT"),
                "auto preflight disarming",
            )
        };
        if delay > 0.0 && now.saturating_since(since).as_secs_f64() >= f64::from(delay) {
            self.disarm(reason, out);
            if matches!(self.mode, CopterMode::Land | CopterMode::Rtl) {
                self.mode = CopterMode::Loiter;
                self.rtl = RtlPhase::Climb;
            }
        }
    }

    /// A parameter's value as PARAM_VALUE carries it: PX4 copies an INT32's bits into the
    /// float field (PARAM_ENCODE_BYTEWISE); ArduPilot casts.
    pub(super) fn param_to_wire(&self, p: &params::Param) -> f32 {
        if self.autopilot == Autopilot::Px4 && p.integer {
            f32::from_bits(p.value as i32 as u32)
        } else {
            p.value
        }
    }

    /// A PARAM_SET's value for parameter `p`, read the way [`Self::param_to_wire`] writes.
    pub(super) fn param_from_wire(&self, p: &params::Param, wire: f32) -> f32 {
        if self.autopilot == Autopilot::Px4 && p.integer {
            wire.to_bits() as i32 as f32
        } else {
            wire
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_heartbeats_custom_mode_names_the_mode_the_vehicle_names() {
        use CopterMode::*;
        for mode in [
            Stabilize, AltHold, Auto, Guided, Loiter, Rtl, Land, PosHold, Brake,
        ] {
            for taking_off in [false, true] {
                let (main, sub) = encode(mode, taking_off);
                let custom = reforest_bridge::vocab::px4_custom_mode(main, sub);
                assert_eq!(px4_mode_name_of(custom), name(mode, taking_off), "{mode:?}");
                assert_eq!(
                    Vehicle::mode_name_of(Autopilot::ArduPilot, mode.number()),
                    mode.name()
                );
            }
        }
        assert_eq!(
            px4_mode_name_of(reforest_bridge::vocab::px4_custom_mode(4, 0)),
            "Mission"
        );
        assert_eq!(
            px4_mode_name_of(reforest_bridge::vocab::px4_custom_mode(1, 0)),
            "Manual"
        );
        assert_eq!(px4_mode_name_of(99 << 16), "Unknown");
        assert_eq!(Vehicle::mode_name_of(Autopilot::ArduPilot, 1), "Unknown");
    }
}
