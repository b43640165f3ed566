//! The flight modes and failsafes: what the vehicle does each decision step, from its mode,
//! its targets and its failsafes (ArduCopter's rules; the numbers are [`CopterMode`]'s).

// The vehicle's vocabulary (messages, modes, the world's types) is imported once, in
// `vehicle/mod.rs`.
use super::nav::{goto, guided_command, land_speed_m_s, stopping_point};
use super::*;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum RtlPhase {
    Climb,
    Return,
    Land,
}

impl Vehicle {
    /// Disarms; `reason` is PX4's ("external command", "landing", …) for its STATUSTEXT.
    pub(super) fn disarm(&mut self, reason: &str, out: &mut Vec<Outgoing>) {
        if self.armed {
            self.armed = false;
            self.took_off = false;
            self.takeoff_z = None;
            self.guided = None;
            if self.auto_landing() {
                // A mission's landing ends with the disarm: its last item is reached.
                out.push(self.item_reached(self.missions.run.current));
                self.missions.run.complete = true;
            }
            let text = match self.autopilot {
                Autopilot::ArduPilot => "Disarming motors".to_string(),
                Autopilot::Px4 => format!("Disarmed by {reason}"),
            };
            out.push(status_text(MavSeverity::MAV_SEVERITY_INFO, &text));
        }
    }

    /// Switches to mode `number` if it is one and may be entered now; a refusal may carry a
    /// STATUSTEXT.
    pub(super) fn set_mode(
        &mut self,
        number: u32,
        _now: SimTime,
        view: &View<'_>,
        out: &mut Vec<Outgoing>,
    ) -> MavResult {
        let Some(mode) = CopterMode::settable(number) else {
            return MavResult::MAV_RESULT_FAILED;
        };
        let f = &view.drone.flight;
        if mode == CopterMode::Auto && self.mode != CopterMode::Auto {
            if let Some(why) = self.auto_refusal(view) {
                out.push(status_text(MavSeverity::MAV_SEVERITY_WARNING, why));
                return MavResult::MAV_RESULT_FAILED;
            }
        }
        if mode != self.mode {
            self.mode = mode;
            self.guided = None;
            self.takeoff_z = None;
            self.rtl = RtlPhase::Climb;
            // Entering a navigating mode resets the waypoint speeds and the yaw (ArduPilot's
            // wp_and_spline_init and auto_yaw).
            self.speed_override = [None; 3];
            self.yaw_target = None;
            if mode == CopterMode::Auto {
                let run = &mut self.missions.run;
                *run = mission::AutoRun {
                    current: if run.complete { 1 } else { run.current },
                    ..mission::AutoRun::default()
                };
            }
        }
        self.hold = Some((stopping_point(f), f.yaw_rad));
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// The physical control of the next decision step, from the mode, the targets and the
    /// failsafes; may emit events.
    pub fn control(&mut self, now: SimTime, view: &View<'_>, out: &mut Vec<Outgoing>) -> Control {
        let d = view.drone;
        let f = &d.flight;

        if d.wrecked || d.depleted {
            if !self.down {
                self.down = true;
                self.armed = false;
            }
            return Control {
                disarmed: true,
                ..Control::default()
            };
        }
        if self.down {
            // Recharged on the pad (`recharge_flat`): an autopilot powered up afresh.
            self.down = false;
            self.battery_low = false;
            out.push(status_text(
                MavSeverity::MAV_SEVERITY_INFO,
                "Battery recharged",
            ));
        }

        match self.autopilot {
            Autopilot::ArduPilot => self.ardupilot_failsafes(now, view, out),
            Autopilot::Px4 => self.px4_failsafes(now, view, out),
        }
        if self.armed && !f.landed {
            self.took_off = true;
        }

        // On the ground: auto-disarm, and the end of a landing.
        if self.armed && f.landed && self.takeoff_z.is_none() && self.autopilot == Autopilot::Px4 {
            self.px4_auto_disarm(now, out);
        } else if self.armed && f.landed && self.takeoff_z.is_none() {
            let landing = self.mode == CopterMode::Land
                || (self.mode == CopterMode::Rtl && self.rtl == RtlPhase::Land)
                || self.auto_landing();
            let since = *self.on_ground_since.get_or_insert(now);
            let delay = f64::from(self.params.get("DISARM_DELAY"));
            if landing || (delay > 0.0 && now.saturating_since(since).as_secs_f64() >= delay) {
                self.disarm("landing", out);
            }
        } else if !f.landed {
            self.on_ground_since = None;
        }

        let drop_seed = std::mem::take(&mut self.drop_requested);
        let command = if self.armed {
            self.flight_command(now, view, out)
        } else {
            Command {
                climb_m_s: -1.0,
                ..Command::default()
            }
        };
        Control {
            command,
            drop_seed,
            save_location: false,
            disarmed: !self.armed,
        }
    }

    /// ArduCopter's failsafes, before the step's control: the GCS failsafe (the controller's
    /// heartbeats lost for FS_GCS_TIMEOUT in the air) and the battery (BATT_LOW_MAH left).
    fn ardupilot_failsafes(&mut self, now: SimTime, view: &View<'_>, out: &mut Vec<Outgoing>) {
        let d = view.drone;
        let f = &d.flight;
        if self.armed && !f.landed {
            let fs_timeout =
                SimDuration::from_secs_f64(f64::from(self.params.get("FS_GCS_TIMEOUT")));
            let lost = self
                .last_controller_heartbeat
                .is_some_and(|t| now.saturating_since(t) > fs_timeout);
            if lost && !self.gcs_failsafe && self.params.get("FS_GCS_ENABLE") != 0.0 {
                self.gcs_failsafe = true;
                out.push(status_text(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    "GCS Failsafe: RTL",
                ));
                if !matches!(self.mode, CopterMode::Rtl | CopterMode::Land) {
                    self.set_mode(CopterMode::Rtl.number(), now, view, out);
                }
            }
        }
        let remaining_mah = d.battery_frac() * f64::from(self.params.get("BATT_CAPACITY"));
        if !self.battery_low && remaining_mah <= f64::from(self.params.get("BATT_LOW_MAH")) {
            self.battery_low = true;
            out.push(status_text(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "Battery low",
            ));
            if self.armed && !f.landed {
                match self.params.get("BATT_FS_LOW_ACT") as u8 {
                    1 if self.mode != CopterMode::Land => {
                        self.set_mode(CopterMode::Land.number(), now, view, out);
                    }
                    2 if !matches!(self.mode, CopterMode::Rtl | CopterMode::Land) => {
                        self.set_mode(CopterMode::Rtl.number(), now, view, out);
                    }
                    _ => {}
                }
            }
        } else if self.battery_low && remaining_mah > f64::from(self.params.get("BATT_LOW_MAH")) {
            self.battery_low = false; // Recharged at the station.
        }
    }

    /// The waypoint speeds: WPNAV_SPEED, _UP and _DN unless DO_CHANGE_SPEED set others.
    pub(super) fn speeds(&self) -> Speeds {
        let cm = |name: &str| f64::from(self.params.get(name)) / 100.0;
        let [h, up, dn] = self.speed_override;
        Speeds {
            horizontal_m_s: h.unwrap_or_else(|| cm("WPNAV_SPEED")),
            up_m_s: up.unwrap_or_else(|| cm("WPNAV_SPEED_UP")),
            down_m_s: dn.unwrap_or_else(|| cm("WPNAV_SPEED_DN")),
        }
    }

    pub(super) fn flight_command(
        &mut self,
        now: SimTime,
        view: &View<'_>,
        out: &mut Vec<Outgoing>,
    ) -> Command {
        let d = view.drone;
        let f = &d.flight;
        let lim = view.limits;
        let here = (stopping_point(f), f.yaw_rad);
        let cm = |name: &str| f64::from(self.params.get(name)) / 100.0;
        let speeds = self.speeds();
        // Fly to a point at the waypoint speeds (take-off, holds).
        let fly_to = |p: Vector3<f64>, yaw: Option<f64>| goto(d, p, yaw, speeds, lim);
        // A take-off on command (GUIDED, LOITER, POSHOLD, ALT_HOLD): climb over the spot.
        if self.mode != CopterMode::Auto {
            if let Some(z) = self.takeoff_z {
                let (hold, yaw) = *self.hold.get_or_insert(here);
                if (z - f.pos_enu_m.z).abs() < TAKEOFF_DONE_M {
                    self.takeoff_z = None;
                    self.hold = Some((Vector3::new(hold.x, hold.y, z), yaw));
                }
                return fly_to(Vector3::new(hold.x, hold.y, z), Some(yaw));
            }
        }
        match self.mode {
            CopterMode::Stabilize => Command {
                climb_m_s: -1.0,
                ..Command::default()
            },
            CopterMode::AltHold => {
                // Sticks centred: hold the height, no horizontal position control.
                let (p, yaw) = *self.hold.get_or_insert(here);
                goto(
                    d,
                    Vector3::new(f.pos_enu_m.x, f.pos_enu_m.y, p.z),
                    Some(yaw),
                    speeds,
                    lim,
                )
            }
            CopterMode::Guided => {
                let timeout =
                    SimDuration::from_secs_f64(f64::from(self.params.get("GUID_TIMEOUT")));
                match self.guided {
                    // Velocity targets time out; a position target stands until replaced.
                    Some((g, at))
                        if matches!(g, Guided::Position { .. })
                            || now.saturating_since(at) <= timeout =>
                    {
                        self.hold = None;
                        let g = match g {
                            Guided::Position { enu_m, yaw_rad } => Guided::Position {
                                enu_m,
                                yaw_rad: yaw_rad.or(self.yaw_target),
                            },
                            other => other,
                        };
                        guided_command(d, g, speeds, lim)
                    }
                    _ => {
                        // No setpoint, or it timed out: brake and hold where it stopped.
                        self.guided = None;
                        let (p, yaw) = *self.hold.get_or_insert(here);
                        fly_to(p, Some(yaw))
                    }
                }
            }
            CopterMode::Loiter | CopterMode::PosHold | CopterMode::Brake => {
                let (p, yaw) = *self.hold.get_or_insert(here);
                fly_to(p, Some(yaw))
            }
            CopterMode::Land => {
                let (p, yaw) = *self.hold.get_or_insert(here);
                let mut c = goto(
                    d,
                    Vector3::new(p.x, p.y, f.pos_enu_m.z),
                    Some(yaw),
                    speeds.horizontal(),
                    lim,
                );
                c.climb_m_s = -land_speed_m_s(d, cm("LAND_SPEED"), speeds.down_m_s);
                c
            }
            CopterMode::Rtl => self.rtl_command(view),
            CopterMode::Auto => self.auto_command(now, view, out),
        }
    }

    /// RTL: climb to RTL_ALT above home, fly home, land (RTL mode, and AUTO's RTL item).
    pub(super) fn rtl_command(&mut self, view: &View<'_>) -> Command {
        let d = view.drone;
        let f = &d.flight;
        let lim = view.limits;
        let cm = |name: &str| f64::from(self.params.get(name)) / 100.0;
        let speeds = self.speeds();
        let home = self.home(view);
        let ground = f.pos_enu_m.z - d.agl_m;
        let rtl_z = (home.z + cm("RTL_ALT"))
            .max(f.pos_enu_m.z)
            .max(ground + 2.0);
        let h = (f.pos_enu_m.xy() - home.xy()).norm();
        match self.rtl {
            RtlPhase::Climb => {
                if f.pos_enu_m.z >= home.z + cm("RTL_ALT") - TAKEOFF_DONE_M || h < RTL_ARRIVED_M {
                    self.rtl = RtlPhase::Return;
                    self.hold = Some((Vector3::new(home.x, home.y, rtl_z), f.yaw_rad));
                }
                goto(
                    d,
                    Vector3::new(f.pos_enu_m.x, f.pos_enu_m.y, home.z + cm("RTL_ALT")),
                    Some(f.yaw_rad),
                    speeds.up(),
                    lim,
                )
            }
            RtlPhase::Return => {
                let z = self
                    .hold
                    .map(|(p, _)| p.z)
                    .unwrap_or(rtl_z)
                    .max(ground + 2.0);
                if h < RTL_ARRIVED_M {
                    self.rtl = RtlPhase::Land;
                    self.hold = Some((Vector3::new(home.x, home.y, f.pos_enu_m.z), f.yaw_rad));
                }
                goto(d, Vector3::new(home.x, home.y, z), None, speeds, lim)
            }
            RtlPhase::Land => {
                let mut c = goto(
                    d,
                    Vector3::new(home.x, home.y, f.pos_enu_m.z),
                    Some(f.yaw_rad),
                    speeds.horizontal(),
                    lim,
                );
                c.climb_m_s = -land_speed_m_s(d, cm("LAND_SPEED"), speeds.down_m_s);
                c
            }
        }
    }
}
