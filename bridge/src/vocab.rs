//! The command vocabulary: modes, the paper's setpoint, the seed drop, and the parsing of
//! position targets on the vehicle side. One encoding, shared by the vehicle and the agent.

// MAVLink marks BODY_NED (8) and BODY_OFFSET_NED (9) deprecated in favour of BODY_FRD (12),
// but ArduPilot and PX4 read 8 and 9 in SET_POSITION_TARGET_LOCAL_NED, and that is what the
// issue and every companion-computer guide use.
#![allow(deprecated)]

use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, MavCmd, MavFrame, MavMessage, MavModeFlag, PositionTargetTypemask,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};

/// The paper's command as a body-frame velocity with yaw rate: ignore position (bits 0-2),
/// acceleration (6-8) and yaw (10); use vx, vy, vz and yaw rate. ArduPilot and PX4 both
/// accept it in `MAV_FRAME_BODY_NED` (8).
pub const VELOCITY_YAW_RATE_MASK: u16 = 0x05C7;

/// ArduCopter flight modes (`custom_mode` of HEARTBEAT and SET_MODE) this project uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CopterMode {
    /// 0: manual, self-levelling; the boot mode, armable on the ground (no pilot here: it
    /// idles on the ground and sinks in the air).
    Stabilize,
    /// 2: holds altitude, no horizontal control (the sticks are centred).
    AltHold,
    /// 3: flies the uploaded mission.
    Auto,
    /// 4: external control (companion computer or GCS).
    Guided,
    /// 5: hold position.
    Loiter,
    /// 6: return to launch, then land.
    Rtl,
    /// 9: land where it is.
    Land,
    /// 16: position hold (LOITER without the pilot's sticks).
    PosHold,
    /// 17: stop and hold.
    Brake,
}

impl CopterMode {
    /// The `custom_mode` number.
    pub const fn number(self) -> u32 {
        match self {
            CopterMode::Stabilize => 0,
            CopterMode::AltHold => 2,
            CopterMode::Auto => 3,
            CopterMode::Guided => 4,
            CopterMode::Loiter => 5,
            CopterMode::Rtl => 6,
            CopterMode::Land => 9,
            CopterMode::PosHold => 16,
            CopterMode::Brake => 17,
        }
    }

    /// A mode a controller may switch to, from its number; `None` for the rest.
    pub const fn settable(number: u32) -> Option<CopterMode> {
        match number {
            0 => Some(CopterMode::Stabilize),
            2 => Some(CopterMode::AltHold),
            3 => Some(CopterMode::Auto),
            4 => Some(CopterMode::Guided),
            5 => Some(CopterMode::Loiter),
            6 => Some(CopterMode::Rtl),
            9 => Some(CopterMode::Land),
            16 => Some(CopterMode::PosHold),
            17 => Some(CopterMode::Brake),
            _ => None,
        }
    }

    /// Upper-case name as MAVProxy prints it.
    pub const fn name(self) -> &'static str {
        match self {
            CopterMode::Stabilize => "STABILIZE",
            CopterMode::AltHold => "ALT_HOLD",
            CopterMode::Auto => "AUTO",
            CopterMode::Guided => "GUIDED",
            CopterMode::Loiter => "LOITER",
            CopterMode::Rtl => "RTL",
            CopterMode::Land => "LAND",
            CopterMode::PosHold => "POSHOLD",
            CopterMode::Brake => "BRAKE",
        }
    }

    /// Whether ArduCopter arms in this mode (`Mode::allows_arming`): the pilot's modes and
    /// GUIDED do; AUTO (without AUTO_OPTIONS' arming bit), RTL, LAND and BRAKE do not.
    pub const fn allows_arming(self) -> bool {
        matches!(
            self,
            CopterMode::Stabilize
                | CopterMode::AltHold
                | CopterMode::Guided
                | CopterMode::Loiter
                | CopterMode::PosHold
        )
    }
}

/// PX4's main mode OFFBOARD (custom_mode bits 16..24).
pub const PX4_MAIN_MODE_OFFBOARD: u32 = 6;

/// PX4 `custom_mode` from main and sub mode.
pub const fn px4_custom_mode(main: u32, sub: u32) -> u32 {
    (main << 16) | (sub << 24)
}

/// Which autopilot firmware a link talks to: their differences live here.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Autopilot {
    /// ArduPilot Copter: external control in GUIDED (custom mode 4).
    ArduPilot,
    /// PX4: external control in OFFBOARD (main mode 6), entered only while a setpoint stream
    /// of more than 2 Hz is already flowing.
    Px4,
}

impl Autopilot {
    /// Setpoints must already stream faster than this before the external-control mode is
    /// accepted (PX4 refuses OFFBOARD otherwise; ArduPilot has no such rule).
    pub const fn min_setpoint_rate_before_mode_hz(self) -> f32 {
        match self {
            Autopilot::ArduPilot => 0.0,
            Autopilot::Px4 => 2.0,
        }
    }

    /// `custom_mode` of the external-control mode.
    pub const fn external_control_mode(self) -> u32 {
        match self {
            Autopilot::ArduPilot => CopterMode::Guided.number(),
            Autopilot::Px4 => px4_custom_mode(PX4_MAIN_MODE_OFFBOARD, 0),
        }
    }

    /// Whether a HEARTBEAT's `custom_mode` is the external-control mode.
    pub const fn is_external_control(self, custom_mode: u32) -> bool {
        match self {
            Autopilot::ArduPilot => custom_mode == CopterMode::Guided.number(),
            // Only the main-mode byte counts for PX4.
            Autopilot::Px4 => (custom_mode >> 16) & 0xFF == PX4_MAIN_MODE_OFFBOARD,
        }
    }

    /// MAV_CMD_DO_SET_MODE to the external-control mode. ArduPilot reads the custom mode from
    /// param2; PX4 reads main mode from param2 and sub mode from param3.
    pub fn set_external_control(self, target_system: u8) -> MavMessage {
        let (p2, p3) = match self {
            Autopilot::ArduPilot => (CopterMode::Guided.number() as f32, 0.0),
            Autopilot::Px4 => (PX4_MAIN_MODE_OFFBOARD as f32, 0.0),
        };
        command(
            target_system,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [
                MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32,
                p2,
                p3,
                0.0,
                0.0,
                0.0,
                0.0,
            ],
        )
    }
}

/// A COMMAND_LONG to the autopilot component of `target_system`.
pub fn command(target_system: u8, cmd: MavCmd, params: [f32; 7]) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: params[0],
        param2: params[1],
        param3: params[2],
        param4: params[3],
        param5: params[4],
        param6: params[5],
        param7: params[6],
        command: cmd,
        target_system,
        target_component: 1,
        confirmation: 0,
    })
}

/// Arm (or disarm) the motors.
pub fn arm(target_system: u8, arm: bool) -> MavMessage {
    command(
        target_system,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [if arm { 1.0 } else { 0.0 }, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

/// Take off to `alt_m` above the take-off point (param7).
pub fn takeoff(target_system: u8, alt_m: f32) -> MavMessage {
    command(
        target_system,
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, alt_m],
    )
}

/// Ask for `message_id` every `interval_us` microseconds (-1 stops it, 0 restores default).
pub fn set_message_interval(target_system: u8, message_id: u32, interval_us: f32) -> MavMessage {
    command(
        target_system,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [message_id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

/// Ask for `message_id` once (MAV_CMD_REQUEST_MESSAGE).
pub fn request_message(target_system: u8, message_id: u32) -> MavMessage {
    command(
        target_system,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [message_id as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

/// The seed drop: MAV_CMD_DO_GRIPPER, gripper 1, action 0 (GRIPPER_ACTION_RELEASE).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DropSeed;

impl DropSeed {
    /// As a COMMAND_LONG.
    pub fn to_message(self, target_system: u8) -> MavMessage {
        command(
            target_system,
            MavCmd::MAV_CMD_DO_GRIPPER,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    }
}

/// The paper's continuous command in physical units, body frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Setpoint {
    /// Forward speed, m/s (negative = backward).
    pub forward_m_s: f32,
    /// Yaw rate, rad/s, clockwise seen from above positive.
    pub yaw_rate_rad_s: f32,
    /// Climb rate, m/s, up positive.
    pub climb_m_s: f32,
}

impl Setpoint {
    /// The same setpoint with every non-finite value replaced by 0: nothing that is not a
    /// number ever reaches an autopilot.
    pub fn sanitized(self) -> Setpoint {
        let f = |v: f32| if v.is_finite() { v } else { 0.0 };
        Setpoint {
            forward_m_s: f(self.forward_m_s),
            yaw_rate_rad_s: f(self.yaw_rate_rad_s),
            climb_m_s: f(self.climb_m_s),
        }
    }

    /// SET_POSITION_TARGET_LOCAL_NED in BODY_NED with [`VELOCITY_YAW_RATE_MASK`]; `time_boot_ms`
    /// echoes the frame it answers (the lockstep contract).
    pub fn to_message(self, target_system: u8, time_boot_ms: u32) -> MavMessage {
        let s = self.sanitized();
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms,
            vx: s.forward_m_s,
            vy: 0.0,
            vz: -s.climb_m_s,
            yaw_rate: s.yaw_rate_rad_s,
            type_mask: PositionTargetTypemask::from_bits_truncate(VELOCITY_YAW_RATE_MASK),
            target_system,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_BODY_NED,
            ..Default::default()
        })
    }
}

/// How a policy's normalised continuous actions (-1..1) become physical setpoints. The
/// simulator's defaults (`DroneConfig`) are these same numbers, so a policy means the same
/// thing in training and on an autopilot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandScale {
    /// Forward speed at +1, m/s.
    pub max_forward_m_s: f32,
    /// Yaw rate at +1, rad/s.
    pub max_yaw_rate_rad_s: f32,
    /// Climb rate at +1, m/s.
    pub max_climb_m_s: f32,
}

impl CommandScale {
    /// The paper's scale (1 m and 5 degrees per 0.1 s step), with the climb at ArduCopter's
    /// 5 m/s ceiling for PILOT_SPEED_UP.
    pub const PAPER: CommandScale = CommandScale {
        max_forward_m_s: 10.0,
        max_yaw_rate_rad_s: 50.0 * std::f32::consts::PI / 180.0,
        max_climb_m_s: 5.0,
    };

    /// The setpoint of actions `[forward, yaw, climb]`, made safe by [`normalised`].
    pub fn setpoint(&self, action: [f32; 3]) -> Setpoint {
        let [forward, yaw, climb] = normalised(action);
        Setpoint {
            forward_m_s: forward * self.max_forward_m_s,
            yaw_rate_rad_s: yaw * self.max_yaw_rate_rad_s,
            climb_m_s: climb * self.max_climb_m_s,
        }
    }
}

/// The one place a policy's normalised continuous action is made safe, wherever it is flown
/// (an agent's setpoints, the world's direct commands, the training binding): each value
/// clamped to -1..1, NaN and infinities as 0.
pub fn normalised<const N: usize>(action: [f32; N]) -> [f32; N] {
    action.map(|v| {
        if v.is_finite() {
            v.clamp(-1.0, 1.0)
        } else {
            0.0
        }
    })
}

/// What a SET_POSITION_TARGET_LOCAL_NED asks for, as the vehicle understands it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Target {
    /// Velocity in the body frame (forward, right, down), m/s.
    VelocityBody {
        /// m/s, body frame.
        frd_m_s: [f32; 3],
        /// Yaw rate, rad/s, if given.
        yaw_rate_rad_s: Option<f32>,
    },
    /// Velocity in the earth frame (north, east, down), m/s.
    VelocityNed {
        /// m/s, NED.
        ned_m_s: [f32; 3],
        /// Yaw rate, rad/s, if given.
        yaw_rate_rad_s: Option<f32>,
    },
    /// A position to fly to, local NED, m (offsets already resolved by the caller's frame).
    Position {
        /// m; meaning depends on `frame`.
        xyz_m: [f32; 3],
        /// The frame the position is in.
        frame: PositionFrame,
        /// Heading to hold, rad, if given.
        yaw_rad: Option<f32>,
    },
}

/// How a position target is to be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PositionFrame {
    /// Absolute local NED.
    LocalNed,
    /// Offset from the vehicle, NED axes.
    OffsetNed,
    /// Offset from the vehicle, body axes (forward, right, down).
    OffsetBody,
}

/// Why a position target was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetError {
    /// A used field is NaN or infinite.
    NonFinite,
    /// A frame other than LOCAL_NED (1), LOCAL_OFFSET_NED (7), BODY_NED (8), BODY_OFFSET_NED (9).
    UnsupportedFrame,
    /// A mask using acceleration, or mixing some but not all axes of position or velocity.
    UnsupportedMask(u16),
}

/// Parses a position target on the vehicle side.
pub fn parse_target(m: &SET_POSITION_TARGET_LOCAL_NED_DATA) -> Result<Target, TargetError> {
    let mask = m.type_mask.bits();
    let pos_ignored = mask & 0x0007;
    let vel_ignored = mask & 0x0038;
    let acc_ignored = mask & 0x01C0;
    if acc_ignored != 0x01C0
        || !(pos_ignored == 0 || pos_ignored == 0x7)
        || !(vel_ignored == 0 || vel_ignored == 0x38)
    {
        return Err(TargetError::UnsupportedMask(mask));
    }
    let yaw = (mask & 0x0400 == 0).then_some(m.yaw);
    let yaw_rate = (mask & 0x0800 == 0).then_some(m.yaw_rate);
    let finite = |vs: &[f32]| vs.iter().all(|v| v.is_finite());
    if !finite(&[yaw.unwrap_or(0.0), yaw_rate.unwrap_or(0.0)]) {
        return Err(TargetError::NonFinite);
    }
    let frame = m.coordinate_frame;
    if pos_ignored == 0 {
        if !finite(&[m.x, m.y, m.z]) {
            return Err(TargetError::NonFinite);
        }
        let pf = match frame {
            MavFrame::MAV_FRAME_LOCAL_NED | MavFrame::MAV_FRAME_BODY_NED => PositionFrame::LocalNed,
            MavFrame::MAV_FRAME_LOCAL_OFFSET_NED => PositionFrame::OffsetNed,
            MavFrame::MAV_FRAME_BODY_OFFSET_NED => PositionFrame::OffsetBody,
            _ => return Err(TargetError::UnsupportedFrame),
        };
        return Ok(Target::Position {
            xyz_m: [m.x, m.y, m.z],
            frame: pf,
            yaw_rad: yaw,
        });
    }
    if vel_ignored != 0 {
        return Err(TargetError::UnsupportedMask(mask));
    }
    if !finite(&[m.vx, m.vy, m.vz]) {
        return Err(TargetError::NonFinite);
    }
    match frame {
        MavFrame::MAV_FRAME_LOCAL_NED | MavFrame::MAV_FRAME_LOCAL_OFFSET_NED => {
            Ok(Target::VelocityNed {
                ned_m_s: [m.vx, m.vy, m.vz],
                yaw_rate_rad_s: yaw_rate,
            })
        }
        MavFrame::MAV_FRAME_BODY_NED | MavFrame::MAV_FRAME_BODY_OFFSET_NED => {
            Ok(Target::VelocityBody {
                frd_m_s: [m.vx, m.vy, m.vz],
                yaw_rate_rad_s: yaw_rate,
            })
        }
        _ => Err(TargetError::UnsupportedFrame),
    }
}

/// The header a ground station sends with: system 255, component 190
/// (`MAV_COMP_ID_MISSIONPLANNER`), MAVProxy's and Mission Planner's defaults. The tests and
/// the benchmarks speak to the simulator as one.
pub const GROUND_STATION: mavlink::MavHeader = mavlink::MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

/// The heartbeat a companion computer (the agent) sends about once a second, which keeps the
/// autopilot's GCS failsafe quiet.
pub fn companion_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(mavlink::dialects::ardupilotmega::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: mavlink::dialects::ardupilotmega::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: mavlink::dialects::ardupilotmega::MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: mavlink::dialects::ardupilotmega::MavModeFlag::empty(),
        system_status: mavlink::dialects::ardupilotmega::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalised_clamps_and_zeroes_what_is_not_a_number() {
        assert_eq!(
            normalised([0.5, -3.0, f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 1.0]),
            [0.5, -1.0, 0.0, 0.0, 0.0, 1.0]
        );
    }

    fn target(frame: MavFrame, mask: u16, v: [f32; 3]) -> SET_POSITION_TARGET_LOCAL_NED_DATA {
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            vx: v[0],
            vy: v[1],
            vz: v[2],
            x: 10.0,
            y: 20.0,
            z: -5.0,
            yaw_rate: 0.5,
            type_mask: PositionTargetTypemask::from_bits_truncate(mask),
            coordinate_frame: frame,
            ..Default::default()
        }
    }

    #[test]
    fn the_paper_setpoint_round_trips() {
        let sp = Setpoint {
            forward_m_s: 5.0,
            yaw_rate_rad_s: -0.3,
            climb_m_s: 1.5,
        };
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) = sp.to_message(3, 1234) else {
            panic!("wrong message")
        };
        assert_eq!(
            (m.time_boot_ms, m.target_system, m.type_mask.bits()),
            (1234, 3, 0x05C7)
        );
        assert_eq!(m.coordinate_frame, MavFrame::MAV_FRAME_BODY_NED);
        assert_eq!(
            parse_target(&m),
            Ok(Target::VelocityBody {
                frd_m_s: [5.0, 0.0, -1.5],
                yaw_rate_rad_s: Some(-0.3)
            })
        );
    }

    #[test]
    fn command_scale_clamps_and_zeroes_nan() {
        let s = CommandScale::PAPER.setpoint([0.5, -2.0, f32::NAN]);
        assert_eq!(s.forward_m_s, 5.0);
        assert!((s.yaw_rate_rad_s + 50f32.to_radians()).abs() < 1e-6);
        assert_eq!(s.climb_m_s, 0.0);
    }

    #[test]
    fn nan_never_leaves_the_agent() {
        let sp = Setpoint {
            forward_m_s: f32::NAN,
            yaw_rate_rad_s: f32::INFINITY,
            climb_m_s: 2.0,
        };
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) = sp.to_message(1, 0) else {
            panic!("wrong message")
        };
        assert_eq!((m.vx, m.yaw_rate, m.vz), (0.0, 0.0, -2.0));
    }

    #[test]
    fn target_table() {
        use MavFrame::*;
        // (frame, mask, velocity, expected)
        let cases = [
            (
                MAV_FRAME_LOCAL_NED,
                0x05C7,
                [1.0, 2.0, 3.0],
                Ok(Target::VelocityNed {
                    ned_m_s: [1.0, 2.0, 3.0],
                    yaw_rate_rad_s: Some(0.5),
                }),
            ),
            (
                MAV_FRAME_BODY_OFFSET_NED,
                0x0DC7,
                [1.0, 0.0, 0.0],
                Ok(Target::VelocityBody {
                    frd_m_s: [1.0, 0.0, 0.0],
                    yaw_rate_rad_s: None,
                }),
            ),
            (
                MAV_FRAME_LOCAL_NED,
                0x0DF8,
                [0.0; 3],
                Ok(Target::Position {
                    xyz_m: [10.0, 20.0, -5.0],
                    frame: PositionFrame::LocalNed,
                    yaw_rad: None,
                }),
            ),
            (
                MAV_FRAME_BODY_OFFSET_NED,
                0x0DF8,
                [0.0; 3],
                Ok(Target::Position {
                    xyz_m: [10.0, 20.0, -5.0],
                    frame: PositionFrame::OffsetBody,
                    yaw_rad: None,
                }),
            ),
            (
                MAV_FRAME_LOCAL_NED,
                0x0000,
                [0.0; 3],
                Err(TargetError::UnsupportedMask(0)),
            ),
            (
                MAV_FRAME_LOCAL_NED,
                0x05C6,
                [0.0; 3],
                Err(TargetError::UnsupportedMask(0x05C6)),
            ),
            (
                MAV_FRAME_GLOBAL,
                0x05C7,
                [0.0; 3],
                Err(TargetError::UnsupportedFrame),
            ),
            (
                MAV_FRAME_BODY_NED,
                0x05C7,
                [f32::NAN, 0.0, 0.0],
                Err(TargetError::NonFinite),
            ),
        ];
        for (frame, mask, v, want) in cases {
            assert_eq!(
                parse_target(&target(frame, mask, v)),
                want,
                "{frame:?} {mask:#06x}"
            );
        }
    }

    #[test]
    fn modes_and_autopilots() {
        assert_eq!(CopterMode::settable(4), Some(CopterMode::Guided));
        // ArduCopter's numbers round-trip; ACRO (1) and the rest are not served.
        for n in [0, 2, 3, 4, 5, 6, 9, 16, 17] {
            assert_eq!(CopterMode::settable(n).map(CopterMode::number), Some(n));
        }
        assert_eq!(CopterMode::settable(1), None);
        assert!(CopterMode::Stabilize.allows_arming());
        assert!(!CopterMode::Auto.allows_arming() && !CopterMode::Rtl.allows_arming());
        assert_eq!(
            CopterMode::settable(17).map(CopterMode::name),
            Some("BRAKE")
        );
        assert_eq!(Autopilot::Px4.external_control_mode(), 6 << 16);
        assert!(Autopilot::Px4.is_external_control(px4_custom_mode(6, 0)));
        assert!(!Autopilot::Px4.is_external_control(px4_custom_mode(4, 3)));
        assert!(Autopilot::ArduPilot.is_external_control(4));
    }
}
