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
//! | modes | STABILIZE 0 (boot), ALT_HOLD 2, AUTO 3, GUIDED 4, LOITER 5, RTL 6, LAND 9, POSHOLD 16, BRAKE 17 via SET_MODE or MAV_CMD_DO_SET_MODE; others FAILED; AUTO needs a mission (and a take-off next when armed on the ground) |
//! | arm / disarm | MAV_CMD_COMPONENT_ARM_DISARM; arming on the ground in the modes that allow it (STABILIZE, ALT_HOLD, GUIDED, LOITER, POSHOLD), refusals with ArduPilot's `Arm:` / `PreArm:` STATUSTEXT, 2989 forces; disarm in the air only with the force code 21196; auto-disarm after DISARM_DELAY on the ground, and on landing in LAND / RTL / AUTO |
//! | take-off | MAV_CMD_NAV_TAKEOFF p7 = altitude above ground: FAILED unless armed, landed and in GUIDED, LOITER or POSHOLD (ALT_HOLD with p3 = 1); climbs at WPNAV_SPEED_UP |
//! | local frame | LOCAL_POSITION_NED, HOME_POSITION x y z and LOCAL_NED targets from the EKF origin: where the vehicle powered up (the station), announced at boot and on request as GPS_GLOBAL_ORIGIN; DO_SET_HOME does not move it |
//! | setpoints | SET_POSITION_TARGET_LOCAL_NED in LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED, and SET_POSITION_TARGET_GLOBAL_INT; velocity (+ yaw rate) or position (+ yaw); ignored unless GUIDED and airborne; after GUID_TIMEOUT without a velocity one: brake and hold |
//! | go-to | MAV_CMD_DO_REPOSITION, MISSION_ITEM(_INT) current = 2 / 3, DO_CHANGE_SPEED, CONDITION_YAW, GET_HOME_POSITION, DO_SET_HOME |
//! | mission | upload / download / clear / set current ([`mission`](self::mission)), home as item 0; fence and rally lists empty (uploads UNSUPPORTED); AUTO flies take-off, waypoints, loiters, gripper, speed, yaw, RTL, land |
//! | seed | MAV_CMD_DO_GRIPPER p2 = 0 (release) drops the seed: ACCEPTED, or FAILED without one |
//! | streams | defaults below; MAV_CMD_SET_MESSAGE_INTERVAL, MAV_CMD_REQUEST_MESSAGE, REQUEST_DATA_STREAM |
//! | failsafes | the controller's heartbeats (the component that last sent a command, mode or setpoint: the agent's MAV_COMP_ID_ONBOARD_COMPUTER) lost for FS_GCS_TIMEOUT in the air: FS_GCS_ENABLE's action (RTL); BATT_LOW_MAH left: BATT_FS_LOW_ACT (RTL by default); depleted: forced landing (the world's) |
//! | parameters, time | PARAM_REQUEST_LIST / READ / SET over [`crate::vehicle::params`]; TIMESYNC |
//! | camera | component 100 sends each decision step's frame ([`reforest_bridge::image`]) |
//!
//! Rooms:
//! - this module — the [`Vehicle`] and what it reads ([`View`]) and emits ([`Outgoing`]);
//! - [`services`](self::services) — the protocol: commands, parameters, streams, setpoints,
//!   go-to;
//! - [`mission`](self::mission) — the mission protocol and AUTO;
//! - [`modes`](self::modes) — the flight modes and failsafes, a state machine stepped by
//!   [`Vehicle::control`];
//! - [`nav`](self::nav) — the position controller the modes fly with;
//! - [`telemetry`](self::telemetry) — HEARTBEAT and the streamed messages of a step;
//! - [`params`] — the parameter table.
//!
//! The autopilot's personality is chosen at power-up ([`Vehicle::new_as`]): ArduCopter, as
//! the table above, or PX4 ([`px4`](self::px4): PX4's HEARTBEAT, custom modes, OFFBOARD
//! rules, take-off, failsafes, auto-disarm and parameter names with bytewise INT32s). It
//! changes the mode numbers and rules, the command answers, the HEARTBEAT and the parameter
//! table; navigation, streams and the world view are shared.

// ArduPilot still serves SET_MODE, REQUEST_DATA_STREAM, MISSION_REQUEST and
// REQUEST_AUTOPILOT_CAPABILITIES, and MAVProxy and older GCSs still send them.
#![allow(deprecated)]

use mavlink::{MavHeader, MessageData};
use nalgebra::Vector3;
use reforest_bridge::dialect::{
    ATTITUDE_DATA, AUTOPILOT_VERSION_DATA, BATTERY_STATUS_DATA, CAMERA_INFORMATION_DATA,
    COMMAND_ACK_DATA, CameraCapFlags, DISTANCE_SENSOR_DATA, EKF_STATUS_REPORT_DATA,
    EXTENDED_SYS_STATE_DATA, EkfStatusFlags, GLOBAL_POSITION_INT_DATA, GPS_GLOBAL_ORIGIN_DATA,
    GPS_RAW_INT_DATA, GpsFixType, HEARTBEAT_DATA, HOME_POSITION_DATA, LOCAL_POSITION_NED_DATA,
    MISSION_ACK_DATA, MISSION_COUNT_DATA, MISSION_CURRENT_DATA, MISSION_ITEM_DATA,
    MISSION_ITEM_INT_DATA, MISSION_ITEM_REACHED_DATA, MISSION_REQUEST_DATA,
    MISSION_REQUEST_INT_DATA, MavAutopilot, MavBatteryFunction, MavBatteryType, MavCmd,
    MavDataStream, MavDistanceSensor, MavFrame, MavLandedState, MavMessage, MavMissionResult,
    MavModeFlag, MavParamType, MavProtocolCapability, MavResult, MavSensorOrientation, MavSeverity,
    MavState, MavSysStatusSensor, MavType, MavVtolState, NAMED_VALUE_INT_DATA, PARAM_VALUE_DATA,
    STATUSTEXT_DATA, SYS_STATUS_DATA, SYSTEM_TIME_DATA, TERRAIN_REPORT_DATA, TIMESYNC_DATA,
    VFR_HUD_DATA,
};
use reforest_bridge::geo::{GeoOrigin, body_to_enu, enu_to_body, enu_to_ned, wrap_pi, yaw_of_enu};
use reforest_bridge::image::{CAMERA_COMPONENT_ID, IMAGE_BYTES, IMAGE_PX, encode_image, quantize};
use reforest_bridge::telemetry::NAME_SEED;
use reforest_bridge::time::SimDuration;
use reforest_bridge::vocab::{PositionFrame, Target, parse_target};
use reforest_bridge::{Autopilot, CopterMode, SimTime};

use self::modes::RtlPhase;
use self::nav::{Guided, Speeds};
use self::params::Params;
use crate::world::World;
use crate::world::camera::Frame;
use crate::world::env::{Control, Drone, DroneStep, Terminal};
use crate::world::flight::{Command, FlightLimits, FlightState, Horizontal};

mod mission;
mod modes;
mod nav;
pub mod params;
mod px4;
mod services;
mod telemetry;

pub use telemetry::{TEXT_BATTERY_DEPLETED, TEXT_CRASHED, TEXT_SEED_RELEASED, TEXT_SERVICED};

/// Component id of the autopilot.
pub use reforest_bridge::AUTOPILOT_COMPONENT_ID;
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
/// ArduPilot's magic number that arms past the pre-arm and mode checks.
const FORCE_ARM: f32 = 2989.0;
/// ArduCopter 4.5.0, official release: what AUTOPILOT_VERSION reports.
const FLIGHT_SW_VERSION: u32 = (4 << 24) | (5 << 16) | 255;

/// Messages this vehicle can stream, with their default interval (None = off).
const STREAMS: &[(u32, Option<u64>)] = &[
    (SYS_STATUS_DATA::ID, Some(1_000_000)),
    (SYSTEM_TIME_DATA::ID, Some(1_000_000)),
    (ATTITUDE_DATA::ID, Some(250_000)),
    (LOCAL_POSITION_NED_DATA::ID, Some(250_000)),
    (GLOBAL_POSITION_INT_DATA::ID, Some(250_000)),
    (DISTANCE_SENSOR_DATA::ID, Some(250_000)),
    (TERRAIN_REPORT_DATA::ID, Some(1_000_000)),
    (BATTERY_STATUS_DATA::ID, Some(1_000_000)),
    (HOME_POSITION_DATA::ID, Some(2_000_000)),
    (EXTENDED_SYS_STATE_DATA::ID, Some(1_000_000)),
    (NAMED_VALUE_INT_DATA::ID, Some(1_000_000)), // "SEED"
    (GPS_RAW_INT_DATA::ID, Some(1_000_000)),
    (VFR_HUD_DATA::ID, Some(250_000)),
    (EKF_STATUS_REPORT_DATA::ID, Some(1_000_000)),
    // Sent once at boot (the EKF origin is set) and on request, as ArduCopter does.
    (GPS_GLOBAL_ORIGIN_DATA::ID, None),
    (MISSION_CURRENT_DATA::ID, Some(1_000_000)),
];
/// Message id of AUTOPILOT_VERSION (request only).
const MSG_AUTOPILOT_VERSION: u32 = AUTOPILOT_VERSION_DATA::ID;
/// Message id of HEARTBEAT (always 1 Hz).
const MSG_HEARTBEAT: u32 = HEARTBEAT_DATA::ID;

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
    /// Missions stored (uploads completed and clears).
    pub missions: u64,
    /// Mission uploads refused for an item AUTO cannot fly.
    pub mission_refused: u64,
    /// Fence and rally list messages answered (those lists are empty here).
    pub other_mission_lists: u64,
}

#[derive(Debug, Clone, Copy)]
struct Stream {
    id: u32,
    interval_us: Option<u64>,
    next_due: SimTime,
}

/// One simulated multicopter autopilot: ArduCopter or PX4.
#[derive(Debug, Clone)]
pub struct Vehicle {
    autopilot: Autopilot,
    params: Params,
    mode: CopterMode,
    armed: bool,
    takeoff_z: Option<f64>,
    guided: Option<(Guided, SimTime)>,
    hold: Option<(Vector3<f64>, f64)>,
    rtl: RtlPhase,
    /// DO_CHANGE_SPEED's horizontal, climb and descent speeds, m/s, until the next mode.
    speed_override: [Option<f64>; 3],
    /// CONDITION_YAW's heading, rad, until the next mode.
    yaw_target: Option<f64>,
    /// DO_SET_HOME's home, ENU; the station otherwise.
    home_override: Option<Vector3<f64>>,
    missions: mission::Missions,
    /// The component that commands the vehicle (system, component): the last one that sent
    /// a command, a mode change or a setpoint. The GCS failsafe watches its heartbeats.
    controller: Option<(u32, u8)>,
    last_controller_heartbeat: Option<SimTime>,
    gcs_failsafe: bool,
    battery_low: bool,
    /// PX4's battery warning reached: 0 none, 1 low, 2 critical, 3 emergency.
    battery_level: u8,
    /// PX4's offboard signal: when the last two valid setpoints arrived (last first).
    offboard_setpoints: [Option<SimTime>; 2],
    /// Airborne since it was armed (PX4's auto-disarm tells a landing from a preflight).
    took_off: bool,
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
    /// The ArduCopter of drone `index` (sysid `index + 1`), with WGS84 positions from `geo`
    /// and SYSTEM_TIME counted from `unix_epoch_us`.
    pub fn new(index: usize, geo: GeoOrigin, unix_epoch_us: u64) -> Vehicle {
        Vehicle::new_as(Autopilot::ArduPilot, index, geo, unix_epoch_us)
    }

    /// The vehicle of drone `index` as `autopilot` presents itself: ArduCopter (boots in
    /// STABILIZE) or PX4 (boots in Hold, AUTO.LOITER).
    pub fn new_as(
        autopilot: Autopilot,
        index: usize,
        geo: GeoOrigin,
        unix_epoch_us: u64,
    ) -> Vehicle {
        let sysid = u8::try_from(index + 1).unwrap_or(u8::MAX);
        let (params, mode) = match autopilot {
            Autopilot::ArduPilot => (Params::new(sysid), CopterMode::Stabilize),
            Autopilot::Px4 => (Params::of(params::PX4_DEFAULTS, sysid), CopterMode::Loiter),
        };
        Vehicle {
            autopilot,
            params,
            mode,
            armed: false,
            takeoff_z: None,
            guided: None,
            hold: None,
            rtl: RtlPhase::Climb,
            speed_override: [None; 3],
            yaw_target: None,
            home_override: None,
            missions: mission::Missions::default(),
            controller: None,
            last_controller_heartbeat: None,
            gcs_failsafe: false,
            battery_low: false,
            battery_level: 0,
            offboard_setpoints: [None; 2],
            took_off: false,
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
            // The EKF origin is announced once it is set: at power-up here.
            once: vec![GPS_GLOBAL_ORIGIN_DATA::ID],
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

    /// The autopilot it presents itself as.
    pub fn autopilot(&self) -> Autopilot {
        self.autopilot
    }

    /// The HEARTBEAT's `custom_mode`: the ArduCopter mode number, or PX4's main and sub mode.
    pub fn custom_mode(&self) -> u32 {
        match self.autopilot {
            Autopilot::ArduPilot => self.mode.number(),
            Autopilot::Px4 => self.px4_custom_mode(),
        }
    }

    /// The flight mode's name as the autopilot reports it: ArduCopter's (`GUIDED`) or PX4's
    /// (`Offboard`).
    pub fn mode_name(&self) -> &'static str {
        match self.autopilot {
            Autopilot::ArduPilot => self.mode.name(),
            Autopilot::Px4 => self.px4_mode_name(),
        }
    }

    /// The name of the flight mode `custom_mode` of `autopilot` (a HEARTBEAT's), as the
    /// autopilot names it: what [`Vehicle::mode_name`] says of a vehicle in that mode.
    pub fn mode_name_of(autopilot: Autopilot, custom_mode: u32) -> &'static str {
        match autopilot {
            Autopilot::ArduPilot => {
                CopterMode::settable(custom_mode).map_or("Unknown", CopterMode::name)
            }
            Autopilot::Px4 => px4::px4_mode_name_of(custom_mode),
        }
    }

    /// The internal flight behaviour (the ArduCopter mode a PX4 mode flies as).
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

    /// Home (RTL's destination, mission item 0), ENU: the station unless DO_SET_HOME moved it.
    pub fn home(&self, view: &View<'_>) -> Vector3<f64> {
        self.home_override.unwrap_or(view.world.station.pos_enu_m)
    }

    /// The EKF origin, ENU: LOCAL_POSITION_NED's zero, announced as GPS_GLOBAL_ORIGIN. Set
    /// where the vehicle powers up (the station) and never moved, as on a real vehicle
    /// (DO_SET_HOME moves home, not the origin).
    pub fn ekf_origin(&self, view: &View<'_>) -> Vector3<f64> {
        view.world.station.pos_enu_m
    }

    /// A point, ENU, in the local NED frame (from the EKF origin), as MAVLink carries it.
    pub(crate) fn to_local_ned(&self, enu: Vector3<f64>, view: &View<'_>) -> [f32; 3] {
        let d = enu - self.ekf_origin(view);
        enu_to_ned([d.x, d.y, d.z]).map(|v| v as f32)
    }

    /// The height, ENU, of altitude `alt_m` in a global `frame` over the point (east,
    /// north): above mean sea level, above home, or above the terrain there.
    pub(crate) fn altitude_in_frame(
        &self,
        frame: MavFrame,
        alt_m: f64,
        east_m: f64,
        north_m: f64,
        view: &View<'_>,
    ) -> f64 {
        match frame {
            MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT => alt_m - self.geo.alt_m,
            MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT => {
                view.world.terrain.height_at(east_m, north_m) + alt_m
            }
            // Relative-altitude frames, and any other: above home.
            _ => self.home(view).z + alt_m,
        }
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
        if let Some(m) = self.build(LOCAL_POSITION_NED_DATA::ID, now, view) {
            out.push(autopilot(m));
        }
    }

    /// Whether a message is for this vehicle (its autopilot or its camera): addressed to its
    /// sysid or to all.
    pub fn accepts(&self, msg: &MavMessage) -> bool {
        use mavlink::Message;
        let system_ok = match msg.target_system_id() {
            None | Some(0) => true,
            Some(s) => s == self.sysid(),
        };
        let component_ok = matches!(
            msg.target_component_id(),
            None | Some(0) | Some(AUTOPILOT_COMPONENT_ID) | Some(CAMERA_COMPONENT_ID)
        );
        system_ok && component_ok
    }
}
