//! One ArduCopter-compatible MAVLink vehicle over one drone of the env — a pure core.
//!
//! Messages and the simulated time come in, messages and the drone's [`Control`] go out; the
//! sockets, the clock and the routing live in [`crate::server`]. Per decision step the server
//! calls, in order: [`Vehicle::handle`] for every message received, [`Vehicle::control`] for
//! the physical command of the step, the env step, then [`Vehicle::report`] for the telemetry
//! and events of its outcome.
//!
//! | behaviour | as in ArduCopter |
//! |---|---|
//! | HEARTBEAT 1 Hz | QUADROTOR, ARDUPILOTMEGA, base_mode CUSTOM_MODE_ENABLED (+ SAFETY_ARMED), custom_mode = mode, status STANDBY / ACTIVE / CRITICAL (failsafe) / EMERGENCY (depleted, crashed) |
//! | modes | GUIDED 4, LOITER 5, RTL 6, LAND 9, BRAKE 17 via SET_MODE or MAV_CMD_DO_SET_MODE; others FAILED; boots in STABILIZE 0 |
//! | arm / disarm | MAV_CMD_COMPONENT_ARM_DISARM; arming only on the ground in GUIDED, LOITER or BRAKE; disarm in the air only with the force code 21196; auto-disarm after DISARM_DELAY on the ground, and on landing in LAND / RTL |
//! | take-off | MAV_CMD_NAV_TAKEOFF p7 = altitude above ground: FAILED unless armed, landed and GUIDED; climbs at WPNAV_SPEED_UP |
//! | setpoints | SET_POSITION_TARGET_LOCAL_NED in LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED; velocity (+ yaw rate) or position (+ yaw); ignored unless GUIDED and airborne; after GUID_TIMEOUT without one: brake and hold |
//! | seed | MAV_CMD_DO_GRIPPER p2 = 0 (release) drops the seed: ACCEPTED, or FAILED without one |
//! | streams | defaults below; MAV_CMD_SET_MESSAGE_INTERVAL, MAV_CMD_REQUEST_MESSAGE, REQUEST_DATA_STREAM |
//! | failsafes | controller heartbeats lost for FS_GCS_TIMEOUT: RTL; BATT_LOW_MAH left: BATT_FS_LOW_ACT (RTL by default); depleted: forced landing (the world's) |
//! | parameters, mission, time | PARAM_REQUEST_LIST / READ / SET over [`crate::params`]; an empty mission; TIMESYNC |
//! | camera | component 100 sends each decision step's frame ([`reforest_bridge::image`]) |

// ArduPilot still serves SET_MODE, REQUEST_DATA_STREAM, MISSION_REQUEST and
// REQUEST_AUTOPILOT_CAPABILITIES, and MAVProxy and older GCSs still send them.
#![allow(deprecated)]

use mavlink::MavHeader;
use nalgebra::Vector3;
use reforest_bridge::dialect::{
    ATTITUDE_DATA, AUTOPILOT_VERSION_DATA, BATTERY_STATUS_DATA, COMMAND_ACK_DATA,
    DISTANCE_SENSOR_DATA, EXTENDED_SYS_STATE_DATA, GLOBAL_POSITION_INT_DATA, HEARTBEAT_DATA,
    HOME_POSITION_DATA, LOCAL_POSITION_NED_DATA, MISSION_ACK_DATA, MISSION_COUNT_DATA,
    MavAutopilot, MavBatteryFunction, MavBatteryType, MavCmd, MavDataStream, MavDistanceSensor,
    MavLandedState, MavMessage, MavMissionResult, MavModeFlag, MavParamType, MavProtocolCapability,
    MavResult, MavSensorOrientation, MavSeverity, MavState, MavSysStatusSensor, MavType,
    MavVtolState, NAMED_VALUE_INT_DATA, PARAM_VALUE_DATA, STATUSTEXT_DATA, SYS_STATUS_DATA,
    SYSTEM_TIME_DATA, TERRAIN_REPORT_DATA, TIMESYNC_DATA,
};
use reforest_bridge::geo::{GeoOrigin, enu_to_ned};
use reforest_bridge::image::{CAMERA_COMPONENT_ID, IMAGE_BYTES, encode_image, quantize};
use reforest_bridge::telemetry::NAME_SEED;
use reforest_bridge::time::SimDuration;
use reforest_bridge::vocab::{PositionFrame, Target, parse_target};
use reforest_bridge::{CopterMode, SimTime};

use crate::camera::Frame;
use crate::env::{Control, Drone, DroneStep, Terminal};
use crate::flight::{Command, FlightLimits, wrap_pi};
use crate::params::Params;
use crate::world::World;

/// MAVLink component id of the autopilot.
pub const AUTOPILOT_COMPONENT_ID: u8 = 1;
/// Position-hold gain, 1/s (ArduPilot PSC_POSXY_P is 1).
const POS_P_PER_S: f64 = 1.0;
/// Vertical position gain, 1/s (ArduPilot PSC_POSZ_P is 1).
const POS_Z_P_PER_S: f64 = 1.0;
/// Yaw-toward-target gain, 1/s.
const YAW_P_PER_S: f64 = 2.0;
/// Below this height LAND descends at LAND_SPEED, above it at WPNAV_SPEED_DN, m.
const LAND_SLOW_BELOW_M: f64 = 10.0;
/// Take-off is complete within this of the target height, m.
const TAKEOFF_DONE_M: f64 = 0.3;
/// RTL turns to its landing phase within this of the station, horizontally, m.
const RTL_ARRIVED_M: f64 = 1.0;
/// MAVLink FTP: the NAK opcode, and the "unknown command" error.
const FTP_OPCODE_NAK: u8 = 129;
const FTP_ERROR_UNKNOWN_COMMAND: u8 = 4;
/// ArduPilot's magic number that forces a disarm in flight.
const FORCE_DISARM: f32 = 21196.0;
/// ArduCopter 4.5.0, official release: what AUTOPILOT_VERSION reports.
const FLIGHT_SW_VERSION: u32 = (4 << 24) | (5 << 16) | 255;

/// Messages this vehicle can stream, with their default interval (None = off).
const STREAMS: &[(u32, Option<u64>)] = &[
    (1, Some(1_000_000)),   // SYS_STATUS
    (2, Some(1_000_000)),   // SYSTEM_TIME
    (30, Some(250_000)),    // ATTITUDE
    (32, Some(250_000)),    // LOCAL_POSITION_NED
    (33, Some(250_000)),    // GLOBAL_POSITION_INT
    (132, Some(250_000)),   // DISTANCE_SENSOR
    (136, Some(1_000_000)), // TERRAIN_REPORT
    (147, Some(1_000_000)), // BATTERY_STATUS
    (242, Some(2_000_000)), // HOME_POSITION
    (245, Some(1_000_000)), // EXTENDED_SYS_STATE
    (252, Some(1_000_000)), // NAMED_VALUE_INT "SEED"
];
/// Message id of AUTOPILOT_VERSION (request only).
const MSG_AUTOPILOT_VERSION: u32 = 148;
/// Message id of HEARTBEAT (always 1 Hz).
const MSG_HEARTBEAT: u32 = 0;

/// What the vehicle reads of the world each call: its drone, the world, the flight limits.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// The drone this vehicle flies.
    pub drone: &'a Drone,
    /// The world (station = home).
    pub world: &'a World,
    /// What the PID layer can do.
    pub limits: &'a FlightLimits,
}

/// One message to send, from the autopilot or the camera component.
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    /// Sending component id.
    pub component: u8,
    /// The message.
    pub msg: MavMessage,
}

/// Counters of what a vehicle was sent and what it made of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct VehicleStats {
    /// Messages handled.
    pub messages: u64,
    /// COMMAND_LONG / COMMAND_INT received.
    pub commands: u64,
    /// Commands answered with something other than ACCEPTED.
    pub commands_refused: u64,
    /// Setpoints accepted.
    pub setpoints: u64,
    /// Setpoints ignored (not GUIDED, on the ground) or refused (bad frame, mask or NaN).
    pub setpoints_refused: u64,
    /// Messages of a kind the vehicle does not handle.
    pub unhandled: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum RtlPhase {
    Climb,
    Return,
    Land,
}

#[derive(Debug, Clone, Copy)]
struct Stream {
    id: u32,
    interval_us: Option<u64>,
    next_due: SimTime,
}

/// A guided target resolved into the earth frame at receipt.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Guided {
    /// Body-frame velocity (forward, right, up), m/s, and yaw rate.
    Velocity {
        forward: f64,
        right: f64,
        up: f64,
        yaw_rate: f64,
    },
    /// Earth-frame velocity, ENU m/s, and yaw rate.
    VelocityEnu { enu: Vector3<f64>, yaw_rate: f64 },
    /// A point to fly to, ENU m, and a heading to hold.
    Position { enu: Vector3<f64>, yaw: Option<f64> },
}

/// One simulated ArduCopter.
#[derive(Debug, Clone)]
pub struct Vehicle {
    params: Params,
    mode: CopterMode,
    armed: bool,
    takeoff_z: Option<f64>,
    guided: Option<(Guided, SimTime)>,
    hold: Option<(Vector3<f64>, f64)>,
    rtl: RtlPhase,
    last_controller_heartbeat: Option<SimTime>,
    gcs_failsafe: bool,
    battery_low: bool,
    down: bool,
    on_ground_since: Option<SimTime>,
    drop_requested: bool,
    last_answer_ms: Option<u32>,
    streams: Vec<Stream>,
    once: Vec<u32>,
    next_heartbeat: SimTime,
    geo: GeoOrigin,
    unix_epoch_us: u64,
    /// What it has seen.
    pub stats: VehicleStats,
}

fn ack(command: MavCmd, result: MavResult) -> Outgoing {
    Outgoing {
        component: AUTOPILOT_COMPONENT_ID,
        msg: MavMessage::COMMAND_ACK(COMMAND_ACK_DATA { command, result }),
    }
}

fn autopilot(msg: MavMessage) -> Outgoing {
    Outgoing {
        component: AUTOPILOT_COMPONENT_ID,
        msg,
    }
}

/// A STATUSTEXT from the autopilot.
pub fn status_text(severity: MavSeverity, text: &str) -> Outgoing {
    autopilot(MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: text.into(),
    }))
}

impl Vehicle {
    /// The vehicle of drone `index` (sysid `index + 1`), with WGS84 positions from `geo` and
    /// SYSTEM_TIME counted from `unix_epoch_us`.
    pub fn new(index: usize, geo: GeoOrigin, unix_epoch_us: u64) -> Vehicle {
        let sysid = u8::try_from(index + 1).unwrap_or(u8::MAX);
        Vehicle {
            params: Params::new(sysid),
            mode: CopterMode::Stabilize,
            armed: false,
            takeoff_z: None,
            guided: None,
            hold: None,
            rtl: RtlPhase::Climb,
            last_controller_heartbeat: None,
            gcs_failsafe: false,
            battery_low: false,
            down: false,
            on_ground_since: None,
            drop_requested: false,
            last_answer_ms: None,
            streams: STREAMS
                .iter()
                .map(|&(id, interval_us)| Stream {
                    id,
                    interval_us,
                    next_due: SimTime::ZERO,
                })
                .collect(),
            once: Vec::new(),
            next_heartbeat: SimTime::ZERO,
            geo,
            unix_epoch_us,
            stats: VehicleStats::default(),
        }
    }

    /// MAVLink system id (SYSID_THISMAV).
    pub fn sysid(&self) -> u8 {
        self.params.get("SYSID_THISMAV") as u8
    }

    /// Flight mode.
    pub fn mode(&self) -> CopterMode {
        self.mode
    }

    /// Motors armed.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// `time_boot_ms` of the last setpoint received: a lockstep controller's answer.
    pub fn last_answer_ms(&self) -> Option<u32> {
        self.last_answer_ms
    }

    /// Sets the interval of stream `id` (microseconds; `None` stops it), as
    /// MAV_CMD_SET_MESSAGE_INTERVAL would; false for a message this vehicle does not stream.
    pub fn set_stream_interval(&mut self, id: u32, interval_us: Option<u64>) -> bool {
        match self.streams.iter_mut().find(|s| s.id == id) {
            Some(s) => {
                s.interval_us = interval_us;
                true
            }
            None => false,
        }
    }

    /// The frame clock again (HEARTBEAT and LOCAL_POSITION_NED as of `now`), for a lockstep
    /// server that re-sends the current frame to controllers that have not heard it yet.
    pub fn frame_messages(&self, now: SimTime, view: &View<'_>, out: &mut Vec<Outgoing>) {
        out.push(autopilot(self.heartbeat()));
        if let Some(m) = self.build(32, now, view) {
            out.push(autopilot(m));
        }
    }

    /// Whether a message is for this vehicle's autopilot: addressed to its sysid or to all.
    pub fn accepts(&self, msg: &MavMessage) -> bool {
        use mavlink::Message;
        let system_ok = match msg.target_system_id() {
            None | Some(0) => true,
            Some(s) => s == self.sysid(),
        };
        let component_ok = matches!(
            msg.target_component_id(),
            None | Some(0) | Some(AUTOPILOT_COMPONENT_ID)
        );
        system_ok && component_ok
    }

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
        match msg {
            MavMessage::HEARTBEAT(h) => {
                let is_vehicle = !matches!(
                    h.mavtype,
                    MavType::MAV_TYPE_GCS
                        | MavType::MAV_TYPE_ONBOARD_CONTROLLER
                        | MavType::MAV_TYPE_GENERIC
                );
                if from.system_id != u32::from(self.sysid()) && !is_vehicle {
                    self.last_controller_heartbeat = Some(now);
                    self.gcs_failsafe = false;
                }
            }
            MavMessage::COMMAND_LONG(c) => {
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                ];
                let r = self.command(now, c.command, p, view, out);
                out.push(ack(c.command, r));
            }
            MavMessage::COMMAND_INT(c) => {
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
                ];
                let r = self.command(now, c.command, p, view, out);
                out.push(ack(c.command, r));
            }
            MavMessage::SET_MODE(m) => {
                let r = self.set_mode(m.custom_mode, now, view);
                self.count_result(r);
                out.push(ack(MavCmd::MAV_CMD_DO_SET_MODE, r));
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(t) => {
                // Any stamped setpoint answers the lockstep frame, whatever the mode.
                self.last_answer_ms = Some(t.time_boot_ms);
                self.setpoint(now, t, view);
            }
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
                match self.params.set(&name, s.param_value) {
                    Ok((i, _)) => out.push(self.param_value(i)),
                    Err(_) => {
                        // ArduPilot answers a refused set with the unchanged value.
                        if let Some((i, _)) = self.params.find(&name) {
                            out.push(self.param_value(i));
                        }
                    }
                }
            }
            MavMessage::MISSION_REQUEST_LIST(_) => {
                out.push(autopilot(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count: 0,
                    target_system: from.system_id as u8,
                    target_component: from.component_id,
                })))
            }
            MavMessage::MISSION_COUNT(c) => {
                let result = if c.count == 0 {
                    MavMissionResult::MAV_MISSION_ACCEPTED
                } else {
                    MavMissionResult::MAV_MISSION_UNSUPPORTED
                };
                out.push(self.mission_ack(from, result));
            }
            MavMessage::MISSION_CLEAR_ALL(_) => {
                out.push(self.mission_ack(from, MavMissionResult::MAV_MISSION_ACCEPTED))
            }
            MavMessage::MISSION_REQUEST_INT(_) | MavMessage::MISSION_REQUEST(_) => {
                out.push(self.mission_ack(from, MavMissionResult::MAV_MISSION_INVALID_SEQUENCE))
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

    fn count_result(&mut self, r: MavResult) {
        if r != MavResult::MAV_RESULT_ACCEPTED {
            self.stats.commands_refused += 1;
        }
    }

    fn mission_ack(&self, to: &MavHeader, result: MavMissionResult) -> Outgoing {
        autopilot(MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: to.system_id as u8,
            target_component: to.component_id,
            mavtype: result,
        }))
    }

    fn param_value(&self, i: usize) -> Outgoing {
        let all = self.params.all();
        let p = &all[i];
        autopilot(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: p.value,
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

    fn command(
        &mut self,
        now: SimTime,
        cmd: MavCmd,
        p: [f32; 7],
        view: &View<'_>,
        out: &mut Vec<Outgoing>,
    ) -> MavResult {
        use MavResult::*;
        self.stats.commands += 1;
        let d = view.drone;
        let landed = d.flight.landed;
        let r = match cmd {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if p[0] == 1.0 => {
                let armable = matches!(
                    self.mode,
                    CopterMode::Guided | CopterMode::Loiter | CopterMode::Brake
                );
                if self.armed {
                    MAV_RESULT_ACCEPTED
                } else if !landed || !armable || self.down || d.battery_units == 0 {
                    MAV_RESULT_FAILED
                } else {
                    self.armed = true;
                    self.on_ground_since = Some(now);
                    out.push(status_text(MavSeverity::MAV_SEVERITY_INFO, "Arming motors"));
                    MAV_RESULT_ACCEPTED
                }
            }
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if p[0] == 0.0 => {
                if landed || p[1] == FORCE_DISARM {
                    self.disarm(out);
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_FAILED
                }
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                let alt = f64::from(p[6]);
                if self.armed
                    && landed
                    && self.mode == CopterMode::Guided
                    && alt.is_finite()
                    && alt > 0.0
                {
                    let ground = d.flight.pos_enu_m.z - d.agl_m;
                    self.takeoff_z = Some(ground + alt.min(view.limits.ceiling_agl_m));
                    self.hold = Some((d.flight.pos_enu_m, d.flight.yaw_rad));
                    self.guided = None;
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_FAILED
                }
            }
            MavCmd::MAV_CMD_NAV_LAND => self.set_mode(CopterMode::Land.number(), now, view),
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                self.set_mode(CopterMode::Rtl.number(), now, view)
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                if p[0] as u8 & MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() != 0
                    && p[1].is_finite()
                    && p[1] >= 0.0
                {
                    self.set_mode(p[1] as u32, now, view)
                } else {
                    MAV_RESULT_FAILED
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

    fn disarm(&mut self, out: &mut Vec<Outgoing>) {
        if self.armed {
            self.armed = false;
            self.takeoff_z = None;
            self.guided = None;
            out.push(status_text(
                MavSeverity::MAV_SEVERITY_INFO,
                "Disarming motors",
            ));
        }
    }

    fn set_mode(&mut self, number: u32, _now: SimTime, view: &View<'_>) -> MavResult {
        let Some(mode) = CopterMode::settable(number) else {
            return MavResult::MAV_RESULT_FAILED;
        };
        let f = &view.drone.flight;
        if mode != self.mode {
            self.mode = mode;
            self.guided = None;
            self.takeoff_z = None;
            self.rtl = RtlPhase::Climb;
        }
        self.hold = Some((stopping_point(f), f.yaw_rad));
        MavResult::MAV_RESULT_ACCEPTED
    }

    fn setpoint(
        &mut self,
        now: SimTime,
        t: &reforest_bridge::dialect::SET_POSITION_TARGET_LOCAL_NED_DATA,
        view: &View<'_>,
    ) {
        let f = &view.drone.flight;
        if self.mode != CopterMode::Guided || f.landed || self.takeoff_z.is_some() || !self.armed {
            self.stats.setpoints_refused += 1;
            return;
        }
        let Ok(target) = parse_target(t) else {
            self.stats.setpoints_refused += 1;
            return;
        };
        let g = match target {
            Target::VelocityBody {
                frd_m_s,
                yaw_rate_rad_s,
            } => Guided::Velocity {
                forward: f64::from(frd_m_s[0]),
                right: f64::from(frd_m_s[1]),
                up: -f64::from(frd_m_s[2]),
                yaw_rate: f64::from(yaw_rate_rad_s.unwrap_or(0.0)),
            },
            Target::VelocityNed {
                ned_m_s,
                yaw_rate_rad_s,
            } => Guided::VelocityEnu {
                enu: Vector3::new(
                    f64::from(ned_m_s[1]),
                    f64::from(ned_m_s[0]),
                    -f64::from(ned_m_s[2]),
                ),
                yaw_rate: f64::from(yaw_rate_rad_s.unwrap_or(0.0)),
            },
            Target::Position {
                xyz_m,
                frame,
                yaw_rad,
            } => {
                let v = Vector3::new(
                    f64::from(xyz_m[1]),
                    f64::from(xyz_m[0]),
                    -f64::from(xyz_m[2]),
                );
                let enu = match frame {
                    PositionFrame::LocalNed => v,
                    PositionFrame::OffsetNed => f.pos_enu_m + v,
                    PositionFrame::OffsetBody => {
                        // v is (right, forward, up) after the NED->ENU swap.
                        let (s, c) = libm::sincos(f.yaw_rad);
                        let (fwd, right) = (v.y, v.x);
                        f.pos_enu_m + Vector3::new(s * fwd + c * right, c * fwd - s * right, v.z)
                    }
                };
                Guided::Position {
                    enu,
                    yaw: yaw_rad.map(f64::from),
                }
            }
        };
        self.guided = Some((g, now));
        self.stats.setpoints += 1;
    }

    fn set_interval(&mut self, now: SimTime, id: f32, interval_us: f32) -> MavResult {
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

    fn request_data_stream(&mut self, now: SimTime, group: MavDataStream, rate_hz: u16, start: u8) {
        let ids: &[u32] = match group {
            MavDataStream::MAV_DATA_STREAM_ALL => &[1, 2, 30, 32, 33, 132, 136, 147, 242, 245, 252],
            MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS => &[1, 245],
            MavDataStream::MAV_DATA_STREAM_POSITION => &[32, 33],
            MavDataStream::MAV_DATA_STREAM_EXTRA1 => &[30],
            MavDataStream::MAV_DATA_STREAM_EXTRA3 => &[2, 132, 136, 147, 252],
            _ => &[],
        };
        for s in self.streams.iter_mut().filter(|s| ids.contains(&s.id)) {
            s.interval_us = (start != 0 && rate_hz > 0).then(|| 1_000_000 / u64::from(rate_hz));
            s.next_due = now;
        }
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
            return Control::default();
        }

        // Failsafes.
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
                    self.set_mode(CopterMode::Rtl.number(), now, view);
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
                        self.set_mode(CopterMode::Land.number(), now, view);
                    }
                    2 if !matches!(self.mode, CopterMode::Rtl | CopterMode::Land) => {
                        self.set_mode(CopterMode::Rtl.number(), now, view);
                    }
                    _ => {}
                }
            }
        } else if self.battery_low && remaining_mah > f64::from(self.params.get("BATT_LOW_MAH")) {
            self.battery_low = false; // Recharged at the station.
        }

        // On the ground: auto-disarm, and the end of a landing.
        if self.armed && f.landed && self.takeoff_z.is_none() {
            let landing = self.mode == CopterMode::Land
                || (self.mode == CopterMode::Rtl && self.rtl == RtlPhase::Land);
            let since = *self.on_ground_since.get_or_insert(now);
            let delay = f64::from(self.params.get("DISARM_DELAY"));
            if landing || (delay > 0.0 && now.saturating_since(since).as_secs_f64() >= delay) {
                self.disarm(out);
            }
        } else if !f.landed {
            self.on_ground_since = None;
        }

        let drop_seed = std::mem::take(&mut self.drop_requested);
        let command = if self.armed {
            self.flight_command(now, view)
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
        }
    }

    fn flight_command(&mut self, now: SimTime, view: &View<'_>) -> Command {
        let d = view.drone;
        let f = &d.flight;
        let lim = view.limits;
        let here = (stopping_point(f), f.yaw_rad);
        let cm = |name: &str| f64::from(self.params.get(name)) / 100.0;
        let (speed, speed_up, speed_dn) = (
            cm("WPNAV_SPEED"),
            cm("WPNAV_SPEED_UP"),
            cm("WPNAV_SPEED_DN"),
        );
        // Fly to a point at the waypoint speeds (take-off, holds, RTL's return).
        let fly_to =
            |p: Vector3<f64>, yaw: Option<f64>| goto(d, p, yaw, speed, speed_up, speed_dn, lim);
        match self.mode {
            CopterMode::Stabilize => Command {
                climb_m_s: -1.0,
                ..Command::default()
            },
            CopterMode::Guided => {
                if let Some(z) = self.takeoff_z {
                    let (hold, yaw) = *self.hold.get_or_insert(here);
                    if (z - f.pos_enu_m.z).abs() < TAKEOFF_DONE_M {
                        self.takeoff_z = None;
                        self.hold = Some((Vector3::new(hold.x, hold.y, z), yaw));
                    }
                    return fly_to(Vector3::new(hold.x, hold.y, z), Some(yaw));
                }
                let timeout =
                    SimDuration::from_secs_f64(f64::from(self.params.get("GUID_TIMEOUT")));
                match self.guided {
                    Some((g, at)) if now.saturating_since(at) <= timeout => {
                        self.hold = None;
                        guided_command(d, g, speed, speed_up, speed_dn, lim)
                    }
                    _ => {
                        // No setpoint, or it timed out: brake and hold where it stopped.
                        self.guided = None;
                        let (p, yaw) = *self.hold.get_or_insert(here);
                        fly_to(p, Some(yaw))
                    }
                }
            }
            CopterMode::Loiter | CopterMode::Brake => {
                let (p, yaw) = *self.hold.get_or_insert(here);
                fly_to(p, Some(yaw))
            }
            CopterMode::Land => {
                let (p, yaw) = *self.hold.get_or_insert(here);
                let mut c = goto(
                    d,
                    Vector3::new(p.x, p.y, f.pos_enu_m.z),
                    Some(yaw),
                    speed,
                    0.0,
                    0.0,
                    lim,
                );
                c.climb_m_s = -land_speed(d, cm("LAND_SPEED"), speed_dn);
                c
            }
            CopterMode::Rtl => {
                let home = view.world.station.pos_enu_m;
                let ground = f.pos_enu_m.z - d.agl_m;
                let rtl_z = (home.z + cm("RTL_ALT"))
                    .max(f.pos_enu_m.z)
                    .max(ground + 2.0);
                let h = (f.pos_enu_m.xy() - home.xy()).norm();
                match self.rtl {
                    RtlPhase::Climb => {
                        if f.pos_enu_m.z >= home.z + cm("RTL_ALT") - TAKEOFF_DONE_M
                            || h < RTL_ARRIVED_M
                        {
                            self.rtl = RtlPhase::Return;
                            self.hold = Some((Vector3::new(home.x, home.y, rtl_z), f.yaw_rad));
                        }
                        goto(
                            d,
                            Vector3::new(f.pos_enu_m.x, f.pos_enu_m.y, home.z + cm("RTL_ALT")),
                            Some(f.yaw_rad),
                            0.0,
                            speed_up,
                            0.0,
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
                            self.hold =
                                Some((Vector3::new(home.x, home.y, f.pos_enu_m.z), f.yaw_rad));
                        }
                        fly_to(Vector3::new(home.x, home.y, z), None)
                    }
                    RtlPhase::Land => {
                        let mut c = goto(
                            d,
                            Vector3::new(home.x, home.y, f.pos_enu_m.z),
                            Some(f.yaw_rad),
                            speed,
                            0.0,
                            0.0,
                            lim,
                        );
                        c.climb_m_s = -land_speed(d, cm("LAND_SPEED"), speed_dn);
                        c
                    }
                }
            }
        }
    }

    /// Telemetry and events after a step whose outcome for this drone was `step`, at the
    /// new time `now`; `frame` is the drone's camera frame.
    pub fn report(
        &mut self,
        now: SimTime,
        view: &View<'_>,
        step: &DroneStep,
        frame: &Frame,
        out: &mut Vec<Outgoing>,
    ) {
        if step.dropped {
            out.push(status_text(MavSeverity::MAV_SEVERITY_INFO, "Seed released"));
        }
        if step.serviced {
            out.push(status_text(
                MavSeverity::MAV_SEVERITY_INFO,
                "Serviced at station: battery full, seed loaded",
            ));
        }
        match step.terminal {
            Some(Terminal::OutOfEnergy) => out.push(status_text(
                MavSeverity::MAV_SEVERITY_EMERGENCY,
                "Battery depleted: forced landing",
            )),
            Some(Terminal::Crashed) => out.push(status_text(
                MavSeverity::MAV_SEVERITY_EMERGENCY,
                "Crash: vehicle down",
            )),
            None => {}
        }
        if now >= self.next_heartbeat {
            self.next_heartbeat = now + SimDuration::from_micros(1_000_000);
            out.push(autopilot(self.heartbeat()));
            out.push(Outgoing {
                component: CAMERA_COMPONENT_ID,
                msg: camera_heartbeat(),
            });
        }
        let once = std::mem::take(&mut self.once);
        for id in once {
            if let Some(m) = self.build(id, now, view) {
                out.push(autopilot(m));
            }
        }
        for i in 0..self.streams.len() {
            let s = self.streams[i];
            let Some(interval) = s.interval_us else {
                continue;
            };
            if now < s.next_due {
                continue;
            }
            let mut next = s.next_due + SimDuration::from_micros(interval);
            if next <= now {
                next = now + SimDuration::from_micros(interval); // Never burst to catch up.
            }
            self.streams[i].next_due = next;
            if let Some(m) = self.build(s.id, now, view) {
                out.push(autopilot(m));
            }
        }
        if self.params.get("SIM_CAM_ENABLE") != 0.0 {
            let mut px = [0u8; IMAGE_BYTES];
            for (p, v) in px.iter_mut().zip(frame.iter()) {
                *p = quantize(*v);
            }
            for msg in encode_image(&px) {
                out.push(Outgoing {
                    component: CAMERA_COMPONENT_ID,
                    msg,
                });
            }
        }
    }

    fn heartbeat(&self) -> MavMessage {
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
        if matches!(
            self.mode,
            CopterMode::Guided | CopterMode::Rtl | CopterMode::Land
        ) {
            base |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
        }
        if self.armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        let status = if self.down {
            MavState::MAV_STATE_EMERGENCY
        } else if self.gcs_failsafe || self.battery_low {
            MavState::MAV_STATE_CRITICAL
        } else if self.armed {
            MavState::MAV_STATE_ACTIVE
        } else {
            MavState::MAV_STATE_STANDBY
        };
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.mode.number(),
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: base,
            system_status: status,
            mavlink_version: 3,
        })
    }

    /// The message `id` as of now, if this vehicle produces it.
    fn build(&self, id: u32, now: SimTime, view: &View<'_>) -> Option<MavMessage> {
        let d = view.drone;
        let f = &d.flight;
        let ms = now.as_boot_millis();
        let p = f.pos_enu_m;
        let ned = enu_to_ned([p.x, p.y, p.z]);
        let v = enu_to_ned([f.vel_enu_m_s.x, f.vel_enu_m_s.y, f.vel_enu_m_s.z]);
        let home = view.world.station.pos_enu_m;
        let ground = p.z - d.agl_m;
        let frac = d.battery_frac();
        let capacity = f64::from(self.params.get("BATT_CAPACITY"));
        // A 4S pack: 16.8 V full, 13.2 V empty, linear between (good enough for a gauge).
        let millivolts = (13_200.0 + 3_600.0 * frac).round() as u16;
        let percent = (frac * 100.0).round() as i8;
        Some(match id {
            MSG_HEARTBEAT => self.heartbeat(),
            1 => {
                let sensors = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_LASER_POSITION
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY
                    | MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE;
                MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                    onboard_control_sensors_present: sensors,
                    onboard_control_sensors_enabled: sensors,
                    onboard_control_sensors_health: sensors,
                    load: 100,
                    voltage_battery: millivolts,
                    current_battery: if self.armed { 1500 } else { 50 },
                    battery_remaining: percent,
                    ..Default::default()
                })
            }
            2 => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                time_unix_usec: self.unix_epoch_us + now.as_micros(),
                time_boot_ms: ms,
            }),
            30 => {
                let (s, c) = libm::sincos(f.yaw_rad);
                let a = f.accel_enu_m_s2;
                let (a_fwd, a_right) = (a.x * s + a.y * c, a.x * c - a.y * s);
                let lift = crate::flight::GRAVITY_M_S2 + a.z;
                MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: ms,
                    roll: libm::atan2(a_right, lift) as f32,
                    pitch: -libm::atan2(a_fwd, lift) as f32,
                    yaw: f.yaw_rad as f32,
                    yawspeed: f.yaw_rate_rad_s as f32,
                    ..Default::default()
                })
            }
            32 => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: ms,
                x: ned[0] as f32,
                y: ned[1] as f32,
                z: ned[2] as f32,
                vx: v[0] as f32,
                vy: v[1] as f32,
                vz: v[2] as f32,
            }),
            33 => {
                let (lat, lon, alt) = self.geo.to_global_int([p.x, p.y, p.z]);
                let hdg = (wrap_pi(f.yaw_rad).to_degrees().rem_euclid(360.0) * 100.0).round()
                    as u16
                    % 36000;
                MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: ms,
                    lat,
                    lon,
                    alt,
                    relative_alt: ((p.z - home.z) * 1000.0).round() as i32,
                    vx: (v[0] * 100.0).round() as i16,
                    vy: (v[1] * 100.0).round() as i16,
                    vz: (v[2] * 100.0).round() as i16,
                    hdg,
                })
            }
            132 => MavMessage::DISTANCE_SENSOR(DISTANCE_SENSOR_DATA {
                time_boot_ms: ms,
                min_distance: 20,
                max_distance: 12_000,
                current_distance: (d.agl_m * 100.0).round().clamp(0.0, 12_000.0) as u16,
                mavtype: MavDistanceSensor::MAV_DISTANCE_SENSOR_LASER,
                id: 0,
                orientation: MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270,
                covariance: 0,
            }),
            136 => {
                let (lat, lon, _) = self.geo.to_global_int([p.x, p.y, ground]);
                MavMessage::TERRAIN_REPORT(TERRAIN_REPORT_DATA {
                    lat,
                    lon,
                    terrain_height: (self.geo.alt_m + ground) as f32,
                    current_height: d.agl_m as f32,
                    spacing: view.world.terrain.cell_m().round() as u16,
                    pending: 0,
                    loaded: 1,
                })
            }
            147 => {
                let mut voltages = [u16::MAX; 10];
                voltages[0] = millivolts;
                MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
                    current_consumed: ((1.0 - frac) * capacity).round() as i32,
                    energy_consumed: -1,
                    temperature: i16::MAX,
                    voltages,
                    current_battery: if self.armed { 1500 } else { 50 },
                    id: 0,
                    battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
                    mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
                    battery_remaining: percent,
                })
            }
            242 => {
                let (lat, lon, alt) = self.geo.to_global_int([home.x, home.y, home.z]);
                let h = enu_to_ned([home.x, home.y, home.z]);
                MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                    latitude: lat,
                    longitude: lon,
                    altitude: alt,
                    x: h[0] as f32,
                    y: h[1] as f32,
                    z: h[2] as f32,
                    q: [1.0, 0.0, 0.0, 0.0],
                    ..Default::default()
                })
            }
            245 => {
                let landed_state = if f.landed {
                    MavLandedState::MAV_LANDED_STATE_ON_GROUND
                } else if self.takeoff_z.is_some() {
                    MavLandedState::MAV_LANDED_STATE_TAKEOFF
                } else if self.mode == CopterMode::Land
                    || (self.mode == CopterMode::Rtl && self.rtl == RtlPhase::Land)
                {
                    MavLandedState::MAV_LANDED_STATE_LANDING
                } else {
                    MavLandedState::MAV_LANDED_STATE_IN_AIR
                };
                MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                    vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
                    landed_state,
                })
            }
            252 => MavMessage::NAMED_VALUE_INT(NAMED_VALUE_INT_DATA {
                time_boot_ms: ms,
                value: i32::from(d.has_seed),
                name: NAME_SEED.into(),
            }),
            MSG_AUTOPILOT_VERSION => MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
                capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_GRIPPER,
                uid: u64::from(self.sysid()),
                flight_sw_version: FLIGHT_SW_VERSION,
                ..Default::default()
            }),
            _ => return None,
        })
    }
}

fn camera_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_CAMERA,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// Where a drone braking now comes to rest under the position controller: its position plus
/// velocity over the loop gain (ArduPilot's "stopping point"), so a hold taken while moving
/// starts by asking for exactly the current velocity and slows down smoothly.
fn stopping_point(f: &crate::flight::FlightState) -> Vector3<f64> {
    let v = f.vel_enu_m_s;
    f.pos_enu_m + Vector3::new(v.x / POS_P_PER_S, v.y / POS_P_PER_S, v.z / POS_Z_P_PER_S)
}

/// Descent speed of a landing: slow near the ground.
fn land_speed(d: &Drone, land_speed: f64, speed_dn: f64) -> f64 {
    if d.agl_m > LAND_SLOW_BELOW_M {
        speed_dn
    } else {
        land_speed
    }
}

/// Earth-frame horizontal velocity to the drone's body frame (forward, right).
fn to_body(yaw_rad: f64, east: f64, north: f64) -> (f64, f64) {
    let (s, c) = libm::sincos(yaw_rad);
    (east * s + north * c, east * c - north * s)
}

/// Position controller toward `target` (ENU): P on the error, capped at the speed limits;
/// yaw toward `yaw` if given, else toward the direction of travel when far.
fn goto(
    d: &Drone,
    target: Vector3<f64>,
    yaw: Option<f64>,
    max_h: f64,
    max_up: f64,
    max_dn: f64,
    lim: &FlightLimits,
) -> Command {
    let f = &d.flight;
    let e = target - f.pos_enu_m;
    let mut vh = e.xy() * POS_P_PER_S;
    let cap = max_h.min(lim.max_forward_m_s);
    if vh.norm() > cap {
        vh *= cap / vh.norm();
    }
    let up = (e.z * POS_Z_P_PER_S).clamp(
        -max_dn.min(lim.max_climb_m_s),
        max_up.min(lim.max_climb_m_s),
    );
    let want_yaw = match yaw {
        Some(y) => Some(y),
        None if e.xy().norm() > 5.0 => Some(libm::atan2(e.x, e.y)),
        None => None,
    };
    let yaw_rate = want_yaw.map_or(0.0, |y| {
        (wrap_pi(y - f.yaw_rad) * YAW_P_PER_S)
            .clamp(-lim.max_yaw_rate_rad_s, lim.max_yaw_rate_rad_s)
    });
    let (forward, right) = to_body(f.yaw_rad, vh.x, vh.y);
    Command {
        forward_m_s: forward,
        right_m_s: right,
        climb_m_s: up,
        yaw_rate_rad_s: yaw_rate,
    }
}

/// The command for a GUIDED target, clamped to the flight limits.
fn guided_command(
    d: &Drone,
    g: Guided,
    max_h: f64,
    max_up: f64,
    max_dn: f64,
    lim: &FlightLimits,
) -> Command {
    let clamp_h = |forward: f64, right: f64| {
        let n = forward.hypot(right);
        let s = if n > lim.max_forward_m_s {
            lim.max_forward_m_s / n
        } else {
            1.0
        };
        (forward * s, right * s)
    };
    let yaw_lim = lim.max_yaw_rate_rad_s;
    match g {
        Guided::Velocity {
            forward,
            right,
            up,
            yaw_rate,
        } => {
            let (forward, right) = clamp_h(forward, right);
            Command {
                forward_m_s: forward,
                right_m_s: right,
                climb_m_s: up.clamp(-lim.max_climb_m_s, lim.max_climb_m_s),
                yaw_rate_rad_s: yaw_rate.clamp(-yaw_lim, yaw_lim),
            }
        }
        Guided::VelocityEnu { enu, yaw_rate } => {
            let (forward, right) = to_body(d.flight.yaw_rad, enu.x, enu.y);
            let (forward, right) = clamp_h(forward, right);
            Command {
                forward_m_s: forward,
                right_m_s: right,
                climb_m_s: enu.z.clamp(-lim.max_climb_m_s, lim.max_climb_m_s),
                yaw_rate_rad_s: yaw_rate.clamp(-yaw_lim, yaw_lim),
            }
        }
        Guided::Position { enu, yaw } => goto(d, enu, yaw, max_h, max_up, max_dn, lim),
    }
}
