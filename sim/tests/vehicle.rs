//! The vehicle core against the env, no sockets: ArduCopter behaviour, step by step.

// ArduPilot still serves MISSION_ITEM, GET_HOME_POSITION and the _INT frames, and dronekit,
// MAVProxy and older ground stations still send them.
#![allow(deprecated)]

use mavlink::MavHeader;
use reforest_bridge::dialect::{
    COMMAND_ACK_DATA, HEARTBEAT_DATA, MISSION_REQUEST_LIST_DATA, MavCmd, MavMessage, MavResult,
    MavType, PARAM_REQUEST_LIST_DATA, PARAM_SET_DATA,
};
use reforest_bridge::vocab::px4_custom_mode;
use reforest_bridge::vocab::{self, DropSeed, Setpoint};
use reforest_bridge::{Autopilot, CopterMode, SimTime};
use reforest_sim::fleet::Fleet;
use reforest_sim::vehicle::{Outgoing, Vehicle};
use reforest_sim::world::config::{ScenarioConfig, WorldConfig};
use reforest_sim::world::env::Env;

/// One vehicle over a one-drone env, on the fleet stepper the server drives.
struct Rig {
    fleet: Fleet,
    out: Vec<Outgoing>,
    /// Who the rig's messages come from (the ground station unless a test says otherwise).
    from: MavHeader,
}

const GCS: MavHeader = vocab::GROUND_STATION;

impl Rig {
    fn new() -> Rig {
        Rig::with(|_| {})
    }

    /// A rig whose scenario `change` edits (respawn stays off).
    fn with(change: impl FnOnce(&mut ScenarioConfig)) -> Rig {
        Rig::as_autopilot(Autopilot::ArduPilot, change)
    }

    /// A rig whose vehicle presents itself as PX4.
    fn px4() -> Rig {
        Rig::as_autopilot(Autopilot::Px4, |_| {})
    }

    fn as_autopilot(autopilot: Autopilot, change: impl FnOnce(&mut ScenarioConfig)) -> Rig {
        let mut cfg = ScenarioConfig::of(WorldConfig::new(4, 3, 2.0), 1);
        cfg.episode.respawn = false;
        change(&mut cfg);
        let env = Env::new(cfg).expect("env");
        Rig {
            fleet: Fleet::powered_up_as(autopilot, env, Default::default(), 0),
            out: Vec::new(),
            from: GCS,
        }
    }

    fn env(&self) -> &Env {
        self.fleet.env()
    }

    fn vehicle(&self) -> &Vehicle {
        &self.fleet.vehicles()[0]
    }

    fn now(&self) -> SimTime {
        self.fleet.now()
    }

    fn send(&mut self, msg: MavMessage) {
        let from = self.from;
        self.fleet.handle(0, &from, &msg, &mut self.out);
    }

    /// Sends a command and returns its ACK result.
    /// PARAM_SET of `name` to `value` on vehicle 1.
    fn set_param(&mut self, name: &str, value: f32) {
        self.send(MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
            ..Default::default()
        }));
    }

    fn command(&mut self, msg: MavMessage) -> MavResult {
        self.out.clear();
        self.send(msg);
        self.out
            .iter()
            .find_map(|o| match &o.msg {
                MavMessage::COMMAND_ACK(COMMAND_ACK_DATA { result, .. }) => Some(*result),
                _ => None,
            })
            .expect("every command is acknowledged")
    }

    fn step(&mut self) {
        let mut events = Vec::new();
        let out = &mut self.out;
        self.fleet.step(&mut events, |_, _, _, e| out.append(e));
        self.fleet.report(0, &mut self.out);
    }

    fn steps(&mut self, n: usize) {
        for _ in 0..n {
            self.step();
        }
    }

    fn agl(&self) -> f64 {
        self.env().drones()[0].agl_m
    }

    fn heartbeat(&mut self) {
        self.send(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            ..Default::default()
        }));
    }

    fn texts(&self) -> Vec<String> {
        self.out
            .iter()
            .filter_map(|o| match &o.msg {
                MavMessage::STATUSTEXT(t) => Some(
                    t.text
                        .to_str()
                        .unwrap_or("")
                        .trim_end_matches('\0')
                        .to_string(),
                ),
                _ => None,
            })
            .collect()
    }

    /// Arm in GUIDED and take off to `alt` m, with the rig's heartbeats.
    fn airborne(&mut self, alt: f32) {
        self.take_off(alt, true);
    }

    /// Arm in GUIDED and take off to `alt` m, sending no heartbeat.
    fn airborne_without_heartbeats(&mut self, alt: f32) {
        self.take_off(alt, false);
    }

    fn take_off(&mut self, alt: f32, heartbeats: bool) {
        assert_eq!(
            self.command(vocab::Autopilot::ArduPilot.set_external_control(1)),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(
            self.command(vocab::arm(1, true)),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(
            self.command(vocab::takeoff(1, alt)),
            MavResult::MAV_RESULT_ACCEPTED
        );
        for _ in 0..300 {
            if heartbeats {
                self.heartbeat();
            }
            self.step();
            if (self.agl() - f64::from(alt)).abs() < 0.25
                && self.env().drones()[0].flight.vel_enu_m_s.norm() < 0.2
            {
                return;
            }
        }
        panic!("take-off to {alt} m did not settle: agl {}", self.agl());
    }
}

#[test]
fn takeoff_is_refused_unless_armed_landed_and_guided() {
    use MavResult::{MAV_RESULT_ACCEPTED as ACCEPTED, MAV_RESULT_FAILED as FAILED};
    let mut r = Rig::new();
    let expect = |r: &mut Rig, steps: &[(MavMessage, MavResult, &str)]| {
        for (msg, want, why) in steps {
            assert_eq!(r.command(msg.clone()), *want, "{why}");
        }
    };
    expect(
        &mut r,
        &[
            (vocab::takeoff(1, 10.0), FAILED, "disarmed, in STABILIZE"),
            (
                vocab::arm(1, true),
                ACCEPTED,
                "STABILIZE arms on the ground",
            ),
            (vocab::takeoff(1, 10.0), FAILED, "no take-off in STABILIZE"),
            (vocab::arm(1, false), ACCEPTED, "disarm on the ground"),
            (
                vocab::Autopilot::ArduPilot.set_external_control(1),
                ACCEPTED,
                "GUIDED",
            ),
            (vocab::takeoff(1, 10.0), FAILED, "not armed"),
            (vocab::arm(1, true), ACCEPTED, "armed in GUIDED"),
            (vocab::takeoff(1, -3.0), FAILED, "negative altitude"),
            (vocab::takeoff(1, 10.0), ACCEPTED, "take-off to 10 m"),
        ],
    );
    r.steps(150);
    assert!((r.agl() - 10.0).abs() < 0.5, "agl {}", r.agl());
    expect(
        &mut r,
        &[
            (vocab::takeoff(1, 20.0), FAILED, "already flying"),
            (vocab::arm(1, false), FAILED, "no disarm in the air"),
        ],
    );
}

#[test]
fn body_velocity_setpoint_flies_forward_and_times_out_into_a_hold() {
    let mut r = Rig::new();
    r.airborne(15.0);
    let start = r.env().drones()[0].flight.pos_enu_m;
    let heading = r.env().drones()[0].flight.heading_enu();
    for _ in 0..30 {
        r.heartbeat();
        let ms = r.now().as_boot_millis();
        r.send(
            Setpoint {
                forward_m_s: 5.0,
                yaw_rate_rad_s: 0.0,
                climb_m_s: 0.0,
            }
            .to_message(1, ms),
        );
        r.step();
    }
    let moved = r.env().drones()[0].flight.pos_enu_m - start;
    let along = moved.dot(&heading);
    assert!(
        along > 8.0 && along < 15.0,
        "3 s at up to 5 m/s forward: {along} m"
    );
    assert!(
        (moved - heading * along).xy().norm() < 0.5,
        "no sideways drift"
    );
    // No more setpoints: after GUID_TIMEOUT (3 s) it brakes and holds.
    for _ in 0..60 {
        r.heartbeat();
        r.step();
    }
    let p1 = r.env().drones()[0].flight.pos_enu_m;
    for _ in 0..30 {
        r.heartbeat();
        r.step();
    }
    let p2 = r.env().drones()[0].flight.pos_enu_m;
    assert!(
        (p2 - p1).norm() < 0.3,
        "holding: moved {}",
        (p2 - p1).norm()
    );
    assert_eq!(r.vehicle().mode(), CopterMode::Guided);
}

#[test]
fn gripper_drops_once_then_fails() {
    let mut r = Rig::new();
    r.airborne(10.0);
    assert_eq!(
        r.command(DropSeed.to_message(1)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(
        r.command(DropSeed.to_message(1)),
        MavResult::MAV_RESULT_FAILED,
        "already released"
    );
    r.out.clear();
    r.step();
    assert!(!r.env().drones()[0].has_seed);
    assert!(
        r.texts().iter().any(|t| t == "Seed released"),
        "{:?}",
        r.texts()
    );
    assert_eq!(r.env().counters()[0].drops, 1);
    assert_eq!(
        r.command(DropSeed.to_message(1)),
        MavResult::MAV_RESULT_FAILED,
        "no seed"
    );
}

#[test]
fn modes_table() {
    let mut r = Rig::new();
    // (custom mode, expected result)
    let table = [
        (4, MavResult::MAV_RESULT_ACCEPTED),
        (5, MavResult::MAV_RESULT_ACCEPTED),
        (17, MavResult::MAV_RESULT_ACCEPTED),
        (9, MavResult::MAV_RESULT_ACCEPTED),
        (6, MavResult::MAV_RESULT_ACCEPTED),
        (0, MavResult::MAV_RESULT_ACCEPTED),
        (2, MavResult::MAV_RESULT_ACCEPTED),
        (16, MavResult::MAV_RESULT_ACCEPTED),
        // AUTO without a mission is refused.
        (3, MavResult::MAV_RESULT_FAILED),
        (1, MavResult::MAV_RESULT_FAILED),
        (99, MavResult::MAV_RESULT_FAILED),
    ];
    for (mode, want) in table {
        let m = vocab::command(
            1,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, mode as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        assert_eq!(r.command(m), want, "mode {mode}");
    }
    assert_eq!(
        r.command(vocab::command(
            1,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [0.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        )),
        MavResult::MAV_RESULT_FAILED,
        "no custom flag"
    );
    assert_eq!(
        r.command(vocab::command(
            1,
            MavCmd::MAV_CMD_DO_FLIGHTTERMINATION,
            [1.0; 7]
        )),
        MavResult::MAV_RESULT_UNSUPPORTED
    );
}

#[test]
fn rtl_flies_home_lands_and_disarms() {
    let mut r = Rig::new();
    r.airborne(20.0);
    for _ in 0..60 {
        let ms = r.now().as_boot_millis();
        r.send(
            Setpoint {
                forward_m_s: 8.0,
                yaw_rate_rad_s: 0.0,
                climb_m_s: 0.0,
            }
            .to_message(1, ms),
        );
        r.step();
    }
    let home = r.env().world().station.pos_enu_m;
    assert!((r.env().drones()[0].flight.pos_enu_m.xy() - home.xy()).norm() > 30.0);
    assert_eq!(
        r.command(vocab::command(
            1,
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
            [0.0; 7]
        )),
        MavResult::MAV_RESULT_ACCEPTED
    );
    r.steps(900);
    let d = &r.env().drones()[0];
    assert!(d.flight.landed, "landed");
    assert!(
        (d.flight.pos_enu_m.xy() - home.xy()).norm() < 3.0,
        "at the station"
    );
    assert!(!r.vehicle().armed(), "disarmed after landing");
    assert_eq!(r.env().counters()[0].crashes, 0);
}

#[test]
fn lost_controller_heartbeat_triggers_rtl() {
    let mut r = Rig::new();
    r.heartbeat();
    r.airborne(10.0);
    r.out.clear();
    // FS_GCS_TIMEOUT is 5 s: 60 steps without a heartbeat.
    r.steps(60);
    assert_eq!(r.vehicle().mode(), CopterMode::Rtl);
    assert!(
        r.texts().iter().any(|t| t.contains("GCS Failsafe")),
        "{:?}",
        r.texts()
    );
}

/// The agent speaks for its drone: the vehicle's own system id, the onboard computer's
/// component (as `reforest agent` and a companion computer do).
const AGENT: MavHeader = MavHeader {
    system_id: 1,
    component_id: 191,
    sequence: 0,
};

#[test]
fn an_agent_on_the_vehicles_own_system_is_its_controller_and_its_loss_is_noticed() {
    let mut r = Rig::new();
    r.from = AGENT;
    r.send(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        ..Default::default()
    }));
    r.airborne(10.0);
    // The agent keeps flying it; a ground station that only watches sends heartbeats too.
    let agent_heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        ..Default::default()
    });
    let mut died = r.now();
    for k in 0..100 {
        if k % 10 == 0 {
            r.from = AGENT;
            r.send(agent_heartbeat.clone());
            died = r.now();
            r.from = GCS;
            r.heartbeat();
        }
        r.step();
    }
    assert_eq!(r.vehicle().mode(), CopterMode::Guided, "alive: no failsafe");
    // The agent died after its last heartbeat; the ground station still sends heartbeats,
    // which do not stand in for the controller's.
    r.out.clear();
    let mut rtl_at = None;
    for k in 0..1200 {
        if k % 10 == 0 {
            r.heartbeat();
        }
        r.step();
        if rtl_at.is_none() && r.vehicle().mode() == CopterMode::Rtl {
            rtl_at = Some(r.now());
        }
    }
    let rtl_at = rtl_at.expect("the GCS failsafe fired");
    let after = rtl_at.saturating_since(died).as_secs_f64();
    assert!(
        (5.0..=6.0).contains(&after),
        "RTL {after} s after the last heartbeat (FS_GCS_TIMEOUT 5 s)"
    );
    assert!(r.texts().iter().any(|t| t.contains("GCS Failsafe")));
    let d = &r.env().drones()[0];
    let home = r.env().world().station.pos_enu_m;
    assert!(d.flight.landed, "landed");
    assert!(
        (d.flight.pos_enu_m.xy() - home.xy()).norm() < 3.0,
        "at the station"
    );
}

#[test]
fn a_controller_that_sends_no_heartbeats_never_trips_the_gcs_failsafe() {
    let mut r = Rig::new();
    r.heartbeat(); // A ground station was there before...
    r.from = MavHeader {
        system_id: 200,
        component_id: 1,
        sequence: 0,
    };
    r.airborne_without_heartbeats(10.0); // ...and a script commands without heartbeats.
    r.steps(120);
    assert_eq!(r.vehicle().mode(), CopterMode::Guided);
}

#[test]
fn parameters_list_set_and_take_effect() {
    let mut r = Rig::new();
    r.out.clear();
    r.send(MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    }));
    let n = r
        .out
        .iter()
        .filter(|o| matches!(o.msg, MavMessage::PARAM_VALUE(_)))
        .count();
    assert_eq!(n, r.vehicle().params().all().len());
    // GUID_TIMEOUT = 1 s: the hold starts after 1 s, not 3.
    r.set_param("GUID_TIMEOUT", 1.0);
    assert_eq!(r.vehicle().params().get("GUID_TIMEOUT"), 1.0);
    r.set_param("GRIPPER_ENABLE", 0.0);
    assert_eq!(
        r.command(DropSeed.to_message(1)),
        MavResult::MAV_RESULT_UNSUPPORTED,
        "gripper disabled"
    );
    r.set_param("SYSID_THISMAV", 9.0);
    assert_eq!(r.vehicle().sysid(), 9);
    assert!(
        !r.vehicle().accepts(&vocab::arm(1, true)),
        "no longer system 1"
    );
    assert!(r.vehicle().accepts(&vocab::arm(9, true)));
    r.out.clear();
    r.send(MavMessage::MISSION_REQUEST_LIST(
        MISSION_REQUEST_LIST_DATA {
            target_system: 9,
            target_component: 1,
        },
    ));
    // An empty mission is home alone, item 0.
    assert!(matches!(r.out[0].msg, MavMessage::MISSION_COUNT(ref c) if c.count == 1));
}

#[test]
fn message_interval_changes_the_stream_rate() {
    let mut r = Rig::new();
    let count = |r: &Rig, id: u32| {
        r.out
            .iter()
            .filter(|o| mavlink::Message::message_id(&o.msg) == id)
            .count()
    };
    r.out.clear();
    r.steps(20);
    assert!(
        (8..=9).contains(&count(&r, 32)),
        "LOCAL_POSITION_NED at its 4 Hz default over 2 s: {}",
        count(&r, 32)
    );
    assert_eq!(
        r.command(vocab::set_message_interval(1, 32, 100_000.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    r.out.clear();
    r.steps(20);
    assert_eq!(count(&r, 32), 20, "10 Hz");
    assert_eq!(
        r.command(vocab::set_message_interval(1, 32, -1.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    r.out.clear();
    r.steps(20);
    assert_eq!(count(&r, 32), 0, "off");
    let autopilot_heartbeats = r
        .out
        .iter()
        .filter(|o| o.component == 1 && matches!(o.msg, MavMessage::HEARTBEAT(_)))
        .count();
    assert_eq!(autopilot_heartbeats, 2, "HEARTBEAT stays at 1 Hz");
    assert_eq!(
        r.command(vocab::set_message_interval(1, 9999, 1.0)),
        MavResult::MAV_RESULT_FAILED
    );
    // Camera: three messages per step from component 100.
    r.out.clear();
    r.step();
    assert_eq!(
        r.out
            .iter()
            .filter(|o| o.component == 100 && !matches!(o.msg, MavMessage::HEARTBEAT(_)))
            .count(),
        3
    );
}

#[test]
fn legacy_and_request_messages_are_served() {
    #[allow(deprecated)]
    use reforest_bridge::dialect::{
        MavDataStream, MavModeFlag, REQUEST_DATA_STREAM_DATA, SET_MODE_DATA, TIMESYNC_DATA,
    };
    let mut r = Rig::new();
    // SET_MODE (the message, as MAVProxy sends it) is acknowledged as DO_SET_MODE.
    #[allow(deprecated)]
    let set_mode = MavMessage::SET_MODE(SET_MODE_DATA {
        custom_mode: 5,
        target_system: 1,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    });
    assert_eq!(r.command(set_mode), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(r.vehicle().mode(), CopterMode::Loiter);
    // REQUEST_MESSAGE for AUTOPILOT_VERSION: accepted, then sent once.
    let req = vocab::command(
        1,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r.command(req), MavResult::MAV_RESULT_ACCEPTED);
    r.out.clear();
    r.step();
    r.step();
    let versions: Vec<u32> = r
        .out
        .iter()
        .filter_map(|o| match &o.msg {
            MavMessage::AUTOPILOT_VERSION(v) => Some(v.flight_sw_version),
            _ => None,
        })
        .collect();
    assert_eq!(versions.len(), 1, "once");
    assert_eq!(versions[0] >> 24, 4, "ArduCopter 4.x");
    let bad = vocab::command(
        1,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [12345.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r.command(bad), MavResult::MAV_RESULT_FAILED);
    // REQUEST_DATA_STREAM POSITION at 10 Hz, then stopped.
    #[allow(deprecated)]
    let rds = |rate: u16, start: u8| {
        MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
            req_message_rate: rate,
            target_system: 1,
            target_component: 1,
            req_stream_id: MavDataStream::MAV_DATA_STREAM_POSITION,
            start_stop: start,
        })
    };
    r.send(rds(10, 1));
    r.out.clear();
    r.steps(10);
    let gpi = r
        .out
        .iter()
        .filter(|o| matches!(o.msg, MavMessage::GLOBAL_POSITION_INT(_)))
        .count();
    assert_eq!(gpi, 10);
    r.send(rds(0, 0));
    r.out.clear();
    r.steps(10);
    assert_eq!(
        r.out
            .iter()
            .filter(|o| matches!(o.msg, MavMessage::GLOBAL_POSITION_INT(_)))
            .count(),
        0
    );
    // TIMESYNC requests are answered with our clock and the request's stamp.
    r.out.clear();
    r.send(MavMessage::TIMESYNC(TIMESYNC_DATA { tc1: 0, ts1: 777 }));
    assert!(
        matches!(r.out[0].msg, MavMessage::TIMESYNC(ref t) if t.ts1 == 777 && t.tc1 == r.now().as_micros() as i64 * 1000)
    );
}

#[test]
fn earth_frame_velocity_and_position_targets_fly_where_they_say() {
    use reforest_bridge::dialect::{
        MavFrame, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
    };
    let mut r = Rig::new();
    r.airborne(12.0);
    // LOCAL_NED velocity 4 m/s east, 2 s: whatever the heading, it goes east.
    let start = r.env().drones()[0].flight.pos_enu_m;
    for _ in 0..20 {
        r.heartbeat();
        r.send(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
            SET_POSITION_TARGET_LOCAL_NED_DATA {
                vy: 4.0,
                target_system: 1,
                target_component: 1,
                type_mask: PositionTargetTypemask::from_bits_truncate(0x0DC7),
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                ..Default::default()
            },
        ));
        r.step();
    }
    let d = r.env().drones()[0].flight.pos_enu_m - start;
    assert!(
        d.x > 4.0 && d.y.abs() < 1.0,
        "east {} north {} ({:?})",
        d.x,
        d.y,
        r.vehicle().stats
    );
    // Out-of-range velocity is clamped to the flight envelope, never passed through.
    for _ in 0..40 {
        r.heartbeat();
        r.send(
            Setpoint {
                forward_m_s: 500.0,
                yaw_rate_rad_s: 0.0,
                climb_m_s: 0.0,
            }
            .to_message(1, 0),
        );
        r.step();
    }
    let v = r.env().drones()[0].flight.vel_enu_m_s.xy().norm();
    assert!(v <= 10.2, "speed {v}");
    // BODY_OFFSET_NED position: 20 m ahead.
    let here = r.env().drones()[0].flight.pos_enu_m;
    let ahead = r.env().drones()[0].flight.heading_enu() * 20.0;
    r.send(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            x: 20.0,
            target_system: 1,
            target_component: 1,
            type_mask: PositionTargetTypemask::from_bits_truncate(0x0DF8),
            #[allow(deprecated)]
            coordinate_frame: MavFrame::MAV_FRAME_BODY_OFFSET_NED,
            ..Default::default()
        },
    ));
    for _ in 0..25 {
        r.heartbeat();
        r.step();
    }
    let miss = (r.env().drones()[0].flight.pos_enu_m - (here + ahead))
        .xy()
        .norm();
    assert!(
        miss < 6.0,
        "missed the point by {miss} m (it brakes from 10 m/s)"
    );
}

#[test]
fn low_battery_rtl_and_depletion_emergency() {
    let mut r = Rig::new();
    r.airborne(10.0);
    // 18 % left: below BATT_LOW_MAH (800 of 4000 mAh): RTL.
    r.fleet.env_mut().drone_mut(0).battery_units = 360;
    r.out.clear();
    r.heartbeat();
    r.step();
    assert_eq!(r.vehicle().mode(), CopterMode::Rtl);
    assert!(
        r.texts().iter().any(|t| t == "Battery low"),
        "{:?}",
        r.texts()
    );
    // Flat: the world forces it down, the vehicle reports an emergency and disarms.
    r.fleet.env_mut().drone_mut(0).battery_units = 1;
    r.out.clear();
    r.heartbeat();
    r.steps(3);
    assert!(
        r.texts().iter().any(|t| t.starts_with("Battery depleted")),
        "{:?}",
        r.texts()
    );
    r.steps(20);
    let status = r.out.iter().rev().find_map(|o| match &o.msg {
        MavMessage::HEARTBEAT(h) if o.component == 1 => Some(h.system_status),
        _ => None,
    });
    assert_eq!(
        status,
        Some(reforest_bridge::dialect::MavState::MAV_STATE_EMERGENCY)
    );
    assert!(!r.vehicle().armed());
    assert_eq!(
        r.command(vocab::arm(1, true)),
        MavResult::MAV_RESULT_FAILED,
        "a flat vehicle cannot arm"
    );
}

#[test]
fn gps_hud_ekf_and_the_origin_report_a_healthy_copter_as_arducopter_does() {
    use reforest_bridge::dialect::{EkfStatusFlags, GpsFixType, MavSysStatusSensor};
    let mut r = Rig::new();
    r.steps(12);
    let mut origins = 0;
    let (mut gps, mut hud, mut ekf, mut status, mut global) = (None, None, None, None, None);
    for o in &r.out {
        match &o.msg {
            MavMessage::GPS_RAW_INT(g) => gps = Some(g.clone()),
            MavMessage::VFR_HUD(h) => hud = Some(h.clone()),
            MavMessage::EKF_STATUS_REPORT(e) => ekf = Some(e.clone()),
            MavMessage::SYS_STATUS(s) => status = Some(s.clone()),
            MavMessage::GLOBAL_POSITION_INT(g) => global = Some(g.clone()),
            MavMessage::GPS_GLOBAL_ORIGIN(_) => origins += 1,
            _ => {}
        }
    }
    let gps = gps.expect("GPS_RAW_INT streams by default");
    assert_eq!(gps.fix_type, GpsFixType::GPS_FIX_TYPE_3D_FIX);
    assert!(gps.satellites_visible >= 12 && gps.eph <= 100, "{gps:?}");
    let global = global.expect("GLOBAL_POSITION_INT");
    assert_eq!((gps.lat, gps.lon), (global.lat, global.lon), "one position");
    let hud = hud.expect("VFR_HUD streams by default");
    assert!(
        (hud.alt - global.alt as f32 / 1000.0).abs() < 0.01,
        "{hud:?}"
    );
    assert_eq!(hud.throttle, 0, "disarmed on the ground");
    let ekf = ekf.expect("EKF_STATUS_REPORT streams by default");
    assert!(ekf.flags.contains(
        EkfStatusFlags::EKF_ATTITUDE
            | EkfStatusFlags::EKF_VELOCITY_HORIZ
            | EkfStatusFlags::EKF_POS_HORIZ_ABS
            | EkfStatusFlags::EKF_PRED_POS_HORIZ_ABS
    ));
    assert!(
        !ekf.flags
            .intersects(EkfStatusFlags::EKF_CONST_POS_MODE | EkfStatusFlags::EKF_UNINITIALIZED)
    );
    let health = status.expect("SYS_STATUS").onboard_control_sensors_health;
    assert!(health.contains(
        MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_MAG
            | MavSysStatusSensor::MAV_SYS_STATUS_AHRS
            | MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS
    ));
    assert_eq!(origins, 1, "the EKF origin is announced once at power-up");
    // And on request.
    r.out.clear();
    assert_eq!(
        r.command(vocab::command(
            1,
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [49.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0] // GPS_GLOBAL_ORIGIN
        )),
        MavResult::MAV_RESULT_ACCEPTED
    );
    r.step();
    assert!(
        r.out
            .iter()
            .any(|o| matches!(o.msg, MavMessage::GPS_GLOBAL_ORIGIN(_)))
    );
}

#[test]
#[allow(deprecated)] // MAV_CMD_REQUEST_CAMERA_INFORMATION: older ground stations still send it.
fn the_camera_component_answers_camera_information_and_acknowledges_every_command() {
    use reforest_bridge::dialect::COMMAND_LONG_DATA;
    let mut r = Rig::new();
    let to_camera = |command, param1| {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1,
            command,
            target_system: 1,
            target_component: 100,
            ..Default::default()
        })
    };
    for (command, param1) in [
        (MavCmd::MAV_CMD_REQUEST_MESSAGE, 259.0), // CAMERA_INFORMATION
        (MavCmd::MAV_CMD_REQUEST_CAMERA_INFORMATION, 1.0),
    ] {
        r.out.clear();
        r.send(to_camera(command, param1));
        let from_camera: Vec<&MavMessage> = r
            .out
            .iter()
            .filter(|o| o.component == 100)
            .map(|o| &o.msg)
            .collect();
        assert!(
            from_camera.iter().any(|m| matches!(m,
                MavMessage::COMMAND_ACK(a) if a.command == command && a.result == MavResult::MAV_RESULT_ACCEPTED)),
            "{from_camera:?}"
        );
        let info = from_camera.iter().find_map(|m| match m {
            MavMessage::CAMERA_INFORMATION(i) => Some(i),
            _ => None,
        });
        let info = info.expect("CAMERA_INFORMATION from the camera");
        assert_eq!((info.resolution_h, info.resolution_v), (16, 16));
        assert!(info.vendor_name.starts_with(b"Reforest swarm"));
    }
    r.out.clear();
    r.send(to_camera(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0));
    assert!(
        r.out.iter().any(|o| o.component == 100
            && matches!(&o.msg, MavMessage::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_UNSUPPORTED)),
        "another command to the camera is acknowledged UNSUPPORTED: {:?}",
        r.out
    );
    assert!(
        !r.vehicle().armed() && r.env().drones()[0].flight.landed,
        "and does nothing"
    );
}

// ---- Autopilot parity (issue 18): modes and arming, go-to, home, missions and AUTO. ----

use reforest_bridge::dialect::{
    COMMAND_INT_DATA, MISSION_COUNT_DATA, MISSION_ITEM_DATA, MISSION_ITEM_INT_DATA,
    MISSION_REQUEST_INT_DATA, MISSION_SET_CURRENT_DATA, MavFrame, MavMissionResult,
    SET_POSITION_TARGET_GLOBAL_INT_DATA,
};
use reforest_bridge::geo::GeoOrigin;

impl Rig {
    /// Latitude and longitude (1e-7 degrees) of a point `east`, `north` metres from the
    /// drone.
    fn lat_lon_from_drone(&self, east: f64, north: f64) -> (i32, i32) {
        let p = self.env().drones()[0].flight.pos_enu_m;
        let (lat, lon, _) = GeoOrigin::default().to_global_int([p.x + east, p.y + north, 0.0]);
        (lat, lon)
    }

    fn horizontal_to(&self, east_north: (f64, f64)) -> f64 {
        let p = self.env().drones()[0].flight.pos_enu_m;
        (p.x - east_north.0).hypot(p.y - east_north.1)
    }

    fn command_int(&mut self, command: MavCmd, p: [f32; 4], at: (i32, i32, f32)) -> MavResult {
        self.command(MavMessage::COMMAND_INT(COMMAND_INT_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            x: at.0,
            y: at.1,
            z: at.2,
            command,
            target_system: 1,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            ..Default::default()
        }))
    }

    fn mission_acks(&self) -> Vec<MavMissionResult> {
        self.out
            .iter()
            .filter_map(|o| match &o.msg {
                MavMessage::MISSION_ACK(a) => Some(a.mavtype),
                _ => None,
            })
            .collect()
    }

    /// Uploads `items` (item 0 first, as a ground station sends home) through the protocol:
    /// MISSION_COUNT, then each item the vehicle asks for. Returns the closing MISSION_ACK.
    fn upload(&mut self, items: &[MISSION_ITEM_INT_DATA]) -> MavMissionResult {
        self.out.clear();
        self.send(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: items.len() as u16,
            target_system: 1,
            target_component: 1,
        }));
        for _ in 0..=items.len() {
            if let Some(ack) = self.mission_acks().first() {
                return *ack;
            }
            let asked = self
                .out
                .iter()
                .find_map(|o| match &o.msg {
                    MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA { seq, .. }) => {
                        Some(*seq)
                    }
                    _ => None,
                })
                .expect("the vehicle asks for the next item");
            self.out.clear();
            let mut item = items[usize::from(asked)].clone();
            item.seq = asked;
            self.send(MavMessage::MISSION_ITEM_INT(item));
        }
        panic!("upload did not finish");
    }

    /// Downloads the mission (MISSION_REQUEST_LIST, then every item by MISSION_REQUEST_INT),
    /// in sequence order.
    fn download(&mut self) -> Vec<MISSION_ITEM_INT_DATA> {
        self.out.clear();
        self.send(MavMessage::MISSION_REQUEST_LIST(
            MISSION_REQUEST_LIST_DATA {
                target_system: 1,
                target_component: 1,
            },
        ));
        let count = self
            .out
            .iter()
            .find_map(|o| match &o.msg {
                MavMessage::MISSION_COUNT(c) => Some(c.count),
                _ => None,
            })
            .expect("MISSION_COUNT");
        (0..count)
            .map(|seq| {
                self.out.clear();
                self.send(MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                    seq,
                    target_system: 1,
                    target_component: 1,
                }));
                let got = self
                    .out
                    .iter()
                    .find_map(|o| match &o.msg {
                        MavMessage::MISSION_ITEM_INT(m) => Some(m.clone()),
                        _ => None,
                    })
                    .expect("MISSION_ITEM_INT");
                assert_eq!(got.seq, seq);
                got
            })
            .collect()
    }

    /// Steps until the vehicle disarms or `n` steps have passed, with the GCS's heartbeat, and
    /// returns the MISSION_ITEM_REACHED and the changes of MISSION_CURRENT on the way.
    fn fly_mission(&mut self, n: usize, mut each: impl FnMut(&Rig)) -> (Vec<u16>, Vec<u16>) {
        let (mut reached, mut currents) = (Vec::new(), Vec::new());
        for _ in 0..n {
            self.out.clear();
            self.heartbeat();
            self.step();
            for o in &self.out {
                match &o.msg {
                    MavMessage::MISSION_ITEM_REACHED(m) => reached.push(m.seq),
                    MavMessage::MISSION_CURRENT(m) if currents.last() != Some(&m.seq) => {
                        currents.push(m.seq)
                    }
                    _ => {}
                }
            }
            each(self);
            if !self.vehicle().armed() {
                break;
            }
        }
        (reached, currents)
    }

    fn recharge(&mut self) {
        self.fleet.env_mut().drone_mut(0).battery_units =
            reforest_sim::world::env::BATTERY_FULL_UNITS;
    }

    fn statustexts_contain(&self, needle: &str) -> bool {
        self.texts().iter().any(|t| t.contains(needle))
    }
}

fn item(command: MavCmd, params: [f32; 4], at: (i32, i32, f32)) -> MISSION_ITEM_INT_DATA {
    MISSION_ITEM_INT_DATA {
        param1: params[0],
        param2: params[1],
        param3: params[2],
        param4: params[3],
        x: at.0,
        y: at.1,
        z: at.2,
        command,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        autocontinue: 1,
        ..Default::default()
    }
}

#[test]
fn arming_follows_arducopter_mode_rules_and_says_why_it_refuses() {
    use MavResult::{MAV_RESULT_ACCEPTED as ACCEPTED, MAV_RESULT_FAILED as FAILED};
    let mut r = Rig::new();
    let set = |mode: f32| {
        vocab::command(
            1,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, mode, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    };
    for (mode, name, armable) in [
        (0.0, "STABILIZE", true),
        (2.0, "ALT_HOLD", true),
        (4.0, "GUIDED", true),
        (5.0, "LOITER", true),
        (16.0, "POSHOLD", true),
        (6.0, "RTL", false),
        (9.0, "LAND", false),
        (17.0, "BRAKE", false),
    ] {
        assert_eq!(r.command(set(mode)), ACCEPTED, "{name}");
        let got = r.command(vocab::arm(1, true));
        if armable {
            assert_eq!(got, ACCEPTED, "{name} arms on the ground");
            assert_eq!(r.command(vocab::arm(1, false)), ACCEPTED);
        } else {
            assert_eq!(got, FAILED, "{name} does not arm");
            let want = format!("Arm: {name} mode not armable");
            assert!(r.statustexts_contain(&want), "{:?}", r.texts());
        }
    }
    // The force code arms past the mode check, as ArduPilot's 2989.
    let forced = vocab::command(
        1,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 2989.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r.command(forced), ACCEPTED, "forced in BRAKE");
    assert!(r.vehicle().armed());
    assert_eq!(r.command(vocab::arm(1, false)), ACCEPTED);
    // A flat battery is refused whatever the mode, with ArduPilot's PreArm text.
    assert_eq!(r.command(set(0.0)), ACCEPTED);
    r.fleet.env_mut().drone_mut(0).battery_units = 0;
    assert_eq!(r.command(vocab::arm(1, true)), FAILED);
    assert!(
        r.statustexts_contain("PreArm: Battery 1"),
        "{:?}",
        r.texts()
    );
}

#[test]
fn alt_hold_and_poshold_hold_and_loiter_takes_off_on_command() {
    let mut r = Rig::new();
    r.airborne(12.0);
    let set = |mode: f32| {
        vocab::command(
            1,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, mode, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    };
    for mode in [2.0, 16.0] {
        assert_eq!(r.command(set(mode)), MavResult::MAV_RESULT_ACCEPTED);
        let before = r.env().drones()[0].flight.pos_enu_m;
        for _ in 0..40 {
            r.heartbeat();
            r.step();
        }
        let after = r.env().drones()[0].flight.pos_enu_m;
        assert!(
            (after - before).norm() < 0.5,
            "mode {mode}: {before} -> {after}"
        );
    }
    // LOITER takes off with NAV_TAKEOFF, as ArduCopter's user take-off.
    let mut r = Rig::new();
    assert_eq!(r.command(set(5.0)), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(
        r.command(vocab::arm(1, true)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(
        r.command(vocab::takeoff(1, 8.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    r.steps(200);
    assert!((r.agl() - 8.0).abs() < 0.5, "agl {}", r.agl());
}

#[test]
fn go_to_a_location_by_reposition_mission_item_and_global_setpoint() {
    let mut r = Rig::new();
    // Not in the air: refused.
    let (lat, lon) = r.lat_lon_from_drone(40.0, 0.0);
    assert_eq!(
        r.command_int(
            MavCmd::MAV_CMD_DO_REPOSITION,
            [-1.0, 1.0, 0.0, f32::NAN],
            (lat, lon, 10.0)
        ),
        MavResult::MAV_RESULT_FAILED
    );
    r.airborne(10.0);
    let start = r.env().drones()[0].flight.pos_enu_m;
    // Out of GUIDED without the change-mode flag: denied.
    assert_eq!(
        r.command(vocab::command(
            1,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        )),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(
        r.command_int(
            MavCmd::MAV_CMD_DO_REPOSITION,
            [-1.0, 0.0, 0.0, f32::NAN],
            (lat, lon, 15.0)
        ),
        MavResult::MAV_RESULT_DENIED
    );
    // With it (MAVSDK's goto_location, QGroundControl's "go to location"): GUIDED, and there.
    assert_eq!(
        r.command_int(
            MavCmd::MAV_CMD_DO_REPOSITION,
            [-1.0, 1.0, 0.0, f32::NAN],
            (lat, lon, 15.0)
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(r.vehicle().mode(), CopterMode::Guided);
    for _ in 0..300 {
        r.heartbeat();
        r.step();
    }
    let target = (start.x + 40.0, start.y);
    assert!(
        r.horizontal_to(target) < 2.0,
        "{} m off",
        r.horizontal_to(target)
    );
    let home_z = r.env().world().station.pos_enu_m.z;
    let z = r.env().drones()[0].flight.pos_enu_m.z;
    assert!(
        (z - (home_z + 15.0)).abs() < 1.0,
        "15 m above home: z {z}, home {home_z}"
    );

    // MISSION_ITEM current = 2 (dronekit's simple_goto), floats in degrees.
    let (lat2, lon2) = r.lat_lon_from_drone(0.0, -30.0);
    let p = r.env().drones()[0].flight.pos_enu_m;
    r.out.clear();
    r.send(MavMessage::MISSION_ITEM(MISSION_ITEM_DATA {
        x: (f64::from(lat2) * 1e-7) as f32,
        y: (f64::from(lon2) * 1e-7) as f32,
        z: 15.0,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        current: 2,
        ..Default::default()
    }));
    assert_eq!(
        r.mission_acks(),
        vec![MavMissionResult::MAV_MISSION_ACCEPTED]
    );
    for _ in 0..300 {
        r.heartbeat();
        r.step();
    }
    // A float latitude carries about a metre.
    assert!(
        r.horizontal_to((p.x, p.y - 30.0)) < 2.5,
        "{} m off",
        r.horizontal_to((p.x, p.y - 30.0))
    );

    // SET_POSITION_TARGET_GLOBAL_INT, position only (on a fresh battery: the low-battery
    // RTL would come first).
    r.recharge();
    let (lat3, lon3) = r.lat_lon_from_drone(-25.0, 10.0);
    let p = r.env().drones()[0].flight.pos_enu_m;
    r.send(MavMessage::SET_POSITION_TARGET_GLOBAL_INT(
        SET_POSITION_TARGET_GLOBAL_INT_DATA {
            lat_int: lat3,
            lon_int: lon3,
            alt: 12.0,
            type_mask: reforest_bridge::dialect::PositionTargetTypemask::from_bits_truncate(0x0DF8),
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            ..Default::default()
        },
    ));
    for _ in 0..300 {
        r.heartbeat();
        r.step();
    }
    let off = r.horizontal_to((p.x - 25.0, p.y + 10.0));
    assert!(off < 1.0, "{off} m off; {:?}", r.vehicle().stats);
}

#[test]
fn change_speed_condition_yaw_and_home_commands() {
    let mut r = Rig::new();
    r.airborne(10.0);
    // DO_CHANGE_SPEED to 3 m/s: a 60 m go-to never goes faster.
    assert_eq!(
        r.command(vocab::command(
            1,
            MavCmd::MAV_CMD_DO_CHANGE_SPEED,
            [1.0, 3.0, -1.0, 0.0, 0.0, 0.0, 0.0]
        )),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let (lat, lon) = r.lat_lon_from_drone(60.0, 0.0);
    assert_eq!(
        r.command_int(
            MavCmd::MAV_CMD_DO_REPOSITION,
            [-1.0, 0.0, 0.0, f32::NAN],
            (lat, lon, 10.0)
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let mut top = 0.0f64;
    for _ in 0..100 {
        r.heartbeat();
        r.step();
        top = top.max(r.env().drones()[0].flight.vel_enu_m_s.xy().norm());
    }
    assert!(top > 2.5 && top < 3.2, "top speed {top}");
    assert_eq!(
        r.command(vocab::command(
            1,
            MavCmd::MAV_CMD_DO_CHANGE_SPEED,
            [1.0, -7.0, -1.0, 0.0, 0.0, 0.0, 0.0]
        )),
        MavResult::MAV_RESULT_FAILED,
        "a negative speed"
    );
    // CONDITION_YAW to 90 degrees (east), absolute.
    for _ in 0..200 {
        r.heartbeat();
        r.step();
    }
    assert_eq!(
        r.command(vocab::command(
            1,
            MavCmd::MAV_CMD_CONDITION_YAW,
            [90.0, 30.0, 1.0, 0.0, 0.0, 0.0, 0.0]
        )),
        MavResult::MAV_RESULT_ACCEPTED
    );
    for _ in 0..100 {
        r.heartbeat();
        r.step();
    }
    let yaw = r.env().drones()[0].flight.yaw_rad.to_degrees();
    assert!((yaw - 90.0).abs() < 2.0, "heading {yaw}");
    // GET_HOME_POSITION answers HOME_POSITION at the station.
    assert_eq!(
        r.command(vocab::command(
            1,
            MavCmd::MAV_CMD_GET_HOME_POSITION,
            [0.0; 7]
        )),
        MavResult::MAV_RESULT_ACCEPTED
    );
    r.step();
    let station = r.env().world().station.pos_enu_m;
    let (slat, slon, _) = GeoOrigin::default().to_global_int([station.x, station.y, station.z]);
    let home = r
        .out
        .iter()
        .find_map(|o| match &o.msg {
            MavMessage::HOME_POSITION(h) => Some((h.latitude, h.longitude)),
            _ => None,
        })
        .expect("HOME_POSITION");
    assert_eq!(home, (slat, slon));
    // DO_SET_HOME to here (param 1 = 1): RTL comes back here, not to the station.
    let here = r.env().drones()[0].flight.pos_enu_m;
    assert_eq!(
        r.command(vocab::command(
            1,
            MavCmd::MAV_CMD_DO_SET_HOME,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        )),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let (lat, lon) = r.lat_lon_from_drone(0.0, 30.0);
    assert_eq!(
        r.command_int(
            MavCmd::MAV_CMD_DO_REPOSITION,
            [-1.0, 0.0, 0.0, f32::NAN],
            (lat, lon, 10.0)
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    for _ in 0..150 {
        r.heartbeat();
        r.step();
    }
    assert_eq!(
        r.command(vocab::command(
            1,
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
            [0.0; 7]
        )),
        MavResult::MAV_RESULT_ACCEPTED
    );
    for _ in 0..600 {
        r.heartbeat();
        r.step();
        if !r.vehicle().armed() {
            break;
        }
    }
    assert!(!r.vehicle().armed(), "landed and disarmed");
    assert!(
        r.horizontal_to((here.x, here.y)) < 1.5,
        "{} m from the new home",
        r.horizontal_to((here.x, here.y))
    );
}

#[test]
fn a_mission_uploads_downloads_with_home_as_item_0_and_flies_in_auto() {
    let mut r = Rig::new();
    let home = (0, 0, 0.0);
    let wp1 = r.lat_lon_from_drone(30.0, 0.0);
    let wp2 = r.lat_lon_from_drone(30.0, 30.0);
    let items = [
        item(MavCmd::MAV_CMD_NAV_WAYPOINT, [0.0; 4], home),
        item(MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 4], (0, 0, 10.0)),
        item(
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            [2.0, 0.0, 0.0, 0.0],
            (wp1.0, wp1.1, 12.0),
        ),
        item(
            MavCmd::MAV_CMD_DO_GRIPPER,
            [1.0, 0.0, 0.0, 0.0],
            (0, 0, 0.0),
        ),
        item(MavCmd::MAV_CMD_NAV_WAYPOINT, [0.0; 4], (wp2.0, wp2.1, 12.0)),
        item(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0; 4], (0, 0, 0.0)),
    ];
    assert_eq!(r.upload(&items), MavMissionResult::MAV_MISSION_ACCEPTED);

    // Download: the count with home, item 0 at the station, the rest as sent.
    let got = r.download();
    assert_eq!(got.len(), 6);
    let station = r.env().world().station.pos_enu_m;
    let (slat, slon, _) = GeoOrigin::default().to_global_int([station.x, station.y, station.z]);
    assert_eq!((got[0].x, got[0].y), (slat, slon), "home is item 0");
    for (got, want) in got.iter().zip(&items).skip(1) {
        assert_eq!(
            (got.command, got.x, got.y, got.z),
            (want.command, want.x, want.y, want.z)
        );
    }
    r.out.clear();
    r.send(MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
        seq: 9,
        target_system: 1,
        target_component: 1,
    }));
    assert_eq!(
        r.mission_acks(),
        vec![MavMissionResult::MAV_MISSION_INVALID_SEQUENCE]
    );

    // Arm in GUIDED, then AUTO flies the mission from the ground.
    assert_eq!(
        r.command(vocab::Autopilot::ArduPilot.set_external_control(1)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(
        r.command(vocab::arm(1, true)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let auto = vocab::command(
        1,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r.command(auto), MavResult::MAV_RESULT_ACCEPTED);
    let start = r.env().drones()[0].flight.pos_enu_m;
    let mut closest_wp2 = f64::INFINITY;
    let mut dropped_near_wp1 = None;
    let (reached, currents) = r.fly_mission(3000, |r| {
        if dropped_near_wp1.is_none() && !r.env().drones()[0].has_seed {
            dropped_near_wp1 = Some(r.horizontal_to((start.x + 30.0, start.y)));
        }
        closest_wp2 = closest_wp2.min(r.horizontal_to((start.x + 30.0, start.y + 30.0)));
    });
    assert!(!r.vehicle().armed(), "the mission ends landed and disarmed");
    assert_eq!(reached, vec![1, 2, 4, 5], "every navigation item reached");
    assert_eq!(
        currents,
        vec![1, 2, 3, 4, 5],
        "MISSION_CURRENT follows the mission"
    );
    let d = dropped_near_wp1.expect("the gripper released the seed");
    assert!(d < 2.5, "released {d} m from waypoint 1");
    assert!(
        closest_wp2 < 2.5,
        "waypoint 2 passed within {closest_wp2} m"
    );
    assert!(r.horizontal_to((station.x, station.y)) < 1.5, "home again");
    assert_eq!(r.env().drops().len(), 1);
}

#[test]
fn bad_missions_are_refused_with_the_right_ack_and_keep_the_old_one() {
    let mut r = Rig::new();
    let wp = r.lat_lon_from_drone(10.0, 0.0);
    let good = [
        item(MavCmd::MAV_CMD_NAV_WAYPOINT, [0.0; 4], (0, 0, 0.0)),
        item(MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 4], (0, 0, 10.0)),
        item(MavCmd::MAV_CMD_NAV_WAYPOINT, [0.0; 4], (wp.0, wp.1, 10.0)),
    ];
    assert_eq!(r.upload(&good), MavMissionResult::MAV_MISSION_ACCEPTED);
    // A command AUTO cannot fly.
    let mut bad = good.clone();
    bad[2] = item(
        MavCmd::MAV_CMD_DO_FLIGHTTERMINATION,
        [1.0, 0.0, 0.0, 0.0],
        (0, 0, 0.0),
    );
    assert_eq!(r.upload(&bad), MavMissionResult::MAV_MISSION_UNSUPPORTED);
    // A waypoint in a local frame.
    let mut bad = good.clone();
    bad[2].frame = MavFrame::MAV_FRAME_LOCAL_NED;
    assert_eq!(
        r.upload(&bad),
        MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME
    );
    // A latitude off the globe.
    let mut bad = good.clone();
    bad[2].x = 950_000_000;
    assert_eq!(
        r.upload(&bad),
        MavMissionResult::MAV_MISSION_INVALID_PARAM5_X
    );
    // Too many items.
    r.out.clear();
    r.send(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: 5000,
        target_system: 1,
        target_component: 1,
    }));
    assert_eq!(
        r.mission_acks(),
        vec![MavMissionResult::MAV_MISSION_NO_SPACE]
    );
    // The good mission is still there.
    r.out.clear();
    r.send(MavMessage::MISSION_REQUEST_LIST(
        MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        },
    ));
    assert!(
        r.out
            .iter()
            .any(|o| matches!(&o.msg, MavMessage::MISSION_COUNT(c) if c.count == 3))
    );
    // AUTO armed on the ground needs a take-off first.
    let no_takeoff = [good[0].clone(), good[2].clone()];
    assert_eq!(
        r.upload(&no_takeoff),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    assert_eq!(
        r.command(vocab::Autopilot::ArduPilot.set_external_control(1)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(
        r.command(vocab::arm(1, true)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let auto = vocab::command(
        1,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r.command(auto), MavResult::MAV_RESULT_FAILED);
    assert!(
        r.statustexts_contain("Auto: Missing Takeoff Cmd"),
        "{:?}",
        r.texts()
    );
    // An upload the sender abandons times out, and the vehicle says so.
    r.out.clear();
    r.send(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: 3,
        target_system: 1,
        target_component: 1,
    }));
    r.steps(200);
    assert!(
        r.statustexts_contain("Mission upload timeout"),
        "{:?}",
        r.texts()
    );
}

#[test]
fn the_battery_drains_only_while_armed() {
    let mut r = Rig::new();
    let battery = |r: &Rig| r.env().drones()[0].battery_units;
    let full = battery(&r);
    // Disarmed on the ground for longer than a full battery lasts in flight.
    r.steps(2500);
    assert_eq!(battery(&r), full, "disarmed: no drain");
    assert!(!r.statustexts_contain("Battery low"));
    // Armed on the ground the motors spin: two units a step with a seed.
    r.set_param("DISARM_DELAY", 0.0);
    assert_eq!(
        r.command(vocab::arm(1, true)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    r.steps(10);
    assert_eq!(battery(&r), full - 20);
    assert_eq!(
        r.command(vocab::arm(1, false)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    r.steps(10);
    assert_eq!(battery(&r), full - 20, "disarmed again: the drain stops");
}

#[test]
fn the_local_frame_starts_at_the_ekf_origin_where_the_vehicle_powered_up() {
    use reforest_bridge::dialect::{
        MavFrame, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
    };
    let mut r = Rig::new();
    r.steps(12);
    let station = r.env().world().station.pos_enu_m;
    let (mut origin, mut local, mut home) = (None, None, None);
    for o in &r.out {
        match &o.msg {
            MavMessage::GPS_GLOBAL_ORIGIN(g) => origin = Some(g.clone()),
            MavMessage::LOCAL_POSITION_NED(p) => local = Some(p.clone()),
            MavMessage::HOME_POSITION(h) => home = Some(h.clone()),
            _ => {}
        }
    }
    let origin = origin.expect("GPS_GLOBAL_ORIGIN at power-up");
    let (lat, lon, alt) = GeoOrigin::default().to_global_int([station.x, station.y, station.z]);
    assert_eq!(
        (origin.latitude, origin.longitude, origin.altitude),
        (lat, lon, alt),
        "the origin is the station"
    );
    let p = r.env().drones()[0].flight.pos_enu_m - station;
    let local = local.expect("LOCAL_POSITION_NED");
    assert_eq!(
        [local.x, local.y, local.z],
        [p.y as f32, p.x as f32, -p.z as f32],
        "from the origin, NED"
    );
    if let Some(h) = home {
        assert_eq!([h.x, h.y, h.z], [0.0; 3], "home at the origin");
    }
    // A LOCAL_NED target 10 m above the origin is 10 m above the station, not the map centre.
    r.airborne(12.0);
    for _ in 0..300 {
        r.heartbeat();
        r.send(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
            SET_POSITION_TARGET_LOCAL_NED_DATA {
                x: 15.0,
                z: -10.0,
                target_system: 1,
                target_component: 1,
                type_mask: PositionTargetTypemask::from_bits_truncate(0x0DF8),
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                ..Default::default()
            },
        ));
        r.step();
    }
    let d = r.env().drones()[0].flight.pos_enu_m - station;
    assert!(
        (d - nalgebra::Vector3::new(0.0, 15.0, 10.0)).norm() < 2.0,
        "15 m north of the station and 10 m above it: {d:?}"
    );
}

#[test]
fn a_flat_drone_landed_and_disarmed_on_the_pad_is_recharged_when_the_sim_allows_it() {
    // The battery runs flat in the air; 20 s on, the drone is down.
    let go_flat = |r: &mut Rig| {
        r.fleet.env_mut().drone_mut(0).battery_units = 1;
        for _ in 0..200 {
            r.heartbeat();
            r.step();
        }
    };
    let fly_flat = |r: &mut Rig| {
        r.airborne(8.0);
        go_flat(r);
    };
    // reforest sitl and eval: flat is out for good.
    let mut r = Rig::new();
    fly_flat(&mut r);
    assert!(r.env().drones()[0].depleted && r.env().drones()[0].flight.landed);
    assert!(!r.statustexts_contain("Battery recharged"));
    // reforest sim: forced down on the pad, disarmed, recharged and loaded; it flies again.
    let mut r = Rig::with(|c| c.episode.recharge_flat = true);
    fly_flat(&mut r);
    let d = &r.env().drones()[0];
    assert!(!d.depleted, "recharged");
    assert_eq!(
        d.battery_units,
        reforest_sim::world::env::BATTERY_FULL_UNITS
    );
    assert!(d.has_seed);
    assert!(
        r.statustexts_contain("Battery recharged"),
        "{:?}",
        r.texts()
    );
    assert_eq!(r.env().counters()[0].recharges, 1);
    r.take_off(8.0, true);
    assert!(r.vehicle().armed() && r.agl() > 6.0, "flies again");
    // Flat away from the pad: it stays down.
    let mut r = Rig::with(|c| c.episode.recharge_flat = true);
    r.airborne(8.0);
    r.fleet.env_mut().drone_mut(0).flight.pos_enu_m.x += 40.0;
    go_flat(&mut r);
    assert!(
        r.env().drones()[0].depleted,
        "40 m from the pad: not serviced"
    );
}

// ---------------------------------------------------------------------------------------
// The PX4 personality (`reforest sim --autopilot px4`).

use mavlink::MessageData;
use reforest_bridge::dialect::{
    AUTOPILOT_VERSION_DATA, MavAutopilot, MavModeFlag, MavParamType, MavProtocolCapability,
};

/// MAV_CMD_DO_SET_MODE to PX4's (main, sub) mode.
fn px4_mode(main: u32, sub: u32) -> MavMessage {
    vocab::command(
        1,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, main as f32, sub as f32, 0.0, 0.0, 0.0, 0.0],
    )
}

const PX4_HOLD: u32 = px4_custom_mode(4, 3);
const PX4_OFFBOARD: u32 = px4_custom_mode(6, 0);

impl Rig {
    /// One setpoint (body velocity, the agent's kind), stamped now.
    fn setpoint(&mut self, sp: Setpoint) {
        let ms = self.now().as_boot_millis();
        self.send(sp.to_message(1, ms));
    }

    /// `n` steps with a setpoint before each (a 10 Hz stream).
    fn streaming(&mut self, sp: Setpoint, n: usize) {
        for _ in 0..n {
            self.setpoint(sp);
            self.step();
        }
    }

    /// Steps until `done` (at most `n`), gathering every STATUSTEXT on the way.
    fn steps_until(&mut self, n: usize, done: impl Fn(&Rig) -> bool) -> Vec<String> {
        let mut texts = Vec::new();
        for _ in 0..n {
            self.out.clear();
            self.step();
            texts.extend(self.texts());
            if done(self) {
                return texts;
            }
        }
        panic!("not done in {n} steps; texts: {texts:?}");
    }

    /// Arms, then NAV_TAKEOFF as MAVSDK sends it to PX4 (every param NaN); both accepted.
    fn px4_arm_and_take_off(&mut self) {
        assert_eq!(
            self.command(vocab::arm(1, true)),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(
            self.command(vocab::command(
                1,
                MavCmd::MAV_CMD_NAV_TAKEOFF,
                [f32::NAN; 7]
            )),
            MavResult::MAV_RESULT_ACCEPTED
        );
    }

    /// PX4 in OFFBOARD, armed, climbed to `agl` m by a setpoint stream, as the agent does.
    fn px4_offboard_at(&mut self, agl: f64) {
        self.step();
        assert_eq!(self.command(px4_mode(6, 0)), MavResult::MAV_RESULT_ACCEPTED);
        self.streaming(Setpoint::default(), 3);
        assert_eq!(
            self.command(vocab::arm(1, true)),
            MavResult::MAV_RESULT_ACCEPTED
        );
        let up = Setpoint {
            climb_m_s: 2.5,
            ..Setpoint::default()
        };
        for _ in 0..300 {
            if self.agl() >= agl {
                return;
            }
            self.streaming(up, 1);
        }
        panic!("the OFFBOARD climb did not reach {agl} m: {}", self.agl());
    }
}

#[test]
fn px4_presents_itself_as_px4_sitl_with_its_parameters_bytewise() {
    let mut r = Rig::px4();
    r.step();
    let hb = r
        .out
        .iter()
        .find_map(|o| match &o.msg {
            MavMessage::HEARTBEAT(h) if o.component == 1 => Some(h.clone()),
            _ => None,
        })
        .expect("a heartbeat");
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(hb.custom_mode, PX4_HOLD, "PX4 boots in Hold (AUTO.LOITER)");
    assert!(
        hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    );

    // PX4's names; an INT32's bits sit in the float (MAVSDK decodes PX4's bytewise).
    r.out.clear();
    r.send(MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    }));
    let params: std::collections::HashMap<String, (f32, MavParamType)> = r
        .out
        .iter()
        .filter_map(|o| match &o.msg {
            MavMessage::PARAM_VALUE(v) => Some((
                v.param_id
                    .to_str()
                    .unwrap_or("")
                    .trim_end_matches('\0')
                    .to_string(),
                (v.param_value, v.param_type),
            )),
            _ => None,
        })
        .collect();
    let (sysid, ty) = params["MAV_SYS_ID"];
    assert_eq!(
        (sysid.to_bits(), ty),
        (1, MavParamType::MAV_PARAM_TYPE_INT32)
    );
    assert_eq!(
        params["COM_OF_LOSS_T"],
        (1.0, MavParamType::MAV_PARAM_TYPE_REAL32)
    );
    assert_eq!(params["MIS_TAKEOFF_ALT"].0, 2.5);
    assert!(!params.contains_key("SYSID_THISMAV") && !params.contains_key("WPNAV_SPEED"));

    // A bytewise INT32 set is read as PX4 reads it and echoed the same way.
    r.out.clear();
    r.set_param("COM_OBL_RC_ACT", f32::from_bits(4));
    let echo = r
        .out
        .iter()
        .find_map(|o| match &o.msg {
            MavMessage::PARAM_VALUE(v) => Some((v.param_value.to_bits(), v.param_type)),
            _ => None,
        })
        .expect("the set is echoed");
    assert_eq!(echo, (4, MavParamType::MAV_PARAM_TYPE_INT32));
    assert_eq!(r.vehicle().params().get("COM_OBL_RC_ACT"), 4.0);

    assert_eq!(
        r.command(vocab::request_message(1, AUTOPILOT_VERSION_DATA::ID)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    r.step();
    let v = r
        .out
        .iter()
        .find_map(|o| match &o.msg {
            MavMessage::AUTOPILOT_VERSION(v) => Some(v.clone()),
            _ => None,
        })
        .expect("AUTOPILOT_VERSION");
    assert!(
        v.capabilities
            .contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
    );
    assert_eq!(v.flight_sw_version >> 24, 1, "PX4 1.x");
}

#[test]
fn px4_offboard_needs_a_setpoint_stream_above_2_hz_once_armed_and_a_climb_takes_off() {
    let mut r = Rig::px4();
    r.step();
    // Disarmed, every mode is accepted: OFFBOARD too, with no setpoint yet.
    assert_eq!(r.command(px4_mode(6, 0)), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(r.vehicle().custom_mode(), PX4_OFFBOARD);
    // Arming in OFFBOARD needs the signal.
    assert_eq!(
        r.command(vocab::arm(1, true)),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    assert!(
        r.texts()
            .contains(&"Preflight Fail: No offboard signal".into())
    );
    // One setpoint a second is not a stream.
    for _ in 0..3 {
        r.setpoint(Setpoint::default());
        r.steps(10);
    }
    r.setpoint(Setpoint::default());
    assert_eq!(
        r.command(vocab::arm(1, true)),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    // Ten a second is.
    r.streaming(Setpoint::default(), 3);
    assert_eq!(
        r.command(vocab::arm(1, true)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert!(r.texts().contains(&"Armed by external command".into()));
    // In OFFBOARD a climb setpoint takes off from the ground (no NAV_TAKEOFF needed).
    let up = Setpoint {
        climb_m_s: 2.5,
        ..Setpoint::default()
    };
    r.streaming(up, 60);
    assert!(r.agl() > 5.0, "climbed: {} m", r.agl());
    // Armed: OFFBOARD only while setpoints stream.
    assert_eq!(r.command(px4_mode(4, 3)), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(r.vehicle().custom_mode(), PX4_HOLD);
    r.steps(15);
    assert_eq!(
        r.command(px4_mode(6, 0)),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    assert!(
        r.texts()
            .contains(&"Switching to Offboard is currently not available".into())
    );
    r.streaming(Setpoint::default(), 3);
    assert_eq!(r.command(px4_mode(6, 0)), MavResult::MAV_RESULT_ACCEPTED);
    // Modes that need RC cannot be entered armed; unknown ones never.
    assert_eq!(
        r.command(px4_mode(3, 0)),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    assert_eq!(
        r.command(px4_mode(1, 0)),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    assert_eq!(r.vehicle().custom_mode(), PX4_OFFBOARD);
}

#[test]
fn px4_offboard_loss_returns_home_lands_and_auto_disarms_into_hold() {
    let mut r = Rig::px4();
    r.px4_offboard_at(10.0);
    // The setpoints stop (a dead agent): after COM_OF_LOSS_T, no RC here, so NAV_RCL_ACT's
    // Return.
    let texts = r.steps_until(20, |r| r.vehicle().custom_mode() != PX4_OFFBOARD);
    assert!(
        texts.contains(&"Failsafe activated: no offboard signal, Return".into()),
        "{texts:?}"
    );
    assert_eq!(r.vehicle().custom_mode(), px4_custom_mode(4, 5));
    let station = r.env().world().station.pos_enu_m;
    let texts = r.steps_until(3000, |r| !r.vehicle().armed());
    assert!(texts.contains(&"Disarmed by landing".into()), "{texts:?}");
    assert!(r.horizontal_to((station.x, station.y)) < 2.0);
    assert_eq!(
        r.vehicle().custom_mode(),
        PX4_HOLD,
        "Hold after the landing"
    );

    // COM_OBL_RC_ACT 4: Land where it is.
    let mut r = Rig::px4();
    r.set_param("COM_OBL_RC_ACT", f32::from_bits(4));
    r.px4_offboard_at(8.0);
    r.steps_until(20, |r| r.vehicle().custom_mode() != PX4_OFFBOARD);
    assert_eq!(r.vehicle().custom_mode(), px4_custom_mode(4, 6));
}

#[test]
fn px4_takes_off_to_mis_takeoff_alt_or_param7_amsl_repositions_in_hold_and_auto_disarms() {
    let mut r = Rig::px4();
    r.step();
    // Armable in Hold; never taking off, it disarms after COM_DISARM_PRFLT (10 s).
    assert_eq!(
        r.command(vocab::arm(1, true)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let texts = r.steps_until(110, |r| !r.vehicle().armed());
    assert!(
        texts.contains(&"Disarmed by auto preflight disarming".into()),
        "{texts:?}"
    );
    assert!(r.now().as_secs_f64() >= 10.0);

    // NAV_TAKEOFF as MAVSDK sends it to PX4 (every param NaN): MIS_TAKEOFF_ALT, then Hold.
    r.px4_arm_and_take_off();
    assert!(
        r.texts()
            .contains(&"Using default takeoff altitude: 2.5 m".into())
    );
    r.step();
    assert_eq!(r.vehicle().custom_mode(), px4_custom_mode(4, 2), "Takeoff");
    r.steps_until(200, |r| r.vehicle().custom_mode() == PX4_HOLD);
    r.steps(20);
    assert!((r.agl() - 2.5).abs() < 0.4, "agl {}", r.agl());

    // Param 7 is an altitude above mean sea level.
    let p = r.env().drones()[0].flight.pos_enu_m;
    let ground_amsl = p.z - r.agl() + GeoOrigin::default().alt_m;
    let mut to = [f32::NAN; 7];
    to[6] = (ground_amsl + 20.0) as f32;
    assert_eq!(
        r.command(vocab::command(1, MavCmd::MAV_CMD_NAV_TAKEOFF, to)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    r.steps_until(300, |r| r.vehicle().custom_mode() == PX4_HOLD);
    r.steps(20);
    assert!((r.agl() - 20.0).abs() < 0.5, "agl {}", r.agl());

    // DO_REPOSITION: param 2 must be exactly the change-mode flag; then Hold flies there.
    let (lat, lon) = r.lat_lon_from_drone(0.0, 30.0);
    assert_eq!(
        r.command_int(
            MavCmd::MAV_CMD_DO_REPOSITION,
            [-1.0, 0.0, 0.0, f32::NAN],
            (lat, lon, 25.0)
        ),
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    assert_eq!(
        r.command_int(
            MavCmd::MAV_CMD_DO_REPOSITION,
            [-1.0, 1.0, 0.0, f32::NAN],
            (lat, lon, 25.0)
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let target = (p.x, p.y + 30.0);
    r.steps(150);
    assert!(
        r.horizontal_to(target) < 1.5,
        "{} m off",
        r.horizontal_to(target)
    );
    assert_eq!(r.vehicle().custom_mode(), PX4_HOLD);

    // No disarm in the air; Land, then the auto-disarm COM_DISARM_LAND after touch-down.
    assert_eq!(
        r.command(vocab::arm(1, false)),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    assert!(r.texts().contains(&"Disarming denied: not landed".into()));
    assert_eq!(
        r.command(vocab::command(1, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7])),
        MavResult::MAV_RESULT_ACCEPTED
    );
    r.steps_until(2000, |r| r.env().drones()[0].flight.landed);
    let landed_at = r.now();
    let texts = r.steps_until(100, |r| !r.vehicle().armed());
    assert!(texts.contains(&"Disarmed by landing".into()));
    let after = r.now().saturating_since(landed_at).as_secs_f64();
    assert!(
        (1.9..=2.3).contains(&after),
        "disarmed {after} s after touch-down"
    );
    // Arming refused with a reason in a mode that needs RC.
    assert_eq!(r.command(px4_mode(3, 0)), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(
        r.command(vocab::arm(1, true)),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    assert!(
        r.texts()
            .contains(&"Preflight Fail: No manual control input".into())
    );
}

#[test]
fn px4_numbers_the_mission_from_0_without_home_and_flies_it_in_mission_mode() {
    let mut r = Rig::px4();
    r.step();
    let wp1 = r.lat_lon_from_drone(30.0, 0.0);
    let wp2 = r.lat_lon_from_drone(30.0, 30.0);
    let wp3 = r.lat_lon_from_drone(0.0, 30.0);
    // As PX4 takes a mission: item 0 is the first waypoint (home is not a mission item).
    let items = [
        item(MavCmd::MAV_CMD_NAV_WAYPOINT, [0.0; 4], (wp1.0, wp1.1, 12.0)),
        item(
            MavCmd::MAV_CMD_DO_GRIPPER,
            [1.0, 0.0, 0.0, 0.0],
            (0, 0, 0.0),
        ),
        item(MavCmd::MAV_CMD_NAV_WAYPOINT, [0.0; 4], (wp2.0, wp2.1, 12.0)),
        item(MavCmd::MAV_CMD_NAV_WAYPOINT, [0.0; 4], (wp3.0, wp3.1, 12.0)),
    ];
    assert_eq!(r.upload(&items), MavMissionResult::MAV_MISSION_ACCEPTED);
    let got = r.download();
    assert_eq!(got.len(), 4, "no home item");
    for (got, want) in got.iter().zip(&items) {
        assert_eq!(
            (got.command, got.x, got.y, got.z),
            (want.command, want.x, want.y, want.z)
        );
    }
    assert_eq!(got[0].current, 1, "item 0 is current");

    // Set-current counts from 0 too: 3 is the last item, 4 is past the end.
    for (seq, current) in [(3, 3), (4, 3), (0, 0)] {
        r.out.clear();
        r.send(MavMessage::MISSION_SET_CURRENT(MISSION_SET_CURRENT_DATA {
            seq,
            target_system: 1,
            target_component: 1,
        }));
        let announced = r.out.iter().find_map(|o| match &o.msg {
            MavMessage::MISSION_CURRENT(m) => Some(m.seq),
            _ => None,
        });
        assert_eq!(announced, Some(current), "set current {seq}");
    }

    // Take off, then Mission mode flies it, reports PX4's numbers and holds at the end.
    r.px4_arm_and_take_off();
    r.steps_until(200, |r| r.vehicle().custom_mode() == PX4_HOLD);
    assert_eq!(r.command(px4_mode(4, 4)), MavResult::MAV_RESULT_ACCEPTED);
    let start = r.env().drones()[0].flight.pos_enu_m;
    let mut dropped_near_wp1 = None;
    let mut n = 0;
    let (reached, currents) = r.fly_mission(800, |r| {
        if dropped_near_wp1.is_none() && !r.env().drones()[0].has_seed {
            dropped_near_wp1 = Some(r.horizontal_to((start.x + 30.0, start.y)));
        }
        n += 1;
    });
    assert_eq!(n, 800, "still armed in the air at the end");
    assert_eq!(reached, vec![0, 2, 3], "every waypoint reached");
    assert_eq!(currents, vec![0, 1, 2, 3], "MISSION_CURRENT from 0");
    let d = dropped_near_wp1.expect("the gripper released the seed");
    assert!(d < 2.5, "released {d} m from waypoint 1");
    assert!(
        r.horizontal_to((start.x, start.y + 30.0)) < 1.5,
        "holds at the last: {} m off",
        r.horizontal_to((start.x, start.y + 30.0))
    );
    assert_eq!(r.vehicle().custom_mode(), px4_custom_mode(4, 4), "Mission");
}
