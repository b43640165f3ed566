//! The agent's control core, without I/O: messages in, messages out, one decision per
//! telemetry frame. The same core runs over UDP in SITL, over an in-memory link in the
//! evaluator, and against a real autopilot.
//!
//! Per telemetry frame (a LOCAL_POSITION_NED, 10 Hz once configured):
//! 1. bring-up, retried once a second until it holds: request the streams it needs at the
//!    decision rate, switch to the external-control mode (GUIDED / OFFBOARD), arm, take off
//!    (ArduPilot: NAV_TAKEOFF; PX4: a climb setpoint in OFFBOARD to the take-off height, as a
//!    PX4 offboard controller does: the setpoints stream from the first frame, so OFFBOARD
//!    and arming find the signal they need);
//! 2. flying: build the observation, let the policy decide (outside, batched over drones),
//!    then send the setpoint stamped with the frame's `time_boot_ms` (the lockstep answer),
//!    a DO_GRIPPER release for a drop, and the memory on the radio for "save location";
//! 3. back on the ground (serviced at the station, after an RTL): take off again.
//!
//! Every frame is answered with a setpoint, even during bring-up (the vehicle ignores it
//! until it flies), so a lockstep simulator never waits for this agent.

use mavlink::MavHeader;
use reforest_bridge::dialect::{
    ATTITUDE_DATA, BATTERY_STATUS_DATA, EXTENDED_SYS_STATE_DATA, GPS_GLOBAL_ORIGIN_DATA,
    HOME_POSITION_DATA, LOCAL_POSITION_NED_DATA, NAMED_VALUE_INT_DATA, TERRAIN_REPORT_DATA,
};
use reforest_bridge::dialect::{MavCmd, MavLandedState, MavMessage, MavResult};
use reforest_bridge::geo::GeoOrigin;
use reforest_bridge::mavlink::MessageData;
use reforest_bridge::medium::RadioPayload;
use reforest_bridge::vocab::{self, CommandScale, DropSeed, Setpoint};
use reforest_bridge::{Autopilot, Telemetry};

use crate::observation::{NotReady, Observation, ObservationBuilder, position_in_area};
use crate::policy::PolicyAction;

/// Messages the agent needs at the decision rate, by id.
pub const DECISION_STREAMS: &[u32] = &[
    ATTITUDE_DATA::ID,
    LOCAL_POSITION_NED_DATA::ID, // the frame clock
    TERRAIN_REPORT_DATA::ID,     // height above ground
    BATTERY_STATUS_DATA::ID,
    EXTENDED_SYS_STATE_DATA::ID, // landed state
    NAMED_VALUE_INT_DATA::ID,    // SEED
];
/// HOME_POSITION (the station) is requested once a second.
pub const MSG_HOME_POSITION: u32 = HOME_POSITION_DATA::ID;
/// How often HOME_POSITION is asked for, us.
pub const HOME_INTERVAL_US: u32 = 1_000_000;
/// The agent's own heartbeat goes out every this many frames.
const HEARTBEAT_EVERY_FRAMES: u32 = 10;
/// Bring-up commands are re-sent at most this often, ms of vehicle time.
const RETRY_MS: u32 = 1000;
/// PX4 take-off: the climb rate the agent commands in OFFBOARD, m/s (ArduCopter's take-off
/// climbs at its WPNAV_SPEED_UP, 2.5 m/s, here).
pub const PX4_TAKEOFF_CLIMB_M_S: f32 = 2.5;
/// PX4 take-off: the policy flies from this close to the take-off height, m.
const TAKEOFF_DONE_M: f32 = 0.3;

/// How one agent flies its vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentConfig {
    /// The vehicle's MAVLink system id.
    pub sysid: u8,
    /// Autopilot flavour.
    pub autopilot: Autopilot,
    /// Take-off height above ground, m.
    pub takeoff_alt_m: f32,
    /// What the policy's -1..1 means.
    pub scale: CommandScale,
    /// Decision period, ms (the stream interval requested).
    pub decision_ms: u32,
    /// The operating area's centre: the frame the policy's positions and the radio's
    /// memories are in (the simulator's map centre, `reforest sim --lat --lon --alt`).
    pub area_centre: GeoOrigin,
}

impl AgentConfig {
    /// Defaults for vehicle `sysid`: ArduPilot, 20 m take-off, the paper's scale, 10 Hz, the
    /// simulator's default area.
    pub fn new(sysid: u8) -> Self {
        AgentConfig {
            sysid,
            autopilot: Autopilot::ArduPilot,
            takeoff_alt_m: 20.0,
            scale: CommandScale::PAPER,
            decision_ms: 100,
            area_centre: GeoOrigin::default(),
        }
    }
}

/// Where the agent is in its life cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// No heartbeat from the vehicle yet.
    Connecting,
    /// Configuring streams, mode, arming, taking off.
    BringUp,
    /// The policy flies.
    Flying,
}

/// Counters of what the agent did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AgentStats {
    /// Telemetry frames seen.
    pub frames: u64,
    /// Decisions taken by the policy.
    pub decisions: u64,
    /// Drops commanded.
    pub drops: u64,
    /// Drops the vehicle refused.
    pub drops_refused: u64,
    /// Take-offs commanded and accepted.
    pub takeoffs: u64,
    /// Policy actions that held a NaN or infinity (sent as zero).
    pub non_finite_actions: u64,
    /// Times the vehicle went silent and was brought up again.
    pub link_losses: u64,
    /// Neighbour memories received over the radio.
    pub radio_heard: u64,
    /// Memories this agent put on the radio.
    pub radio_sent: u64,
}

/// The agent core of one drone.
#[derive(Debug, Clone)]
pub struct AgentCore {
    cfg: AgentConfig,
    /// What the agent knows of its vehicle.
    pub telemetry: Telemetry,
    builder: ObservationBuilder,
    phase: Phase,
    configured: bool,
    last_try_ms: Option<u32>,
    frame_ms: Option<u32>,
    answered_ms: Option<u32>,
    seed_belief: bool,
    inbox: Vec<[f32; 3]>,
    /// The memory slot: the last saved location, m, ENU.
    pub memory_enu_m: Option<[f32; 3]>,
    /// Frames until the next companion heartbeat.
    heartbeat_in: u32,
    /// PX4: climbing to the take-off height in OFFBOARD.
    climbing: bool,
    /// What it did.
    pub stats: AgentStats,
}

impl AgentCore {
    /// A core for `cfg.sysid`, waiting for its heartbeat.
    pub fn new(cfg: AgentConfig) -> Self {
        AgentCore {
            telemetry: Telemetry::new(cfg.sysid),
            cfg,
            builder: ObservationBuilder::new(cfg.area_centre),
            phase: Phase::Connecting,
            configured: false,
            last_try_ms: None,
            frame_ms: None,
            answered_ms: None,
            seed_belief: true,
            inbox: Vec::new(),
            memory_enu_m: None,
            heartbeat_in: 0,
            climbing: false,
            stats: AgentStats::default(),
        }
    }

    /// The phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The configuration.
    pub fn config(&self) -> &AgentConfig {
        &self.cfg
    }

    /// Applies one message from the vehicle; true when it is a new telemetry frame, which the
    /// caller answers with [`Self::step`].
    pub fn on_message(&mut self, header: &MavHeader, msg: &MavMessage) -> bool {
        if let MavMessage::COMMAND_ACK(a) = msg {
            if header.system_id == u32::from(self.cfg.sysid) {
                self.on_ack(a.command, a.result);
            }
        }
        let changed = self.telemetry.apply(header, msg);
        if changed.heartbeat && self.phase == Phase::Connecting {
            self.phase = Phase::BringUp;
        }
        if changed.position {
            self.stats.frames += 1;
            self.frame_ms = Some(self.telemetry.time_boot_ms);
        }
        changed.position
    }

    fn on_ack(&mut self, cmd: MavCmd, result: MavResult) {
        let ok = result == MavResult::MAV_RESULT_ACCEPTED;
        match cmd {
            MavCmd::MAV_CMD_DO_GRIPPER if ok => self.seed_belief = false,
            MavCmd::MAV_CMD_DO_GRIPPER => self.stats.drops_refused += 1,
            MavCmd::MAV_CMD_NAV_TAKEOFF if ok => self.stats.takeoffs += 1,
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL if ok => self.configured = true,
            _ => {}
        }
    }

    /// The vehicle went silent: forget what it said and wait for it to talk again, then bring
    /// it up afresh (a rebooted autopilot has forgotten the stream rates; one still flying in
    /// the right mode and armed is taken over in the air, without a new take-off). The
    /// memory slot and the counters survive.
    pub fn link_lost(&mut self) {
        self.telemetry = Telemetry::new(self.cfg.sysid);
        self.builder.reset();
        self.phase = Phase::Connecting;
        self.configured = false;
        self.last_try_ms = None;
        self.frame_ms = None;
        self.answered_ms = None;
        self.inbox.clear();
        self.stats.link_losses += 1;
    }

    /// The vehicle's position in the area's ENU frame, m, once it has reported one and its
    /// EKF origin.
    pub fn position_enu(&self) -> Option<[f32; 3]> {
        position_in_area(&self.telemetry, &self.cfg.area_centre)
            .ok()
            .map(|e| e.map(|v| v as f32))
    }

    /// Replaces the radio inbox with what the radio heard this step (neighbour memories).
    pub fn set_inbox(&mut self, payloads: &[RadioPayload]) {
        self.stats.radio_heard += payloads.len() as u64;
        self.inbox.clear();
        self.inbox.extend(payloads.iter().filter_map(|p| match p {
            RadioPayload::Neighbour(v) | RadioPayload::Memory(v) => Some(*v),
            RadioPayload::Position(_) => None,
        }));
    }

    /// The observation of the current frame, when the policy is flying; `None` during
    /// bring-up (and `Err` when telemetry is still missing).
    pub fn observe(&mut self) -> Option<Result<Observation, NotReady>> {
        if self.phase != Phase::Flying
            || self.frame_ms.is_none()
            || self.answered_ms == self.frame_ms
        {
            return None;
        }
        Some(
            self.builder
                .build(&self.telemetry, &self.inbox, self.seed_belief),
        )
    }

    /// Answers the current frame: bring-up commands or the policy's `action` as messages for
    /// the vehicle (`out`) and for the radio (`radio`). Call once per frame; a second call
    /// for the same frame sends nothing.
    pub fn step(
        &mut self,
        action: Option<&PolicyAction>,
        out: &mut Vec<MavMessage>,
        radio: &mut Vec<RadioPayload>,
    ) {
        let Some(ms) = self.frame_ms else { return };
        if self.answered_ms == Some(ms) {
            return;
        }
        self.answered_ms = Some(ms);
        if self.heartbeat_in == 0 {
            // About once a second at 10 Hz: the autopilot's GCS failsafe watches for it.
            out.push(vocab::companion_heartbeat());
            self.heartbeat_in = HEARTBEAT_EVERY_FRAMES;
        }
        self.heartbeat_in -= 1;
        let sys = self.cfg.sysid;
        let t = &self.telemetry;
        let landed = t.landed == Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND);
        let taking_off = t.landed == Some(MavLandedState::MAV_LANDED_STATE_TAKEOFF);
        let flying = t.landed == Some(MavLandedState::MAV_LANDED_STATE_IN_AIR);
        let in_mode = self.cfg.autopilot.is_external_control(t.custom_mode);
        let px4 = self.cfg.autopilot == Autopilot::Px4;
        // PX4 has no take-off in OFFBOARD: the agent climbs to the height itself.
        let at_height = !px4
            || t.agl_m
                .is_some_and(|h| h >= self.cfg.takeoff_alt_m - TAKEOFF_DONE_M);

        // Phase changes.
        match self.phase {
            Phase::Connecting => {}
            Phase::BringUp
                if flying
                    && in_mode
                    && t.armed
                    && at_height
                    && self.configured
                    && t.ekf_origin.is_some() =>
            {
                self.phase = Phase::Flying;
                self.builder.reset();
            }
            Phase::Flying if landed || !t.armed => {
                self.phase = Phase::BringUp;
                self.last_try_ms = None; // Take off again at once.
            }
            _ => {}
        }

        let mut setpoint = Setpoint::default();
        if self.phase != Phase::BringUp || !t.armed {
            self.climbing = false;
        }
        if self.phase == Phase::Flying {
            if let Some(a) = action {
                self.stats.decisions += 1;
                if a.continuous.iter().any(|v| !v.is_finite()) {
                    self.stats.non_finite_actions += 1;
                }
                setpoint = a.setpoint(&self.cfg.scale);
                if a.drop_seed && self.seed_belief_now() {
                    out.push(DropSeed.to_message(sys));
                    self.stats.drops += 1;
                }
                if a.save_location {
                    if let Some(loc) = self.position_enu() {
                        self.memory_enu_m = Some(loc);
                        radio.push(RadioPayload::Memory(loc));
                        self.stats.radio_sent += 1;
                    }
                }
            }
        } else if self.phase == Phase::BringUp && px4 && in_mode && t.armed && !at_height {
            // PX4's take-off: climb in OFFBOARD, straight up, every frame.
            if landed && !self.climbing {
                self.stats.takeoffs += 1;
                self.seed_belief = t.has_seed.unwrap_or(true);
            }
            self.climbing = true;
            setpoint.climb_m_s = PX4_TAKEOFF_CLIMB_M_S;
        } else if self.phase == Phase::BringUp
            && self
                .last_try_ms
                .is_none_or(|l| ms.wrapping_sub(l) >= RETRY_MS)
        {
            self.last_try_ms = Some(ms);
            if !self.configured {
                let us = self.cfg.decision_ms as f32 * 1000.0;
                for id in DECISION_STREAMS {
                    out.push(vocab::set_message_interval(sys, *id, us));
                }
                out.push(vocab::set_message_interval(
                    sys,
                    MSG_HOME_POSITION,
                    HOME_INTERVAL_US as f32,
                ));
            }
            if t.ekf_origin.is_none() {
                // Announced once, at power-up: an agent that came later asks.
                out.push(vocab::request_message(sys, GPS_GLOBAL_ORIGIN_DATA::ID));
            }
            if !in_mode {
                out.push(self.cfg.autopilot.set_external_control(sys));
            } else if !t.armed && landed {
                out.push(vocab::arm(sys, true));
            } else if t.armed && landed && !taking_off && !px4 {
                out.push(vocab::takeoff(sys, self.cfg.takeoff_alt_m));
                self.seed_belief = t.has_seed.unwrap_or(true);
            }
        }
        // The lockstep answer, always: ignored by the vehicle until it flies.
        out.push(setpoint.to_message(sys, ms));
    }

    fn seed_belief_now(&self) -> bool {
        self.telemetry.has_seed.unwrap_or(self.seed_belief)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use reforest_bridge::dialect::{
        COMMAND_ACK_DATA, EXTENDED_SYS_STATE_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA,
        MavModeFlag, MavVtolState,
    };

    const VEHICLE: MavHeader = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };

    fn frame(core: &mut AgentCore, ms: u32) -> bool {
        core.on_message(
            &VEHICLE,
            &MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: ms,
                ..Default::default()
            }),
        )
    }

    fn heartbeat(core: &mut AgentCore, mode: u32, armed: bool) {
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        core.on_message(
            &VEHICLE,
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: mode,
                base_mode: base,
                ..Default::default()
            }),
        );
    }

    /// GPS_GLOBAL_ORIGIN at the area's centre.
    fn origin(core: &mut AgentCore) {
        let (latitude, longitude, altitude) = GeoOrigin::default().to_global_int([0.0; 3]);
        core.on_message(
            &VEHICLE,
            &MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                latitude,
                longitude,
                altitude,
            }),
        );
    }

    fn landed(core: &mut AgentCore, state: MavLandedState) {
        core.on_message(
            &VEHICLE,
            &MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
                landed_state: state,
            }),
        );
    }

    fn commands(out: &[MavMessage]) -> Vec<MavCmd> {
        out.iter()
            .filter_map(|m| {
                if let MavMessage::COMMAND_LONG(c) = m {
                    Some(c.command)
                } else {
                    None
                }
            })
            .collect()
    }

    #[test]
    fn bring_up_sequence_then_flying() {
        let mut core = AgentCore::new(AgentConfig::new(1));
        let (mut out, mut radio) = (Vec::new(), Vec::new());
        assert!(frame(&mut core, 100));
        core.step(None, &mut out, &mut radio);
        assert_eq!(core.phase(), Phase::Connecting);
        assert!(
            matches!(
                out.as_slice(),
                [
                    MavMessage::HEARTBEAT(_),
                    MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)
                ]
            ),
            "before the vehicle's heartbeat: only our heartbeat and the lockstep answer: {out:?}"
        );
        heartbeat(&mut core, 0, false);
        landed(&mut core, MavLandedState::MAV_LANDED_STATE_ON_GROUND);
        origin(&mut core);
        out.clear();
        frame(&mut core, 200);
        core.step(None, &mut out, &mut radio);
        let cmds = commands(&out);
        assert_eq!(
            cmds.iter()
                .filter(|c| **c == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)
                .count(),
            DECISION_STREAMS.len() + 1
        );
        assert!(cmds.contains(&MavCmd::MAV_CMD_DO_SET_MODE));
        // Retried no faster than once a second.
        out.clear();
        frame(&mut core, 300);
        core.step(None, &mut out, &mut radio);
        assert!(commands(&out).is_empty());
        core.on_message(
            &VEHICLE,
            &MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                result: MavResult::MAV_RESULT_ACCEPTED,
            }),
        );
        heartbeat(&mut core, 4, false);
        out.clear();
        frame(&mut core, 1300);
        core.step(None, &mut out, &mut radio);
        assert_eq!(commands(&out), vec![MavCmd::MAV_CMD_COMPONENT_ARM_DISARM]);
        heartbeat(&mut core, 4, true);
        out.clear();
        frame(&mut core, 2300);
        core.step(None, &mut out, &mut radio);
        assert_eq!(commands(&out), vec![MavCmd::MAV_CMD_NAV_TAKEOFF]);
        landed(&mut core, MavLandedState::MAV_LANDED_STATE_IN_AIR);
        frame(&mut core, 2400);
        out.clear();
        core.step(None, &mut out, &mut radio);
        assert_eq!(core.phase(), Phase::Flying);
        // Flying: one decision per frame, the setpoint stamped with the frame.
        frame(&mut core, 2500);
        assert!(core.observe().is_some(), "a decision is due");
        out.clear();
        let a = PolicyAction {
            continuous: [1.0, f32::NAN, 0.0],
            drop_seed: true,
            save_location: false,
        };
        core.step(Some(&a), &mut out, &mut radio);
        assert_eq!(commands(&out), vec![MavCmd::MAV_CMD_DO_GRIPPER]);
        let sp = out
            .iter()
            .find_map(|m| {
                if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) = m {
                    Some(s.clone())
                } else {
                    None
                }
            })
            .expect("setpoint");
        assert_eq!(
            (sp.time_boot_ms, sp.vx, sp.yaw_rate),
            (2500, 10.0, 0.0),
            "stamped, scaled, NaN as 0"
        );
        assert_eq!(core.stats.non_finite_actions, 1);
        assert!(
            core.observe().is_none(),
            "answered: no second decision for the same frame"
        );
        // Landed again (serviced at the station): back to bring-up, which takes off again.
        landed(&mut core, MavLandedState::MAV_LANDED_STATE_ON_GROUND);
        frame(&mut core, 2600);
        out.clear();
        core.step(None, &mut out, &mut radio);
        assert_eq!(core.phase(), Phase::BringUp);
        assert_eq!(commands(&out), vec![MavCmd::MAV_CMD_NAV_TAKEOFF]);
    }

    #[test]
    fn after_a_link_loss_the_vehicle_is_brought_up_again_and_taken_over_in_the_air() {
        let mut core = AgentCore::new(AgentConfig::new(1));
        let (mut out, mut radio) = (Vec::new(), Vec::new());
        // Flying: GUIDED, armed, in the air, streams configured.
        heartbeat(&mut core, 4, true);
        landed(&mut core, MavLandedState::MAV_LANDED_STATE_IN_AIR);
        origin(&mut core);
        core.on_message(
            &VEHICLE,
            &MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                result: MavResult::MAV_RESULT_ACCEPTED,
            }),
        );
        frame(&mut core, 100);
        core.step(None, &mut out, &mut radio);
        assert_eq!(core.phase(), Phase::Flying);
        core.memory_enu_m = Some([1.0, 2.0, 3.0]);

        core.link_lost();
        assert_eq!(core.phase(), Phase::Connecting);
        assert_eq!(core.stats.link_losses, 1);
        assert!(
            core.telemetry.pos_ned_m.is_none(),
            "stale telemetry is dropped"
        );
        assert_eq!(
            core.memory_enu_m,
            Some([1.0, 2.0, 3.0]),
            "the memory survives"
        );

        // The vehicle talks again (it rebooted its streams but is still flying).
        heartbeat(&mut core, 4, true);
        landed(&mut core, MavLandedState::MAV_LANDED_STATE_IN_AIR);
        out.clear();
        frame(&mut core, 5000);
        core.step(None, &mut out, &mut radio);
        let cmds = commands(&out);
        assert!(
            cmds.contains(&MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL),
            "streams are requested again: {cmds:?}"
        );
        assert!(
            cmds.contains(&MavCmd::MAV_CMD_REQUEST_MESSAGE),
            "the EKF origin, forgotten with the rest, is asked for again: {cmds:?}"
        );
        assert!(
            !cmds.contains(&MavCmd::MAV_CMD_NAV_TAKEOFF),
            "no take-off in the air"
        );
        assert!(
            !cmds.contains(&MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
            "already armed"
        );
        assert_eq!(
            core.phase(),
            Phase::BringUp,
            "flying needs the streams back"
        );
        core.on_message(
            &VEHICLE,
            &MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                result: MavResult::MAV_RESULT_ACCEPTED,
            }),
        );
        origin(&mut core);
        out.clear();
        frame(&mut core, 5100);
        core.step(None, &mut out, &mut radio);
        assert_eq!(core.phase(), Phase::Flying);
        assert!(commands(&out).is_empty(), "{:?}", commands(&out));
    }
}
