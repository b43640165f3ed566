//! Table tests of the agent core's state machine (`reforest_agent::core::AgentCore`), in the
//! style of PX4's table-driven tests: each row is a starting situation, an event, and what the
//! core must then be and have sent; one loop runs every row and reports every failing one.
//!
//! Everything the core hears is a real MAVLink message with the header the vehicle would send
//! it with (system [`SYS`], the autopilot's component 1, the camera's component 100), fed
//! through `on_message`, and driven the way `src/inprocess.rs` and `runtime::run` drive it:
//! per telemetry frame `observe`, then the policy's action (when a decision is due), then
//! `step`. Times are `time_boot_ms` values in the messages; no clock is read anywhere. Link
//! loss is the runtime's call to `link_lost` after `runtime::LINK_LOST_AFTER` without a
//! message: the core itself keeps no timer.
//!
//! What the core sends is decoded strictly into [`Sent`] (the command, its target, the fields
//! that carry the meaning); anything else decodes as [`Sent::Other`] and fails the row. The
//! companion heartbeat the core sends once every ten frames is checked by its own test and
//! left out of the rows.

// MAVLink marks BODY_NED deprecated, but it is the frame the core sends and ArduPilot and PX4
// read (see `reforest_bridge::vocab`).
#![allow(deprecated)]

use reforest_agent::core::{AgentConfig, AgentCore, AgentStats, Phase};
use reforest_agent::observation::NotReady;
use reforest_agent::policy::PolicyAction;
use reforest_bridge::Autopilot;
use reforest_bridge::dialect::{
    ATTITUDE_DATA, BATTERY_STATUS_DATA, COMMAND_ACK_DATA, DISTANCE_SENSOR_DATA,
    EXTENDED_SYS_STATE_DATA, GPS_GLOBAL_ORIGIN_DATA, HEARTBEAT_DATA, HOME_POSITION_DATA,
    LOCAL_POSITION_NED_DATA, MavAutopilot, MavCmd, MavFrame, MavLandedState, MavMessage,
    MavModeFlag, MavResult, MavState, MavType, MavVtolState, NAMED_VALUE_INT_DATA, SYS_STATUS_DATA,
    TERRAIN_REPORT_DATA,
};
use reforest_bridge::geo::GeoOrigin;
use reforest_bridge::image::{CAMERA_COMPONENT_ID, IMAGE_BYTES, encode_image};
use reforest_bridge::mavlink::MavHeader;
use reforest_bridge::medium::RadioPayload;
use reforest_bridge::vocab::{CommandScale, VELOCITY_YAW_RATE_MASK};

/// The vehicle's system id (not 1, so that a hard-wired 1 anywhere shows).
const SYS: u8 = 3;
/// Another vehicle of the swarm.
const OTHER_SYS: u8 = 4;
/// The autopilot's component.
const AUTOPILOT: u8 = 1;
/// A gimbal on the vehicle's system (MAV_COMP_ID_GIMBAL).
const GIMBAL: u8 = 154;

// ArduCopter's custom modes, as its HEARTBEAT reports them.
const STABILIZE: u32 = 0;
const GUIDED: u32 = 4;
const LOITER: u32 = 5;
const RTL: u32 = 6;
/// PX4: main mode POSCTL (3) and OFFBOARD (6) in bits 16..24 of custom_mode.
const PX4_POSCTL: u32 = 3 << 16;
const PX4_OFFBOARD: u32 = 6 << 16;

use MavLandedState::{
    MAV_LANDED_STATE_IN_AIR as IN_AIR, MAV_LANDED_STATE_LANDING as LANDING,
    MAV_LANDED_STATE_ON_GROUND as ON_GROUND, MAV_LANDED_STATE_TAKEOFF as TAKEOFF_STATE,
};
use MavResult::{MAV_RESULT_ACCEPTED as ACCEPTED, MAV_RESULT_FAILED as FAILED};

/// The vehicle's position in every frame, m, local NED (ENU: 20, 10, 30).
const POS_NED: [f32; 3] = [10.0, 20.0, -30.0];

// ---------------------------------------------------------------------------------------
// What the vehicle says.

/// One thing that happens to the core.
#[derive(Debug, Clone)]
enum In {
    /// A message from (system, component).
    Msg(u8, u8, Box<MavMessage>),
    /// A telemetry frame: LOCAL_POSITION_NED at this `time_boot_ms`, then the driver's turn:
    /// `observe`, the action below if a decision is due, `step`.
    Frame(u32, PolicyAction),
    /// `step` once more for the frame already answered, offering this action.
    StepAgain(PolicyAction),
    /// The runtime's watchdog: no message for `LINK_LOST_AFTER`.
    LinkLost,
}

/// A message from `system`'s `component`.
fn from(system: u8, component: u8, msg: MavMessage) -> In {
    In::Msg(system, component, Box::new(msg))
}

/// A message from the vehicle's autopilot.
fn ap(msg: MavMessage) -> In {
    from(SYS, AUTOPILOT, msg)
}

/// An ArduCopter HEARTBEAT: QUADROTOR, ARDUPILOTMEGA, custom mode, armed flag.
fn heartbeat(mode: u32, armed: bool) -> In {
    ap(heartbeat_msg(
        mode,
        armed,
        MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
    ))
}

fn heartbeat_msg(mode: u32, armed: bool, autopilot: MavAutopilot) -> MavMessage {
    let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
    if mode == GUIDED || mode == RTL {
        base |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
    }
    if armed {
        base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: mode,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot,
        base_mode: base,
        system_status: if armed {
            MavState::MAV_STATE_ACTIVE
        } else {
            MavState::MAV_STATE_STANDBY
        },
        mavlink_version: 3,
    })
}

/// A PX4 HEARTBEAT.
fn px4_heartbeat(mode: u32, armed: bool) -> In {
    ap(heartbeat_msg(mode, armed, MavAutopilot::MAV_AUTOPILOT_PX4))
}

/// A gimbal's HEARTBEAT on the vehicle's system: never armed, no flight mode.
fn gimbal_heartbeat() -> In {
    from(
        SYS,
        GIMBAL,
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GIMBAL,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }),
    )
}

fn landed(state: MavLandedState) -> In {
    ap(MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
        vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
        landed_state: state,
    }))
}

fn ack_msg(command: MavCmd, result: MavResult) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA { command, result })
}

fn ack(command: MavCmd, result: MavResult) -> In {
    ap(ack_msg(command, result))
}

/// The vehicle answers each of the seven SET_MESSAGE_INTERVAL requests.
fn stream_acks(result: MavResult) -> Vec<In> {
    (0..7)
        .map(|_| ack(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, result))
        .collect()
}

fn battery(percent: i8) -> In {
    ap(MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
        battery_remaining: percent,
        ..Default::default()
    }))
}

/// SYS_STATUS with a battery percentage (ArduPilot sends it by default; the core does not
/// read it).
fn sys_status(percent: i8) -> In {
    ap(MavMessage::SYS_STATUS(SYS_STATUS_DATA {
        battery_remaining: percent,
        voltage_battery: 16_000,
        ..Default::default()
    }))
}

fn seed(on_board: bool) -> In {
    ap(MavMessage::NAMED_VALUE_INT(NAMED_VALUE_INT_DATA {
        time_boot_ms: 0,
        value: i32::from(on_board),
        name: "SEED".into(),
    }))
}

fn terrain(agl_m: f32) -> In {
    ap(MavMessage::TERRAIN_REPORT(TERRAIN_REPORT_DATA {
        current_height: agl_m,
        terrain_height: 400.0,
        loaded: 1,
        ..Default::default()
    }))
}

fn distance_sensor(cm: u16) -> In {
    ap(MavMessage::DISTANCE_SENSOR(DISTANCE_SENSOR_DATA {
        current_distance: cm,
        max_distance: 12_000,
        min_distance: 20,
        ..Default::default()
    }))
}

fn attitude(yaw_rad: f32) -> In {
    ap(MavMessage::ATTITUDE(ATTITUDE_DATA {
        yaw: yaw_rad,
        ..Default::default()
    }))
}

/// GPS_GLOBAL_ORIGIN: the EKF origin at the area's centre (the agent's default), so local
/// positions are area positions.
fn origin() -> In {
    let (lat, lon, alt) = GeoOrigin::default().to_global_int([0.0, 0.0, 0.0]);
    ap(MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
        latitude: lat,
        longitude: lon,
        altitude: alt,
    }))
}

fn home() -> In {
    ap(MavMessage::HOME_POSITION(HOME_POSITION_DATA {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        q: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    }))
}

/// One camera frame from the camera component (handshake and data packets).
fn camera() -> Vec<In> {
    encode_image(&[128u8; IMAGE_BYTES])
        .into_iter()
        .map(|m| from(SYS, CAMERA_COMPONENT_ID, m))
        .collect()
}

/// Which sensor streams the vehicle sends.
#[derive(Debug, Clone, Copy)]
struct Sensors {
    /// NAMED_VALUE_INT SEED (the simulator's extension), and its value.
    seed: Option<bool>,
    terrain: bool,
    battery_status: bool,
    /// GPS_GLOBAL_ORIGIN heard (announced at power-up: an agent started later misses it).
    origin: bool,
}

/// Everything but the EKF origin.
const NO_ORIGIN: Sensors = Sensors {
    origin: false,
    ..ALL_SENSORS
};

const ALL_SENSORS: Sensors = Sensors {
    seed: Some(true),
    terrain: true,
    battery_status: true,
    origin: true,
};

/// The streams that make an observation: heading, home, origin, height, battery, seed,
/// camera.
fn sensors(s: Sensors) -> Vec<In> {
    let mut v = vec![attitude(0.5), home()];
    if s.origin {
        v.push(origin());
    }
    if s.terrain {
        v.push(terrain(20.0));
    }
    if s.battery_status {
        v.push(battery(80));
    }
    if let Some(on_board) = s.seed {
        v.push(seed(on_board));
    }
    v.extend(camera());
    v
}

fn frame(ms: u32) -> In {
    In::Frame(ms, HOVER)
}

fn act(ms: u32, action: PolicyAction) -> In {
    In::Frame(ms, action)
}

// The policy's actions.
const HOVER: PolicyAction = PolicyAction {
    continuous: [0.0; 3],
    drop_seed: false,
    save_location: false,
};
/// Half speed forward, full yaw left, half climb.
const CRUISE: PolicyAction = PolicyAction {
    continuous: [0.5, -1.0, 0.5],
    drop_seed: false,
    save_location: false,
};
const DROP: PolicyAction = PolicyAction {
    drop_seed: true,
    ..CRUISE
};
const SAVE: PolicyAction = PolicyAction {
    save_location: true,
    ..CRUISE
};
const NOT_A_NUMBER: PolicyAction = PolicyAction {
    continuous: [f32::NAN, 1.0, f32::INFINITY],
    drop_seed: false,
    save_location: false,
};

// ---------------------------------------------------------------------------------------
// Starting situations, each the messages a vehicle sends on the way there.

/// Powered up at the station: STABILIZE, disarmed, on the ground, with its sensor streams
/// at their default rates; no frame answered yet.
fn booted_with(s: Sensors) -> Vec<In> {
    let mut v = vec![
        heartbeat(STABILIZE, false),
        sys_status(80),
        landed(ON_GROUND),
    ];
    v.extend(sensors(s));
    v
}

fn booted() -> Vec<In> {
    booted_with(ALL_SENSORS)
}

/// Frame 1000 answered: the streams and GUIDED asked for.
fn asked_streams_with(s: Sensors) -> Vec<In> {
    [booted_with(s), vec![frame(1000)]].concat()
}

fn asked_streams() -> Vec<In> {
    asked_streams_with(ALL_SENSORS)
}

/// Every stream request accepted.
fn streams_acked_with(s: Sensors) -> Vec<In> {
    [asked_streams_with(s), stream_acks(ACCEPTED)].concat()
}

/// GUIDED accepted and reported; still disarmed.
fn guided_with(s: Sensors) -> Vec<In> {
    [
        streams_acked_with(s),
        vec![
            ack(MavCmd::MAV_CMD_DO_SET_MODE, ACCEPTED),
            heartbeat(GUIDED, false),
        ],
    ]
    .concat()
}

fn guided() -> Vec<In> {
    guided_with(ALL_SENSORS)
}

/// Frame 2000 asked to arm; the arm is accepted and reported.
fn armed_with(s: Sensors) -> Vec<In> {
    [
        guided_with(s),
        vec![
            frame(2000),
            ack(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ACCEPTED),
            heartbeat(GUIDED, true),
        ],
    ]
    .concat()
}

fn armed() -> Vec<In> {
    armed_with(ALL_SENSORS)
}

/// Frame 3000 asked to take off; accepted; climbing at frame 3100.
fn taking_off_with(s: Sensors) -> Vec<In> {
    [
        armed_with(s),
        vec![
            frame(3000),
            ack(MavCmd::MAV_CMD_NAV_TAKEOFF, ACCEPTED),
            landed(TAKEOFF_STATE),
            frame(3100),
        ],
    ]
    .concat()
}

fn taking_off() -> Vec<In> {
    taking_off_with(ALL_SENSORS)
}

/// In the air at frame 3200: flying, no decision taken yet (the next frame's is due).
fn flying_with(s: Sensors) -> Vec<In> {
    [taking_off_with(s), vec![landed(IN_AIR), frame(3200)]].concat()
}

fn flying() -> Vec<In> {
    flying_with(ALL_SENSORS)
}

/// Flying, frame 3300 decided (cruise).
fn decided() -> Vec<In> {
    [flying(), vec![act(3300, CRUISE)]].concat()
}

/// Low battery: the vehicle's failsafe RTLs (frame 3400 in the air, 3500 landing).
fn returning() -> Vec<In> {
    [
        decided(),
        vec![
            heartbeat(RTL, true),
            frame(3400),
            landed(LANDING),
            frame(3500),
        ],
    ]
    .concat()
}

/// Landed at the station, disarmed by the RTL, serviced (battery full, a seed loaded): frame
/// 3600 answered with GUIDED.
fn landed_at_station() -> Vec<In> {
    [
        returning(),
        vec![
            landed(ON_GROUND),
            heartbeat(RTL, false),
            battery(100),
            seed(true),
            frame(3600),
        ],
    ]
    .concat()
}

/// Serviced and back in GUIDED.
fn serviced_guided() -> Vec<In> {
    [
        landed_at_station(),
        vec![
            ack(MavCmd::MAV_CMD_DO_SET_MODE, ACCEPTED),
            heartbeat(GUIDED, false),
        ],
    ]
    .concat()
}

/// Serviced, armed at frame 4600.
fn serviced_armed() -> Vec<In> {
    [
        serviced_guided(),
        vec![
            frame(4600),
            ack(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ACCEPTED),
            heartbeat(GUIDED, true),
        ],
    ]
    .concat()
}

/// Serviced, taking off again at frame 5600, climbing at 5700.
fn retaking_off() -> Vec<In> {
    [
        serviced_armed(),
        vec![
            frame(5600),
            ack(MavCmd::MAV_CMD_NAV_TAKEOFF, ACCEPTED),
            landed(TAKEOFF_STATE),
            frame(5700),
        ],
    ]
    .concat()
}

/// Flying, then the vehicle went silent.
fn silent() -> Vec<In> {
    [decided(), vec![In::LinkLost]].concat()
}

/// Silent, then it talks again, still flying in GUIDED and armed: frame 9000 asked for the
/// streams, which are accepted.
fn back_in_the_air() -> Vec<In> {
    [
        silent(),
        vec![heartbeat(GUIDED, true), landed(IN_AIR), frame(9000)],
        stream_acks(ACCEPTED),
        // The answer to the agent's REQUEST_MESSAGE: the origin was forgotten with the rest.
        vec![origin()],
    ]
    .concat()
}

/// A PX4 vehicle powered up in POSCTL.
fn px4_booted() -> Vec<In> {
    let mut v = vec![px4_heartbeat(PX4_POSCTL, false), landed(ON_GROUND)];
    v.extend(sensors(ALL_SENSORS));
    v
}

/// A PX4 vehicle in OFFBOARD, armed on the ground, streams acked, frame 1000 answered.
fn px4_armed_on_the_ground() -> Vec<In> {
    [
        px4_booted(),
        vec![frame(1000)],
        stream_acks(ACCEPTED),
        vec![px4_heartbeat(PX4_OFFBOARD, true)],
    ]
    .concat()
}

// ---------------------------------------------------------------------------------------
// What the core sends.

/// A message the core sent to the vehicle, decoded and checked.
#[derive(Debug, Clone, PartialEq)]
enum Sent {
    /// The companion's HEARTBEAT (ONBOARD_CONTROLLER, autopilot INVALID).
    Heartbeat,
    /// SET_MESSAGE_INTERVAL: message id, interval us.
    Interval(u32, f32),
    /// DO_SET_MODE with the custom-mode flag: param2 (ArduPilot's mode, PX4's main mode),
    /// param3 (PX4's sub mode).
    SetMode(u32, u32),
    /// COMPONENT_ARM_DISARM param1 = 1.
    Arm,
    /// NAV_TAKEOFF to param7 m.
    Takeoff(f32),
    /// DO_GRIPPER gripper 1, GRIPPER_ACTION_RELEASE.
    GripperRelease,
    /// REQUEST_MESSAGE of this message id.
    RequestMessage(u32),
    /// SET_POSITION_TARGET_LOCAL_NED, BODY_NED, velocity + yaw rate: the frame it answers,
    /// forward m/s, yaw rate rad/s, down m/s.
    Setpoint(u32, f32, f32, f32),
    /// Anything else (a wrong target, frame, mask or parameter): fails every row.
    Other(String),
}

impl Sent {
    fn of(m: &MavMessage) -> Sent {
        match m {
            MavMessage::HEARTBEAT(h)
                if h.mavtype == MavType::MAV_TYPE_ONBOARD_CONTROLLER
                    && h.autopilot == MavAutopilot::MAV_AUTOPILOT_INVALID
                    && !h
                        .base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED) =>
            {
                Sent::Heartbeat
            }
            MavMessage::COMMAND_LONG(c) if c.target_system == SYS && c.target_component == 1 => {
                let unused = |p: &[f32]| p.iter().all(|v| *v == 0.0);
                match c.command {
                    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
                        if c.param1.fract() == 0.0
                            && unused(&[c.param3, c.param4, c.param5, c.param6, c.param7]) =>
                    {
                        Sent::Interval(c.param1 as u32, c.param2)
                    }
                    MavCmd::MAV_CMD_DO_SET_MODE
                        if c.param1
                            == MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32
                            && unused(&[c.param4, c.param5, c.param6, c.param7]) =>
                    {
                        Sent::SetMode(c.param2 as u32, c.param3 as u32)
                    }
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM
                        if c.param1 == 1.0
                            && unused(&[c.param2, c.param3, c.param4, c.param5, c.param6])
                            && c.param7 == 0.0 =>
                    {
                        Sent::Arm
                    }
                    MavCmd::MAV_CMD_NAV_TAKEOFF
                        if unused(&[c.param1, c.param2, c.param3, c.param5, c.param6]) =>
                    {
                        Sent::Takeoff(c.param7)
                    }
                    MavCmd::MAV_CMD_REQUEST_MESSAGE
                        if unused(&[c.param2, c.param3, c.param4, c.param5, c.param6])
                            && c.param7 == 0.0 =>
                    {
                        Sent::RequestMessage(c.param1 as u32)
                    }
                    MavCmd::MAV_CMD_DO_GRIPPER
                        if c.param1 == 1.0
                            && unused(&[c.param2, c.param3, c.param4, c.param5, c.param6]) =>
                    {
                        Sent::GripperRelease
                    }
                    _ => Sent::Other(format!("{c:?}")),
                }
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(s)
                if s.target_system == SYS
                    && s.target_component == 1
                    && s.coordinate_frame == MavFrame::MAV_FRAME_BODY_NED
                    && s.type_mask.bits() == VELOCITY_YAW_RATE_MASK
                    && s.vy == 0.0 =>
            {
                Sent::Setpoint(s.time_boot_ms, s.vx, s.yaw_rate, s.vz)
            }
            other => Sent::Other(format!("{other:?}")),
        }
    }
}

/// The seven streams the core asks for on bring-up: the decision streams at 10 Hz, then
/// HOME_POSITION at 1 Hz.
fn streams() -> Vec<Sent> {
    let mut v: Vec<Sent> = [
        30,  // ATTITUDE
        32,  // LOCAL_POSITION_NED
        136, // TERRAIN_REPORT
        147, // BATTERY_STATUS
        245, // EXTENDED_SYS_STATE
        252, // NAMED_VALUE_INT
    ]
    .into_iter()
    .map(|id| Sent::Interval(id, 100_000.0))
    .collect();
    v.push(Sent::Interval(242, 1_000_000.0));
    v
}

/// The lockstep answer with no decision: zero velocity, stamped `ms`.
fn still(ms: u32) -> Sent {
    Sent::Setpoint(ms, 0.0, 0.0, 0.0)
}

/// PX4's take-off in OFFBOARD: straight up at the agent's climb rate (NED down negative).
fn climb(ms: u32) -> Sent {
    Sent::Setpoint(ms, 0.0, 0.0, -reforest_agent::core::PX4_TAKEOFF_CLIMB_M_S)
}

/// [`CRUISE`] at the paper's scale: 5 m/s forward, full yaw rate left, 2.5 m/s up.
fn cruise(ms: u32) -> Sent {
    Sent::Setpoint(ms, 5.0, -CommandScale::PAPER.max_yaw_rate_rad_s, -2.5)
}

fn with(mut a: Vec<Sent>, b: impl IntoIterator<Item = Sent>) -> Vec<Sent> {
    a.extend(b);
    a
}

/// What `observe` said at a frame.
#[derive(Debug, Clone, PartialEq)]
enum Obs {
    /// `None`: no decision due.
    Nothing,
    /// A decision is due but telemetry is missing.
    NotReady(NotReady),
    /// A decision is due.
    Ready,
}

// ---------------------------------------------------------------------------------------
// The runner.

/// The core and what it did.
struct Harness {
    core: AgentCore,
    sent: Vec<Sent>,
    radio: Vec<RadioPayload>,
    observed: Vec<Obs>,
}

impl Harness {
    fn new(cfg: AgentConfig) -> Self {
        Harness {
            core: AgentCore::new(cfg),
            sent: Vec::new(),
            radio: Vec::new(),
            observed: Vec::new(),
        }
    }

    fn run(&mut self, inputs: &[In]) {
        for i in inputs {
            self.apply(i);
        }
    }

    fn apply(&mut self, input: &In) {
        let (mut out, mut radio) = (Vec::new(), Vec::new());
        match input {
            In::Msg(system, component, msg) => {
                let header = MavHeader {
                    system_id: u32::from(*system),
                    component_id: *component,
                    sequence: 0,
                };
                self.core.on_message(&header, msg);
            }
            In::Frame(ms, action) => {
                let pos = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    time_boot_ms: *ms,
                    x: POS_NED[0],
                    y: POS_NED[1],
                    z: POS_NED[2],
                    ..Default::default()
                });
                let header = MavHeader {
                    system_id: u32::from(SYS),
                    component_id: AUTOPILOT,
                    sequence: 0,
                };
                assert!(
                    self.core.on_message(&header, &pos),
                    "a LOCAL_POSITION_NED from the vehicle is a frame"
                );
                let obs = match self.core.observe() {
                    None => Obs::Nothing,
                    Some(Err(e)) => Obs::NotReady(e),
                    Some(Ok(_)) => Obs::Ready,
                };
                let decide = obs == Obs::Ready;
                self.observed.push(obs);
                self.core
                    .step(decide.then_some(action), &mut out, &mut radio);
            }
            In::StepAgain(action) => self.core.step(Some(action), &mut out, &mut radio),
            In::LinkLost => self.core.link_lost(),
        }
        self.sent.extend(out.iter().map(Sent::of));
        self.radio.extend(radio);
    }

    fn clear(&mut self) {
        self.sent.clear();
        self.radio.clear();
        self.observed.clear();
    }
}

/// What changed in the counters over the event.
fn delta(before: &AgentStats, after: &AgentStats) -> AgentStats {
    AgentStats {
        frames: after.frames - before.frames,
        decisions: after.decisions - before.decisions,
        drops: after.drops - before.drops,
        drops_refused: after.drops_refused - before.drops_refused,
        takeoffs: after.takeoffs - before.takeoffs,
        non_finite_actions: after.non_finite_actions - before.non_finite_actions,
        link_losses: after.link_losses - before.link_losses,
        radio_heard: after.radio_heard - before.radio_heard,
        radio_sent: after.radio_sent - before.radio_sent,
    }
}

/// `n` frames and nothing else.
fn frames(n: u64) -> AgentStats {
    AgentStats {
        frames: n,
        ..AgentStats::default()
    }
}

/// One row of the table.
struct Row {
    name: &'static str,
    autopilot: Autopilot,
    /// The starting situation.
    given: Vec<In>,
    /// The event.
    event: Vec<In>,
    /// The phase after the event (every row names it).
    phase: Option<Phase>,
    /// Everything sent to the vehicle during the event, in order (companion heartbeats
    /// left out).
    sent: Vec<Sent>,
    /// What `observe` said at each frame of the event.
    observed: Vec<Obs>,
    /// The counters' change over the event.
    stats: AgentStats,
    /// What went on the radio during the event.
    radio: Vec<RadioPayload>,
}

impl Row {
    fn new(name: &'static str, given: Vec<In>, event: Vec<In>) -> Row {
        Row {
            name,
            autopilot: Autopilot::ArduPilot,
            given,
            event,
            phase: None,
            sent: Vec::new(),
            observed: Vec::new(),
            stats: AgentStats::default(),
            radio: Vec::new(),
        }
    }
    fn phase(mut self, p: Phase) -> Row {
        self.phase = Some(p);
        self
    }
    fn sent(mut self, s: Vec<Sent>) -> Row {
        self.sent = s;
        self
    }
    fn observed(mut self, o: Vec<Obs>) -> Row {
        self.observed = o;
        self
    }
    fn stats(mut self, s: AgentStats) -> Row {
        self.stats = s;
        self
    }
    fn radio(mut self, r: Vec<RadioPayload>) -> Row {
        self.radio = r;
        self
    }
    fn px4(mut self) -> Row {
        self.autopilot = Autopilot::Px4;
        self
    }

    /// Runs the row: `None` when it holds, else what differs.
    fn check(&self) -> Option<String> {
        let mut cfg = AgentConfig::new(SYS);
        cfg.autopilot = self.autopilot;
        let mut h = Harness::new(cfg);
        h.run(&self.given);
        h.clear();
        let before = h.core.stats;
        h.run(&self.event);
        let stats = delta(&before, &h.core.stats);
        let sent: Vec<Sent> = h
            .sent
            .iter()
            .filter(|s| **s != Sent::Heartbeat)
            .cloned()
            .collect();
        let mut diffs = Vec::new();
        let phase = self.phase.expect("every row names the phase it expects");
        if h.core.phase() != phase {
            diffs.push(format!(
                "phase: expected {phase:?}, got {:?}",
                h.core.phase()
            ));
        }
        if sent != self.sent {
            diffs.push(format!(
                "sent:\n      expected {:?}\n      got      {sent:?}",
                self.sent
            ));
        }
        if h.observed != self.observed {
            diffs.push(format!(
                "observe: expected {:?}, got {:?}",
                self.observed, h.observed
            ));
        }
        if stats != self.stats {
            diffs.push(format!(
                "counters' change: expected {:?}\n      got {stats:?}",
                self.stats
            ));
        }
        if h.radio != self.radio {
            diffs.push(format!(
                "radio: expected {:?}, got {:?}",
                self.radio, h.radio
            ));
        }
        (!diffs.is_empty()).then(|| format!("{}:\n    {}", self.name, diffs.join("\n    ")))
    }
}

/// Runs every row; fails listing each row that does not hold.
fn run_table(rows: &[Row]) {
    let mut names = std::collections::BTreeSet::new();
    for r in rows {
        assert!(names.insert(r.name), "two rows named {:?}", r.name);
    }
    let failures: Vec<String> = rows.iter().filter_map(Row::check).collect();
    assert!(
        failures.is_empty(),
        "{} of {} rows failed:\n\n{}",
        failures.len(),
        rows.len(),
        failures.join("\n\n")
    );
}

// ---------------------------------------------------------------------------------------
// The table.

fn rows() -> Vec<Row> {
    use Phase::{BringUp, Connecting, Flying};
    vec![
        // Bring-up from boot.
        Row::new(
            "boot: before any heartbeat, a frame gets the zero setpoint only",
            vec![],
            vec![frame(100)],
        )
        .phase(Connecting)
        .sent(vec![still(100)])
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "another vehicle's heartbeat does not start the bring-up",
            vec![from(
                OTHER_SYS,
                AUTOPILOT,
                heartbeat_msg(STABILIZE, false, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA),
            )],
            vec![frame(100)],
        )
        .phase(Connecting)
        .sent(vec![still(100)])
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "first heartbeat (STABILIZE, disarmed, landed): streams, then GUIDED; no arm",
            booted(),
            vec![frame(1000)],
        )
        .phase(BringUp)
        .sent(with(streams(), [Sent::SetMode(GUIDED, 0), still(1000)]))
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "started after the vehicle announced its EKF origin: it is asked for with the streams",
            booted_with(NO_ORIGIN),
            vec![frame(1000)],
        )
        .phase(BringUp)
        .sent(with(
            streams(),
            [
                Sent::RequestMessage(49),
                Sent::SetMode(GUIDED, 0),
                still(1000),
            ],
        ))
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "airborne in GUIDED without the EKF origin: not flying yet, asked again each second",
            [taking_off_with(NO_ORIGIN), vec![landed(IN_AIR)]].concat(),
            vec![frame(3200), frame(4200)],
        )
        .phase(BringUp)
        .sent(vec![still(3200), Sent::RequestMessage(49), still(4200)])
        .observed(vec![Obs::Nothing, Obs::Nothing])
        .stats(frames(2)),
        Row::new(
            "the origin arrives: flying, the next frame decides",
            [taking_off_with(NO_ORIGIN), vec![landed(IN_AIR), origin()]].concat(),
            vec![frame(3200), act(3300, CRUISE)],
        )
        .phase(Flying)
        .sent(vec![still(3200), cruise(3300)])
        .observed(vec![Obs::Nothing, Obs::Ready])
        .stats(AgentStats {
            decisions: 1,
            ..frames(2)
        }),
        Row::new(
            "nothing acknowledged: nothing asked again within the retry second",
            asked_streams(),
            vec![frame(1100), frame(1999)],
        )
        .phase(BringUp)
        .sent(vec![still(1100), still(1999)])
        .observed(vec![Obs::Nothing, Obs::Nothing])
        .stats(frames(2)),
        Row::new(
            "nothing acknowledged after a second: streams and GUIDED asked again",
            asked_streams(),
            vec![frame(2000)],
        )
        .phase(BringUp)
        .sent(with(streams(), [Sent::SetMode(GUIDED, 0), still(2000)]))
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "GUIDED acknowledged, the heartbeat still STABILIZE: GUIDED again, no arm",
            [
                streams_acked_with(ALL_SENSORS),
                vec![ack(MavCmd::MAV_CMD_DO_SET_MODE, ACCEPTED)],
            ]
            .concat(),
            vec![frame(2000)],
        )
        .phase(BringUp)
        .sent(vec![Sent::SetMode(GUIDED, 0), still(2000)])
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "GUIDED reported, disarmed on the ground: arm, nothing else",
            guided(),
            vec![frame(2000)],
        )
        .phase(BringUp)
        .sent(vec![Sent::Arm, still(2000)])
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "someone else's LOITER on the ground before arming: GUIDED again, no arm",
            [guided(), vec![heartbeat(LOITER, false)]].concat(),
            vec![frame(2000)],
        )
        .phase(BringUp)
        .sent(vec![Sent::SetMode(GUIDED, 0), still(2000)])
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "arm acknowledged, the heartbeat not yet armed: no take-off, arm again",
            [
                guided(),
                vec![
                    frame(2000),
                    ack(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ACCEPTED),
                ],
            ]
            .concat(),
            vec![frame(2100), frame(3000)],
        )
        .phase(BringUp)
        .sent(vec![still(2100), Sent::Arm, still(3000)])
        .observed(vec![Obs::Nothing, Obs::Nothing])
        .stats(frames(2)),
        Row::new(
            "armed in GUIDED on the ground: take off to 20 m",
            armed(),
            vec![frame(3000)],
        )
        .phase(BringUp)
        .sent(vec![Sent::Takeoff(20.0), still(3000)])
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "take-off accepted: counted",
            [armed(), vec![frame(3000)]].concat(),
            vec![ack(MavCmd::MAV_CMD_NAV_TAKEOFF, ACCEPTED)],
        )
        .phase(BringUp)
        .stats(AgentStats {
            takeoffs: 1,
            ..frames(0)
        }),
        Row::new(
            "take-off refused: not counted, asked again after the retry second",
            [armed(), vec![frame(3000)]].concat(),
            vec![
                ack(MavCmd::MAV_CMD_NAV_TAKEOFF, FAILED),
                frame(3500),
                frame(4000),
            ],
        )
        .phase(BringUp)
        .sent(vec![still(3500), Sent::Takeoff(20.0), still(4000)])
        .observed(vec![Obs::Nothing, Obs::Nothing])
        .stats(frames(2)),
        Row::new(
            "climbing (TAKEOFF): no decision, no command, even after the retry second",
            taking_off(),
            vec![act(3200, DROP), act(4200, DROP)],
        )
        .phase(BringUp)
        .sent(vec![still(3200), still(4200)])
        .observed(vec![Obs::Nothing, Obs::Nothing])
        .stats(frames(2)),
        Row::new(
            "in the air, GUIDED, armed, streams acked: flying now, deciding from the next",
            taking_off(),
            vec![landed(IN_AIR), act(3200, CRUISE), act(3300, CRUISE)],
        )
        .phase(Flying)
        .sent(vec![still(3200), cruise(3300)])
        .observed(vec![Obs::Nothing, Obs::Ready])
        .stats(AgentStats {
            decisions: 1,
            ..frames(2)
        }),
        Row::new(
            "in the air, GUIDED, armed, streams never acked: not flying, streams again",
            [
                asked_streams(),
                vec![heartbeat(GUIDED, true), landed(IN_AIR)],
            ]
            .concat(),
            vec![act(2000, CRUISE)],
        )
        .phase(BringUp)
        .sent(with(streams(), [still(2000)]))
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "an acknowledgement from another vehicle does not configure the streams",
            [
                asked_streams(),
                vec![
                    from(
                        OTHER_SYS,
                        AUTOPILOT,
                        ack_msg(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, ACCEPTED),
                    ),
                    heartbeat(GUIDED, true),
                    landed(IN_AIR),
                ],
            ]
            .concat(),
            vec![frame(2000)],
        )
        .phase(BringUp)
        .sent(with(streams(), [still(2000)]))
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "the same acknowledgement from the vehicle does: flying",
            [
                asked_streams(),
                vec![
                    ack(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, ACCEPTED),
                    heartbeat(GUIDED, true),
                    landed(IN_AIR),
                ],
            ]
            .concat(),
            vec![frame(2000)],
        )
        .phase(Flying)
        .sent(vec![still(2000)])
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "streams refused: asked again, and the arming goes on all the same",
            [
                asked_streams(),
                stream_acks(FAILED),
                vec![
                    ack(MavCmd::MAV_CMD_DO_SET_MODE, ACCEPTED),
                    heartbeat(GUIDED, false),
                ],
            ]
            .concat(),
            vec![frame(2000)],
        )
        .phase(BringUp)
        .sent(with(streams(), [Sent::Arm, still(2000)]))
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "PX4 in POSCTL: the streams, then OFFBOARD (main mode 6)",
            px4_booted(),
            vec![frame(1000)],
        )
        .phase(BringUp)
        .px4()
        .sent(with(streams(), [Sent::SetMode(6, 0), still(1000)]))
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "PX4 in OFFBOARD, disarmed on the ground: arm",
            [
                px4_booted(),
                vec![frame(1000)],
                stream_acks(ACCEPTED),
                vec![px4_heartbeat(PX4_OFFBOARD, false)],
            ]
            .concat(),
            vec![frame(2000)],
        )
        .phase(BringUp)
        .px4()
        .sent(vec![Sent::Arm, still(2000)])
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "PX4 in OFFBOARD, armed on the ground: no NAV_TAKEOFF, a climb setpoint every frame",
            [px4_armed_on_the_ground(), vec![terrain(0.0)]].concat(),
            vec![frame(2000), terrain(8.0), frame(2100)],
        )
        .phase(BringUp)
        .px4()
        .sent(vec![climb(2000), climb(2100)])
        .observed(vec![Obs::Nothing, Obs::Nothing])
        .stats(AgentStats {
            takeoffs: 1,
            ..frames(2)
        }),
        Row::new(
            "PX4 climbing in OFFBOARD: the policy flies from the take-off height, not before",
            [
                px4_armed_on_the_ground(),
                vec![terrain(0.0), frame(2000), landed(IN_AIR), terrain(19.0)],
            ]
            .concat(),
            vec![frame(2100), terrain(19.8), act(2200, CRUISE), act(2300, CRUISE)],
        )
        .phase(Flying)
        .px4()
        .sent(vec![climb(2100), still(2200), cruise(2300)])
        .observed(vec![Obs::Nothing, Obs::Nothing, Obs::Ready])
        .stats(AgentStats {
            decisions: 1,
            ..frames(3)
        }),
        // One decision per frame.
        Row::new(
            "flying: a new frame is decided, the setpoint stamped and scaled",
            flying(),
            vec![act(3300, CRUISE)],
        )
        .phase(Flying)
        .sent(vec![cruise(3300)])
        .observed(vec![Obs::Ready])
        .stats(AgentStats {
            decisions: 1,
            ..frames(1)
        }),
        Row::new(
            "a repeated LOCAL_POSITION_NED (same time_boot_ms): no decision, nothing sent",
            decided(),
            vec![act(3300, DROP)],
        )
        .phase(Flying)
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "a second step for the answered frame sends nothing",
            flying(),
            vec![act(3300, CRUISE), In::StepAgain(DROP)],
        )
        .phase(Flying)
        .sent(vec![cruise(3300)])
        .observed(vec![Obs::Ready])
        .stats(AgentStats {
            decisions: 1,
            ..frames(1)
        }),
        Row::new(
            "each new frame is decided once",
            flying(),
            vec![act(3300, CRUISE), act(3400, HOVER), act(3500, CRUISE)],
        )
        .phase(Flying)
        .sent(vec![cruise(3300), still(3400), cruise(3500)])
        .observed(vec![Obs::Ready, Obs::Ready, Obs::Ready])
        .stats(AgentStats {
            decisions: 3,
            ..frames(3)
        }),
        Row::new(
            "a non-finite action flies as zero and is counted",
            flying(),
            vec![act(3300, NOT_A_NUMBER)],
        )
        .phase(Flying)
        .sent(vec![Sent::Setpoint(
            3300,
            0.0,
            CommandScale::PAPER.max_yaw_rate_rad_s,
            0.0,
        )])
        .observed(vec![Obs::Ready])
        .stats(AgentStats {
            decisions: 1,
            non_finite_actions: 1,
            ..frames(1)
        }),
        Row::new(
            "no height above ground (no TERRAIN_REPORT, DISTANCE_SENSOR): no decision",
            flying_with(Sensors {
                terrain: false,
                ..ALL_SENSORS
            }),
            vec![act(3300, DROP)],
        )
        .phase(Flying)
        .sent(vec![still(3300)])
        .observed(vec![Obs::NotReady(NotReady::Height)])
        .stats(frames(1)),
        Row::new(
            "a DISTANCE_SENSOR stands in for TERRAIN_REPORT",
            [
                flying_with(Sensors {
                    terrain: false,
                    ..ALL_SENSORS
                }),
                vec![distance_sensor(2000)],
            ]
            .concat(),
            vec![act(3300, CRUISE)],
        )
        .phase(Flying)
        .sent(vec![cruise(3300)])
        .observed(vec![Obs::Ready])
        .stats(AgentStats {
            decisions: 1,
            ..frames(1)
        }),
        Row::new(
            "SYS_STATUS is no battery reading: without BATTERY_STATUS, no decision",
            flying_with(Sensors {
                battery_status: false,
                ..ALL_SENSORS
            }),
            vec![act(3300, CRUISE)],
        )
        .phase(Flying)
        .sent(vec![still(3300)])
        .observed(vec![Obs::NotReady(NotReady::Battery)])
        .stats(frames(1)),
        // Drops and the memory.
        Row::new(
            "drop with a seed on board: DO_GRIPPER release, then the setpoint",
            flying(),
            vec![act(3300, DROP)],
        )
        .phase(Flying)
        .sent(vec![Sent::GripperRelease, cruise(3300)])
        .observed(vec![Obs::Ready])
        .stats(AgentStats {
            decisions: 1,
            drops: 1,
            ..frames(1)
        }),
        Row::new(
            "drop when the vehicle reports no seed: no DO_GRIPPER",
            [flying(), vec![seed(false)]].concat(),
            vec![act(3300, DROP)],
        )
        .phase(Flying)
        .sent(vec![cruise(3300)])
        .observed(vec![Obs::Ready])
        .stats(AgentStats {
            decisions: 1,
            ..frames(1)
        }),
        Row::new(
            "no seed reports (a real gripper): after an accepted release, no drop",
            [
                flying_with(Sensors {
                    seed: None,
                    ..ALL_SENSORS
                }),
                vec![act(3300, DROP), ack(MavCmd::MAV_CMD_DO_GRIPPER, ACCEPTED)],
            ]
            .concat(),
            vec![act(3400, DROP)],
        )
        .phase(Flying)
        .sent(vec![cruise(3400)])
        .observed(vec![Obs::Ready])
        .stats(AgentStats {
            decisions: 1,
            ..frames(1)
        }),
        Row::new(
            "no seed reports: a refused release is counted and the next drop tried",
            [
                flying_with(Sensors {
                    seed: None,
                    ..ALL_SENSORS
                }),
                vec![act(3300, DROP)],
            ]
            .concat(),
            vec![ack(MavCmd::MAV_CMD_DO_GRIPPER, FAILED), act(3400, DROP)],
        )
        .phase(Flying)
        .sent(vec![Sent::GripperRelease, cruise(3400)])
        .observed(vec![Obs::Ready])
        .stats(AgentStats {
            decisions: 1,
            drops: 1,
            drops_refused: 1,
            ..frames(1)
        }),
        Row::new(
            "save location: the position (ENU) goes on the radio",
            flying(),
            vec![act(3300, SAVE)],
        )
        .phase(Flying)
        .sent(vec![cruise(3300)])
        .observed(vec![Obs::Ready])
        .stats(AgentStats {
            decisions: 1,
            radio_sent: 1,
            ..frames(1)
        })
        .radio(vec![RadioPayload::Memory([20.0, 10.0, 30.0])]),
        // Someone else's mode change in the air.
        Row::new(
            "someone else's LOITER in the air: no DO_SET_MODE, the core does not fight it",
            decided(),
            vec![heartbeat(LOITER, true), act(3400, CRUISE)],
        )
        .phase(Flying)
        .sent(vec![cruise(3400)])
        .observed(vec![Obs::Ready])
        .stats(AgentStats {
            decisions: 1,
            ..frames(1)
        }),
        Row::new(
            "the battery failsafe's RTL, landing: no DO_SET_MODE against it",
            decided(),
            vec![heartbeat(RTL, true), landed(LANDING), act(3400, HOVER)],
        )
        .phase(Flying)
        .sent(vec![still(3400)])
        .observed(vec![Obs::Ready])
        .stats(AgentStats {
            decisions: 1,
            ..frames(1)
        }),
        // Service at the station and re-take-off.
        Row::new(
            "landed and disarmed at the station (serviced): GUIDED at once, no drop",
            returning(),
            vec![
                landed(ON_GROUND),
                heartbeat(RTL, false),
                battery(100),
                seed(true),
                act(3600, DROP),
            ],
        )
        .phase(BringUp)
        .sent(vec![Sent::SetMode(GUIDED, 0), still(3600)])
        .observed(vec![Obs::Ready])
        .stats(frames(1)),
        Row::new(
            "serviced, back in GUIDED: arm once the retry second is over",
            serviced_guided(),
            vec![frame(4000), frame(4600)],
        )
        .phase(BringUp)
        .sent(vec![still(4000), Sent::Arm, still(4600)])
        .observed(vec![Obs::Nothing, Obs::Nothing])
        .stats(frames(2)),
        Row::new(
            "serviced and armed: take off again to 20 m",
            serviced_armed(),
            vec![frame(5600), ack(MavCmd::MAV_CMD_NAV_TAKEOFF, ACCEPTED)],
        )
        .phase(BringUp)
        .sent(vec![Sent::Takeoff(20.0), still(5600)])
        .observed(vec![Obs::Nothing])
        .stats(AgentStats {
            takeoffs: 1,
            ..frames(1)
        }),
        Row::new(
            "re-take-off: in the air again, flying, and the new seed is dropped",
            retaking_off(),
            vec![landed(IN_AIR), frame(5800), act(5900, DROP)],
        )
        .phase(Flying)
        .sent(vec![still(5800), Sent::GripperRelease, cruise(5900)])
        .observed(vec![Obs::Nothing, Obs::Ready])
        .stats(AgentStats {
            decisions: 1,
            drops: 1,
            ..frames(2)
        }),
        Row::new(
            "the policy put it on the ground, armed in GUIDED: take off again at once",
            decided(),
            vec![landed(ON_GROUND), act(3400, CRUISE)],
        )
        .phase(BringUp)
        .sent(vec![Sent::Takeoff(20.0), still(3400)])
        .observed(vec![Obs::Ready])
        .stats(frames(1)),
        Row::new(
            "disarmed in the air (forced landing): bring-up, no arm before it is down",
            decided(),
            vec![
                heartbeat(GUIDED, false),
                act(3400, CRUISE),
                act(4400, CRUISE),
            ],
        )
        .phase(BringUp)
        .sent(vec![still(3400), still(4400)])
        .observed(vec![Obs::Ready, Obs::Nothing])
        .stats(frames(2)),
        // Link loss and recovery.
        Row::new(
            "silence past LINK_LOST_AFTER: connecting again, nothing sent, counted",
            decided(),
            vec![In::LinkLost],
        )
        .phase(Connecting)
        .stats(AgentStats {
            link_losses: 1,
            ..frames(0)
        }),
        Row::new(
            "silent, then a frame before any heartbeat: the zero setpoint only",
            silent(),
            vec![act(9000, DROP)],
        )
        .phase(Connecting)
        .sent(vec![still(9000)])
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "talks again, flying in GUIDED, armed: streams and the origin again; no mode, arm, take-off",
            silent(),
            vec![heartbeat(GUIDED, true), landed(IN_AIR), act(9000, DROP)],
        )
        .phase(BringUp)
        .sent(with(streams(), [Sent::RequestMessage(49), still(9000)]))
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "streams acked again: flying, no decision before the sensors are heard",
            back_in_the_air(),
            vec![frame(9100), act(9200, CRUISE)],
        )
        .phase(Flying)
        .sent(vec![still(9100), still(9200)])
        .observed(vec![Obs::Nothing, Obs::NotReady(NotReady::Camera)])
        .stats(frames(2)),
        Row::new(
            "taken over in the air, the sensors heard again: deciding",
            [back_in_the_air(), vec![frame(9100)], sensors(ALL_SENSORS)].concat(),
            vec![act(9200, CRUISE)],
        )
        .phase(Flying)
        .sent(vec![cruise(9200)])
        .observed(vec![Obs::Ready])
        .stats(AgentStats {
            decisions: 1,
            ..frames(1)
        }),
        Row::new(
            "rebooted while silent (STABILIZE, landed, clock from 0): the whole bring-up",
            silent(),
            vec![heartbeat(STABILIZE, false), landed(ON_GROUND), frame(500)],
        )
        .phase(BringUp)
        .sent(with(
            streams(),
            [Sent::RequestMessage(49), Sent::SetMode(GUIDED, 0), still(500)],
        ))
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
        Row::new(
            "in RTL after the silence (its GCS failsafe): GUIDED taken back in the air",
            silent(),
            vec![heartbeat(RTL, true), landed(IN_AIR), frame(9000)],
        )
        .phase(BringUp)
        .sent(with(
            streams(),
            [Sent::RequestMessage(49), Sent::SetMode(GUIDED, 0), still(9000)],
        ))
        .observed(vec![Obs::Nothing])
        .stats(frames(1)),
    ]
}

#[test]
fn the_core_state_machine_table() {
    run_table(&rows());
}

/// A heartbeat from another component of the vehicle's own system (a gimbal, an OSD, a second
/// companion: on a real autopilot they share its system id) is read as the autopilot's: it is
/// never armed and has no flight mode, so a flying core drops to bring-up and sends GUIDED to
/// a vehicle already in GUIDED, and does so again at each such heartbeat.
/// `Telemetry::apply` skips only the camera component.
#[test]
#[ignore = "known bug: any component's HEARTBEAT is taken as the autopilot's"]
fn a_heartbeat_from_another_component_of_the_vehicle_is_not_the_autopilots() {
    run_table(&[Row::new(
        "a gimbal's heartbeat while flying: still flying, deciding",
        decided(),
        vec![gimbal_heartbeat(), act(3400, CRUISE)],
    )
    .phase(Phase::Flying)
    .sent(vec![cruise(3400)])
    .observed(vec![Obs::Ready])
    .stats(AgentStats {
        decisions: 1,
        ..frames(1)
    })]);
}

/// The core's own heartbeat (the vehicle's GCS failsafe watches it) goes out on the first
/// frame it answers and on every tenth after, from boot on, whatever the phase.
#[test]
fn the_companion_heartbeat_goes_out_every_ten_frames() {
    let mut h = Harness::new(AgentConfig::new(SYS));
    let mut with_heartbeat = Vec::new();
    let mut inputs = vec![frame(100)];
    inputs.extend(booted());
    inputs.extend((2..=25).map(|k| frame(100 * k)));
    for i in &inputs {
        h.sent.clear();
        h.apply(i);
        if matches!(i, In::Frame(..)) {
            with_heartbeat.push(h.sent.contains(&Sent::Heartbeat));
            assert!(
                !h.sent.iter().any(|s| matches!(s, Sent::Other(_))),
                "{:?}",
                h.sent
            );
        }
    }
    let at: Vec<usize> = (1..=with_heartbeat.len())
        .filter(|k| with_heartbeat[k - 1])
        .collect();
    assert_eq!(at, [1, 11, 21], "frames (from 1) that carried a heartbeat");
}

/// The decoder the rows rely on: a command to the wrong vehicle or component, or a setpoint
/// in another frame, is `Other`, so no row can pass with such a message.
#[test]
fn the_decoder_refuses_what_the_vehicle_would_not_take() {
    use reforest_bridge::vocab;
    assert_eq!(Sent::of(&vocab::arm(SYS, true)), Sent::Arm);
    assert!(matches!(
        Sent::of(&vocab::arm(OTHER_SYS, true)),
        Sent::Other(_)
    ));
    assert!(matches!(Sent::of(&vocab::arm(SYS, false)), Sent::Other(_)));
    let mut to_camera = vocab::takeoff(SYS, 20.0);
    if let MavMessage::COMMAND_LONG(c) = &mut to_camera {
        c.target_component = CAMERA_COMPONENT_ID;
    }
    assert!(matches!(Sent::of(&to_camera), Sent::Other(_)));
    let mut local = reforest_bridge::Setpoint::default().to_message(SYS, 100);
    assert_eq!(Sent::of(&local), still(100));
    if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) = &mut local {
        s.coordinate_frame = MavFrame::MAV_FRAME_LOCAL_NED;
    }
    assert!(matches!(Sent::of(&local), Sent::Other(_)));
    assert_eq!(
        Sent::of(&vocab::set_message_interval(SYS, 32, 100_000.0)),
        Sent::Interval(32, 100_000.0)
    );
    assert!(
        (CommandScale::PAPER.max_yaw_rate_rad_s - 50f32.to_radians()).abs() < 1e-6,
        "cruise() assumes the paper's 50 deg/s"
    );
}
