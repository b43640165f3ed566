//! The vehicle's protocol services: commands (COMMAND_LONG / COMMAND_INT), SET_MODE,
//! parameters, the (empty) mission, TIMESYNC, MAVLink FTP's refusal, stream rates and
//! setpoints, as ArduCopter answers them.

// The vehicle's vocabulary (messages, modes, the world's types) is imported once, in
// `vehicle/mod.rs`.
use super::*;
use crate::world::terrain::HALF_MAP_M;

/// A location as a command or a mission item carries it: latitude and longitude in 1e-7
/// degrees, and the frame its altitude is in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Location {
    pub lat_e7: i32,
    pub lon_e7: i32,
    pub frame: MavFrame,
}

/// A NED vector (f32, as MAVLink carries it) in ENU.
fn ned_vec_to_enu(ned: [f32; 3]) -> Vector3<f64> {
    let [e, n, u] = reforest_bridge::geo::ned_to_enu(ned.map(f64::from));
    Vector3::new(e, n, u)
}

impl Vehicle {
    /// Handles one received message at `now`; replies go to `out`.
    pub fn handle(
        &mut self,
        now: SimTime,
        from: &MavHeader,
        msg: &MavMessage,
        view: &View<'_>,
        out: &mut Vec<Outgoing>,
    ) {
        self.stats.messages += 1;
        if mavlink::Message::target_component_id(msg) == Some(CAMERA_COMPONENT_ID) {
            self.camera_service(now, msg, out);
            return;
        }
        match msg {
            MavMessage::HEARTBEAT(h) => {
                let is_controller = matches!(
                    h.mavtype,
                    MavType::MAV_TYPE_GCS
                        | MavType::MAV_TYPE_ONBOARD_CONTROLLER
                        | MavType::MAV_TYPE_GENERIC
                );
                let who = (from.system_id, from.component_id);
                // Before anyone has commanded the vehicle any ground station's heartbeat
                // counts (ArduPilot's rule); after, only the commanding component's, so a
                // dead agent is noticed even while a ground station watches.
                if is_controller
                    && !self.is_own_component(from)
                    && self.controller.is_none_or(|c| c == who)
                {
                    self.last_controller_heartbeat = Some(now);
                    self.gcs_failsafe = false;
                }
            }
            MavMessage::COMMAND_LONG(c) => {
                self.note_controller(from);
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                ];
                let r = self.command(now, c.command, p, None, view, out);
                out.push(ack(c.command, r));
            }
            MavMessage::COMMAND_INT(c) => {
                self.note_controller(from);
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
                ];
                let at = Location {
                    lat_e7: c.x,
                    lon_e7: c.y,
                    frame: c.frame,
                };
                let r = self.command(now, c.command, p, Some(at), view, out);
                out.push(ack(c.command, r));
            }
            MavMessage::SET_MODE(m) => {
                self.note_controller(from);
                let r = match self.autopilot {
                    Autopilot::ArduPilot => self.set_mode(m.custom_mode, now, view, out),
                    // PX4 reads the main and sub mode bytes of custom_mode.
                    Autopilot::Px4 => self.px4_set_mode(
                        now,
                        (m.custom_mode >> 16) & 0xFF,
                        m.custom_mode >> 24,
                        view,
                        out,
                    ),
                };
                self.count_result(r);
                out.push(ack(MavCmd::MAV_CMD_DO_SET_MODE, r));
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(t) => {
                self.note_controller(from);
                // Any stamped setpoint answers the lockstep frame, whatever the mode.
                self.last_answer_ms = Some(t.time_boot_ms);
                self.setpoint(now, t, view);
            }
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(t) => {
                self.note_controller(from);
                self.global_setpoint(now, t, view);
            }
            MavMessage::MISSION_ITEM_INT(m) if m.current >= 2 => {
                self.note_controller(from);
                let at = Location {
                    lat_e7: m.x,
                    lon_e7: m.y,
                    frame: m.frame,
                };
                let r = self.guided_item(now, m.current, at, m.z, view);
                out.push(self.mission_ack(from, r));
            }
            MavMessage::MISSION_ITEM(m) if m.current >= 2 => {
                self.note_controller(from);
                let at = Location {
                    lat_e7: (f64::from(m.x) * 1e7).round() as i32,
                    lon_e7: (f64::from(m.y) * 1e7).round() as i32,
                    frame: m.frame,
                };
                let r = self.guided_item(now, m.current, at, m.z, view);
                out.push(self.mission_ack(from, r));
            }
            m if self.mission_service(now, from, m, view, out) => {}
            MavMessage::PARAM_REQUEST_LIST(_) => {
                for i in 0..self.params.all().len() {
                    out.push(self.param_value(i));
                }
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                let name = r.param_id.to_str().unwrap_or("").trim_end_matches('\0');
                let index = if r.param_index >= 0 {
                    Some(r.param_index as usize).filter(|&i| i < self.params.all().len())
                } else {
                    self.params.find(name).map(|(i, _)| i)
                };
                if let Some(i) = index {
                    out.push(self.param_value(i));
                }
            }
            MavMessage::PARAM_SET(s) => {
                let name = s
                    .param_id
                    .to_str()
                    .unwrap_or("")
                    .trim_end_matches('\0')
                    .to_string();
                let value = match self.params.find(&name) {
                    Some((_, p)) => self.param_from_wire(p, s.param_value),
                    None => s.param_value,
                };
                match self.params.set(&name, value) {
                    Ok((i, _)) => out.push(self.param_value(i)),
                    Err(_) => {
                        // ArduPilot answers a refused set with the unchanged value.
                        if let Some((i, _)) = self.params.find(&name) {
                            out.push(self.param_value(i));
                        }
                    }
                }
            }
            MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
                let now_ns = now.as_micros() as i64 * 1000;
                out.push(autopilot(MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: now_ns,
                    ts1: t.ts1,
                })));
            }
            MavMessage::REQUEST_DATA_STREAM(r) => {
                self.request_data_stream(now, r.req_stream_id, r.req_message_rate, r.start_stop)
            }
            MavMessage::FILE_TRANSFER_PROTOCOL(f) => {
                // No MAVLink FTP here: a NAK "unknown command" at once makes MAVProxy and QGC
                // fall back to the parameter protocol instead of timing out.
                let mut payload = [0u8; 251];
                let seq = u16::from_le_bytes([f.payload[0], f.payload[1]]).wrapping_add(1);
                payload[..2].copy_from_slice(&seq.to_le_bytes());
                payload[2] = f.payload[2]; // session
                payload[3] = FTP_OPCODE_NAK;
                payload[4] = 1; // size of the error data
                payload[5] = f.payload[3]; // the request's opcode
                payload[12] = FTP_ERROR_UNKNOWN_COMMAND;
                out.push(autopilot(MavMessage::FILE_TRANSFER_PROTOCOL(
                    reforest_bridge::dialect::FILE_TRANSFER_PROTOCOL_DATA {
                        target_network: 0,
                        target_system: from.system_id as u8,
                        target_component: from.component_id,
                        payload,
                    },
                )));
            }
            _ => self.stats.unhandled += 1,
        }
    }

    /// A command of an id the dialect lacks: counted and refused if it is for this vehicle
    /// (the answering component, autopilot or camera); `None` if it is not.
    pub fn refuse_unknown_command(
        &mut self,
        u: &reforest_bridge::frame::UnknownCommand,
    ) -> Option<u8> {
        let system_ok = u.target_system == 0 || u.target_system == self.sysid();
        let component = match u.target_component {
            0 | AUTOPILOT_COMPONENT_ID => AUTOPILOT_COMPONENT_ID,
            CAMERA_COMPONENT_ID => CAMERA_COMPONENT_ID,
            _ => return None,
        };
        if !system_ok {
            return None;
        }
        self.stats.messages += 1;
        self.stats.commands += 1;
        self.stats.commands_refused += 1;
        Some(component)
    }

    /// The camera component's services (MAVLink camera protocol): CAMERA_INFORMATION on
    /// request, every command acknowledged from the camera.
    fn camera_service(&mut self, now: SimTime, msg: &MavMessage, out: &mut Vec<Outgoing>) {
        let command = match msg {
            MavMessage::COMMAND_LONG(c) => Some((c.command, c.param1)),
            MavMessage::COMMAND_INT(c) => Some((c.command, c.param1)),
            _ => None,
        };
        let Some((command, param1)) = command else {
            self.stats.unhandled += 1;
            return;
        };
        let camera = |msg| Outgoing {
            component: CAMERA_COMPONENT_ID,
            msg,
        };
        let info = match command {
            MavCmd::MAV_CMD_REQUEST_CAMERA_INFORMATION => true,
            MavCmd::MAV_CMD_REQUEST_MESSAGE => param1 == CAMERA_INFORMATION_DATA::ID as f32,
            _ => false,
        };
        let result = if info {
            MavResult::MAV_RESULT_ACCEPTED
        } else {
            MavResult::MAV_RESULT_UNSUPPORTED
        };
        self.count_result(result);
        out.push(camera(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
        })));
        if info {
            out.push(camera(self.camera_information(now)));
        }
    }

    /// The downward camera: the paper's 16 x 16 grey frame, streamed as images (no video).
    fn camera_information(&self, now: SimTime) -> MavMessage {
        let text = |s: &str| {
            let mut a = [0u8; 32];
            a[..s.len()].copy_from_slice(s.as_bytes());
            a
        };
        MavMessage::CAMERA_INFORMATION(CAMERA_INFORMATION_DATA {
            time_boot_ms: now.as_boot_millis(),
            firmware_version: 1,
            focal_length: f32::NAN,
            sensor_size_h: f32::NAN,
            sensor_size_v: f32::NAN,
            flags: CameraCapFlags::CAMERA_CAP_FLAGS_CAPTURE_IMAGE,
            resolution_h: IMAGE_PX as u16,
            resolution_v: IMAGE_PX as u16,
            cam_definition_version: 0,
            vendor_name: text("Reforest swarm"),
            model_name: text("Downward 16x16 RAW8U"),
            lens_id: 0,
            ..Default::default()
        })
    }

    /// A command, mode change or setpoint makes its sender the vehicle's controller. A new
    /// controller is watched from its first heartbeat: one that sends none (a script) never
    /// trips the GCS failsafe, as on ArduPilot without a ground station.
    fn note_controller(&mut self, from: &MavHeader) {
        if self.is_own_component(from) {
            return;
        }
        let who = (from.system_id, from.component_id);
        if self.controller != Some(who) {
            self.controller = Some(who);
            self.last_controller_heartbeat = None;
        }
    }

    /// The vehicle's own autopilot or camera (a frame looped back).
    fn is_own_component(&self, from: &MavHeader) -> bool {
        from.system_id == u32::from(self.sysid())
            && matches!(
                from.component_id,
                AUTOPILOT_COMPONENT_ID | CAMERA_COMPONENT_ID
            )
    }

    pub(super) fn count_result(&mut self, r: MavResult) {
        if r != MavResult::MAV_RESULT_ACCEPTED {
            self.stats.commands_refused += 1;
        }
    }

    pub(super) fn mission_ack(&self, to: &MavHeader, result: MavMissionResult) -> Outgoing {
        autopilot(MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: to.system_id as u8,
            target_component: to.component_id,
            mavtype: result,
        }))
    }

    pub(super) fn param_value(&self, i: usize) -> Outgoing {
        let all = self.params.all();
        let p = &all[i];
        autopilot(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: self.param_to_wire(p),
            param_count: all.len() as u16,
            param_index: i as u16,
            param_id: p.name.into(),
            param_type: if p.integer {
                MavParamType::MAV_PARAM_TYPE_INT32
            } else {
                MavParamType::MAV_PARAM_TYPE_REAL32
            },
        }))
    }

    pub(super) fn command(
        &mut self,
        now: SimTime,
        cmd: MavCmd,
        p: [f32; 7],
        at: Option<Location>,
        view: &View<'_>,
        out: &mut Vec<Outgoing>,
    ) -> MavResult {
        use MavResult::*;
        self.stats.commands += 1;
        let d = view.drone;
        let f = &d.flight;
        let landed = f.landed;
        let flying = self.armed && !landed && !self.down;
        // COMMAND_LONG carries a location as degrees in param 5 and 6; COMMAND_INT exactly.
        let location = |frame: MavFrame| {
            at.unwrap_or(Location {
                lat_e7: (f64::from(p[4]) * 1e7).round() as i32,
                lon_e7: (f64::from(p[5]) * 1e7).round() as i32,
                frame,
            })
        };
        let px4 = self.autopilot == Autopilot::Px4;
        let r = match cmd {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if p[0] == 1.0 => {
                self.arm(now, p[1] == FORCE_ARM, view, out)
            }
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if p[0] == 0.0 => {
                if landed || p[1] == FORCE_DISARM {
                    self.disarm("external command", out);
                    MAV_RESULT_ACCEPTED
                } else if px4 {
                    out.push(status_text(
                        MavSeverity::MAV_SEVERITY_CRITICAL,
                        "Disarming denied: not landed",
                    ));
                    MAV_RESULT_TEMPORARILY_REJECTED
                } else {
                    MAV_RESULT_FAILED
                }
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF if px4 => {
                let alt = p[6].is_finite().then(|| f64::from(p[6]));
                self.px4_takeoff(now, alt, view, out)
            }
            MavCmd::MAV_CMD_NAV_LAND | MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH if px4 => {
                let sub = if cmd == MavCmd::MAV_CMD_NAV_LAND {
                    6
                } else {
                    5
                };
                self.px4_set_mode(now, 4, sub, view, out)
            }
            MavCmd::MAV_CMD_DO_SET_MODE if px4 => {
                if p[0] as u8 & MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() != 0
                    && p[1].is_finite()
                    && p[1] >= 0.0
                    && p[2].is_finite()
                    && p[2] >= 0.0
                {
                    self.px4_set_mode(now, p[1] as u32, p[2] as u32, view, out)
                } else {
                    MAV_RESULT_UNSUPPORTED
                }
            }
            MavCmd::MAV_CMD_DO_REPOSITION if px4 => self.px4_reposition(now, p, at, view, out),
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                let alt = f64::from(p[6]);
                // ArduCopter's user take-off: modes that navigate, and ALT_HOLD when param 3
                // says the pilot steers.
                let mode_ok = match self.mode {
                    CopterMode::Guided | CopterMode::Loiter | CopterMode::PosHold => true,
                    CopterMode::AltHold => p[2] != 0.0,
                    _ => false,
                };
                if self.armed && landed && mode_ok && alt.is_finite() && alt > 0.0 {
                    let ground = f.pos_enu_m.z - d.agl_m;
                    self.takeoff_z = Some(ground + alt.min(view.limits.ceiling_agl_m));
                    self.hold = Some((f.pos_enu_m, f.yaw_rad));
                    self.guided = None;
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_FAILED
                }
            }
            MavCmd::MAV_CMD_NAV_LAND => self.set_mode(CopterMode::Land.number(), now, view, out),
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                self.set_mode(CopterMode::Rtl.number(), now, view, out)
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                if p[0] as u8 & MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() != 0
                    && p[1].is_finite()
                    && p[1] >= 0.0
                {
                    self.set_mode(p[1] as u32, now, view, out)
                } else {
                    MAV_RESULT_FAILED
                }
            }
            MavCmd::MAV_CMD_MISSION_START => {
                // Param 1: the first item to fly; one below the first stored item's sequence
                // (ArduPilot's 0, PX4's -1) flies on from where the mission stands.
                let from_here = p[0] < f32::from(self.first_seq()) - 0.5;
                let first_ok = from_here || self.set_mission_current(p[0] as u16);
                if !first_ok || !self.armed {
                    MAV_RESULT_DENIED
                } else {
                    self.set_mode(CopterMode::Auto.number(), now, view, out)
                }
            }
            MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT => {
                if p[0].is_finite() && p[0] >= 0.0 && self.set_mission_current(p[0] as u16) {
                    out.push(self.mission_current());
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_DENIED
                }
            }
            MavCmd::MAV_CMD_DO_REPOSITION => {
                // Param 2 bit 0 (MAV_DO_REPOSITION_FLAGS_CHANGE_MODE) may switch to GUIDED.
                let change_mode = p[1].is_finite() && (p[1] as u32) & 1 != 0;
                if self.mode != CopterMode::Guided && !change_mode {
                    MAV_RESULT_DENIED
                } else if !flying {
                    MAV_RESULT_FAILED
                } else if let Some(target) = self.location_point(
                    location(MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT),
                    p[6],
                    view,
                ) {
                    if self.mode != CopterMode::Guided {
                        self.set_mode(CopterMode::Guided.number(), now, view, out);
                    }
                    if p[0] > 0.0 && p[0].is_finite() {
                        self.speed_override[0] = Some(f64::from(p[0]));
                    }
                    let yaw = p[3].is_finite().then(|| f64::from(p[3]).to_radians());
                    self.guided = Some((
                        Guided::Position {
                            enu_m: target,
                            yaw_rad: yaw,
                        },
                        now,
                    ));
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_FAILED
                }
            }
            MavCmd::MAV_CMD_DO_CHANGE_SPEED => self.change_speed(p[0], p[1]),
            MavCmd::MAV_CMD_CONDITION_YAW => {
                if !flying {
                    MAV_RESULT_FAILED
                } else {
                    self.condition_yaw([p[0], p[1], p[2], p[3]], f.yaw_rad)
                }
            }
            MavCmd::MAV_CMD_GET_HOME_POSITION => {
                self.once.push(HOME_POSITION_DATA::ID);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_SET_HOME => {
                let here = p[0] == 1.0;
                let home = if here {
                    Some(f.pos_enu_m)
                } else {
                    // An altitude above mean sea level, as ArduPilot reads DO_SET_HOME.
                    self.location_point(location(MavFrame::MAV_FRAME_GLOBAL), p[6], view)
                };
                match home {
                    Some(h) if h.x.abs() <= HALF_MAP_M && h.y.abs() <= HALF_MAP_M => {
                        self.home_override = Some(h);
                        self.once.push(HOME_POSITION_DATA::ID);
                        MAV_RESULT_ACCEPTED
                    }
                    _ => MAV_RESULT_FAILED,
                }
            }
            MavCmd::MAV_CMD_DO_GRIPPER => {
                if self.params.get("GRIPPER_ENABLE") == 0.0 {
                    MAV_RESULT_UNSUPPORTED
                } else if p[1] == 0.0 {
                    if d.has_seed && !self.drop_requested && !self.down {
                        self.drop_requested = true;
                        MAV_RESULT_ACCEPTED
                    } else {
                        MAV_RESULT_FAILED
                    }
                } else if d.has_seed {
                    MAV_RESULT_ACCEPTED // Grab while holding: nothing to do.
                } else {
                    MAV_RESULT_FAILED
                }
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => self.set_interval(now, p[0], p[1]),
            MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                let id = p[0] as u32;
                if p[0] >= 0.0
                    && (id == MSG_AUTOPILOT_VERSION
                        || id == MSG_HEARTBEAT
                        || STREAMS.iter().any(|&(s, _)| s == id))
                {
                    self.once.push(id);
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_FAILED
                }
            }
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                self.once.push(MSG_AUTOPILOT_VERSION);
                MAV_RESULT_ACCEPTED
            }
            _ => MAV_RESULT_UNSUPPORTED,
        };
        self.count_result(r);
        r
    }

    /// Arming, with ArduCopter's rules and its STATUSTEXT on a refusal; `forced` (param 2 =
    /// 2989) skips the mode and battery checks, not the physics.
    fn arm(
        &mut self,
        now: SimTime,
        forced: bool,
        view: &View<'_>,
        out: &mut Vec<Outgoing>,
    ) -> MavResult {
        let d = view.drone;
        if self.armed {
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        let refusal = if self.autopilot == Autopilot::Px4 {
            self.px4_arm_refusal(now, view)
        } else if self.down || d.battery_units == 0 {
            Some("PreArm: Battery 1 below minimum arming capacity".to_string())
        } else if !d.flight.landed {
            Some("Arm: Vehicle not landed".to_string())
        } else if forced {
            None
        } else if !self.mode.allows_arming() {
            Some(format!("Arm: {} mode not armable", self.mode.name()))
        } else if self.battery_low && self.params.get("ARMING_CHECK") != 0.0 {
            Some("PreArm: Battery 1 low capacity failsafe".to_string())
        } else {
            None
        };
        let (refused, armed_text) = match self.autopilot {
            Autopilot::ArduPilot => (MavResult::MAV_RESULT_FAILED, "Arming motors"),
            Autopilot::Px4 => (
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                "Armed by external command",
            ),
        };
        if let Some(why) = refusal {
            out.push(status_text(MavSeverity::MAV_SEVERITY_CRITICAL, &why));
            return refused;
        }
        self.armed = true;
        self.took_off = false;
        self.on_ground_since = Some(now);
        out.push(status_text(MavSeverity::MAV_SEVERITY_INFO, armed_text));
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// The ENU point of a location and its altitude (0, 0 = here); `None` for a frame that
    /// is not a global one.
    pub(super) fn location_point(
        &self,
        at: Location,
        alt: f32,
        view: &View<'_>,
    ) -> Option<Vector3<f64>> {
        use MavFrame::*;
        if !matches!(
            at.frame,
            MAV_FRAME_GLOBAL
                | MAV_FRAME_GLOBAL_INT
                | MAV_FRAME_GLOBAL_RELATIVE_ALT
                | MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
                | MAV_FRAME_GLOBAL_TERRAIN_ALT
                | MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
        ) || !alt.is_finite()
            || at.lat_e7.unsigned_abs() > 900_000_000
            || at.lon_e7.unsigned_abs() > 1_800_000_000
        {
            return None;
        }
        let f = &view.drone.flight;
        let (e, n) = if at.lat_e7 == 0 && at.lon_e7 == 0 {
            (f.pos_enu_m.x, f.pos_enu_m.y)
        } else {
            let [e, n, _] = self.geo.int_to_enu(at.lat_e7, at.lon_e7, 0.0);
            (e, n)
        };
        let z = self.altitude_in_frame(at.frame, f64::from(alt), e, n, view);
        // Never above the flight model's ceiling over that point.
        let ceiling = view.world.terrain.height_at(e, n) + view.limits.ceiling_agl_m;
        Some(Vector3::new(e, n, z.min(ceiling)))
    }

    /// MISSION_ITEM(_INT) with current = 2 (go there) or 3 (change altitude only), in GUIDED.
    fn guided_item(
        &mut self,
        now: SimTime,
        current: u8,
        at: Location,
        alt: f32,
        view: &View<'_>,
    ) -> MavMissionResult {
        let f = &view.drone.flight;
        if self.mode != CopterMode::Guided || !self.armed || f.landed {
            return MavMissionResult::MAV_MISSION_ERROR;
        }
        let Some(mut target) = self.location_point(at, alt, view) else {
            return MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME;
        };
        if current == 3 {
            let (x, y) = match self.guided {
                Some((Guided::Position { enu_m, .. }, _)) => (enu_m.x, enu_m.y),
                _ => self
                    .hold
                    .map_or((f.pos_enu_m.x, f.pos_enu_m.y), |(p, _)| (p.x, p.y)),
            };
            target.x = x;
            target.y = y;
        } else if current != 2 {
            return MavMissionResult::MAV_MISSION_INVALID;
        }
        self.guided = Some((
            Guided::Position {
                enu_m: target,
                yaw_rad: None,
            },
            now,
        ));
        self.stats.setpoints += 1;
        MavMissionResult::MAV_MISSION_ACCEPTED
    }

    /// DO_CHANGE_SPEED: param 1 the kind (0, 1 horizontal; 2 climb; 3 descent), param 2 the
    /// speed in m/s (-1 unchanged, -2 back to the parameter).
    pub(super) fn change_speed(&mut self, kind: f32, speed: f32) -> MavResult {
        let slot = match kind as i32 {
            0 | 1 => 0,
            2 => 1,
            3 => 2,
            _ => return MavResult::MAV_RESULT_FAILED,
        };
        if speed == -1.0 {
        } else if speed == -2.0 {
            self.speed_override[slot] = None;
        } else if speed > 0.0 && speed.is_finite() {
            self.speed_override[slot] = Some(f64::from(speed));
        } else {
            return MavResult::MAV_RESULT_FAILED;
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// CONDITION_YAW: param 1 the angle, degrees; param 3 the direction of a relative turn
    /// (-1 counter-clockwise); param 4 relative (1) or absolute (0).
    pub(super) fn condition_yaw(&mut self, p: [f32; 4], yaw_now: f64) -> MavResult {
        if !(0.0..=360.0).contains(&p[0]) || !(p[3] == 0.0 || p[3] == 1.0) {
            return MavResult::MAV_RESULT_FAILED;
        }
        let angle = f64::from(p[0]).to_radians();
        let yaw = wrap_pi(if p[3] == 1.0 {
            yaw_now + if p[2] < 0.0 { -angle } else { angle }
        } else {
            angle
        });
        self.yaw_target = Some(yaw);
        if let Some((_, y)) = self.hold.as_mut() {
            *y = yaw;
        }
        if let Some((Guided::Position { yaw_rad, .. }, _)) = self.guided.as_mut() {
            *yaw_rad = Some(yaw);
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// SET_POSITION_TARGET_GLOBAL_INT: a position (latitude, longitude, altitude in the
    /// frame) or an earth-frame velocity, under the same rules as the local setpoint.
    pub(super) fn global_setpoint(
        &mut self,
        now: SimTime,
        t: &reforest_bridge::dialect::SET_POSITION_TARGET_GLOBAL_INT_DATA,
        view: &View<'_>,
    ) {
        // Resolved into a local NED setpoint, then parsed and flown as one.
        let position = t.type_mask.bits() & 0x0007 == 0;
        let at = Location {
            lat_e7: t.lat_int,
            lon_e7: t.lon_int,
            frame: t.coordinate_frame,
        };
        let xyz = if position {
            match self.location_point(at, t.alt, view) {
                Some(p) => self.to_local_ned(p, view),
                None => {
                    self.stats.setpoints_refused += 1;
                    return;
                }
            }
        } else {
            [0.0; 3]
        };
        let local = reforest_bridge::dialect::SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: t.time_boot_ms,
            x: xyz[0],
            y: xyz[1],
            z: xyz[2],
            vx: t.vx,
            vy: t.vy,
            vz: t.vz,
            afx: t.afx,
            afy: t.afy,
            afz: t.afz,
            yaw: t.yaw,
            yaw_rate: t.yaw_rate,
            type_mask: t.type_mask,
            target_system: t.target_system,
            target_component: t.target_component,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        };
        self.setpoint(now, &local, view);
    }

    pub(super) fn setpoint(
        &mut self,
        now: SimTime,
        t: &reforest_bridge::dialect::SET_POSITION_TARGET_LOCAL_NED_DATA,
        view: &View<'_>,
    ) {
        let f = &view.drone.flight;
        let Ok(target) = parse_target(t) else {
            self.stats.setpoints_refused += 1;
            return;
        };
        // PX4: every valid setpoint, in any mode, is the offboard signal; in OFFBOARD it
        // flies on the ground too (a climb takes off). ArduCopter flies them only airborne.
        let px4 = self.autopilot == Autopilot::Px4;
        if px4 {
            self.note_offboard_setpoint(now);
        }
        if self.mode != CopterMode::Guided
            || (f.landed && !px4)
            || self.takeoff_z.is_some()
            || !self.armed
        {
            self.stats.setpoints_refused += 1;
            return;
        }
        let g = match target {
            Target::VelocityBody {
                frd_m_s,
                yaw_rate_rad_s,
            } => Guided::Velocity {
                forward_m_s: f64::from(frd_m_s[0]),
                right_m_s: f64::from(frd_m_s[1]),
                up_m_s: -f64::from(frd_m_s[2]),
                yaw_rate_rad_s: f64::from(yaw_rate_rad_s.unwrap_or(0.0)),
            },
            Target::VelocityNed {
                ned_m_s,
                yaw_rate_rad_s,
            } => Guided::VelocityEnu {
                enu_m_s: ned_vec_to_enu(ned_m_s),
                yaw_rate_rad_s: f64::from(yaw_rate_rad_s.unwrap_or(0.0)),
            },
            Target::Position {
                xyz_m,
                frame,
                yaw_rad,
            } => {
                let v = ned_vec_to_enu(xyz_m);
                let enu = match frame {
                    PositionFrame::LocalNed => self.ekf_origin(view) + v,
                    PositionFrame::OffsetNed => f.pos_enu_m + v,
                    PositionFrame::OffsetBody => {
                        // v is (right, forward, up) after the NED->ENU swap.
                        let (e, n) = body_to_enu(f.yaw_rad, v.y, v.x);
                        f.pos_enu_m + Vector3::new(e, n, v.z)
                    }
                };
                Guided::Position {
                    enu_m: enu,
                    yaw_rad: yaw_rad.map(f64::from),
                }
            }
        };
        self.guided = Some((g, now));
        self.stats.setpoints += 1;
    }

    pub(super) fn set_interval(&mut self, now: SimTime, id: f32, interval_us: f32) -> MavResult {
        let Some(stream) = self
            .streams
            .iter_mut()
            .find(|s| id >= 0.0 && s.id == id as u32)
        else {
            return if id as u32 == MSG_HEARTBEAT {
                MavResult::MAV_RESULT_ACCEPTED
            } else {
                MavResult::MAV_RESULT_FAILED
            };
        };
        if !interval_us.is_finite() {
            return MavResult::MAV_RESULT_FAILED;
        }
        stream.interval_us = if interval_us < 0.0 {
            None
        } else if interval_us == 0.0 {
            STREAMS
                .iter()
                .find(|&&(s, _)| s == stream.id)
                .and_then(|&(_, d)| d)
        } else {
            Some(interval_us as u64)
        };
        stream.next_due = now;
        MavResult::MAV_RESULT_ACCEPTED
    }

    pub(super) fn request_data_stream(
        &mut self,
        now: SimTime,
        group: MavDataStream,
        rate_hz: u16,
        start: u8,
    ) {
        // ArduCopter's stream groups (GCS_Mavlink.cpp's STREAM_* lists), of what it sends.
        let ids: &[u32] = match group {
            MavDataStream::MAV_DATA_STREAM_ALL => &[
                SYS_STATUS_DATA::ID,
                SYSTEM_TIME_DATA::ID,
                ATTITUDE_DATA::ID,
                LOCAL_POSITION_NED_DATA::ID,
                GLOBAL_POSITION_INT_DATA::ID,
                DISTANCE_SENSOR_DATA::ID,
                TERRAIN_REPORT_DATA::ID,
                BATTERY_STATUS_DATA::ID,
                HOME_POSITION_DATA::ID,
                EXTENDED_SYS_STATE_DATA::ID,
                NAMED_VALUE_INT_DATA::ID,
                GPS_RAW_INT_DATA::ID,
                VFR_HUD_DATA::ID,
                EKF_STATUS_REPORT_DATA::ID,
                MISSION_CURRENT_DATA::ID,
            ],
            MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS => &[
                SYS_STATUS_DATA::ID,
                EXTENDED_SYS_STATE_DATA::ID,
                GPS_RAW_INT_DATA::ID,
                MISSION_CURRENT_DATA::ID,
            ],
            MavDataStream::MAV_DATA_STREAM_POSITION => {
                &[LOCAL_POSITION_NED_DATA::ID, GLOBAL_POSITION_INT_DATA::ID]
            }
            MavDataStream::MAV_DATA_STREAM_EXTRA1 => &[ATTITUDE_DATA::ID],
            MavDataStream::MAV_DATA_STREAM_EXTRA2 => &[VFR_HUD_DATA::ID],
            MavDataStream::MAV_DATA_STREAM_EXTRA3 => &[
                SYSTEM_TIME_DATA::ID,
                DISTANCE_SENSOR_DATA::ID,
                TERRAIN_REPORT_DATA::ID,
                BATTERY_STATUS_DATA::ID,
                NAMED_VALUE_INT_DATA::ID,
                EKF_STATUS_REPORT_DATA::ID,
            ],
            _ => &[],
        };
        for s in self.streams.iter_mut().filter(|s| ids.contains(&s.id)) {
            s.interval_us = (start != 0 && rate_hz > 0).then(|| 1_000_000 / u64::from(rate_hz));
            s.next_due = now;
        }
    }
}
