//! A recorded run, replayed: the view's frames rebuilt from the run's `.tlog` (what the
//! vehicles said on the wire) and its world (regenerated from the scenario, as the run's
//! `metrics.json` names it). Pure: the tlog's bytes and the env in, the frames out.
//!
//! | frame field | from |
//! |---|---|
//! | position, velocity | LOCAL_POSITION_NED (the EKF origin is the station) |
//! | heading | ATTITUDE |
//! | height above ground | the position over the regenerated terrain |
//! | mode, armed | HEARTBEAT (custom mode named as the autopilot names it; once a second) |
//! | battery | BATTERY_STATUS |
//! | seed | NAMED_VALUE_INT `SEED` |
//! | drops, services, flat, crashes | STATUSTEXT ([`TEXT_SEED_RELEASED`] and the rest) |
//! | a drop's value and reward | [`DropRecord::at`] where the drone was when it released, on the regenerated world: the simulator's own rule |
//! | saved locations (radio messages) | the agents' `RF_MEM` datagrams, which the tlog records as they arrive |
//! | radio links | [`radio_edges`] on the positions |
//!
//! One frame per decision step: every entry of a step carries that step's timestamp. A drone's
//! reward here is what its drops paid; the return and battery terms are not on the wire (the
//! run's `metrics.json` holds its totals).

use std::sync::Arc;

use nalgebra::Vector3;
use reforest_bridge::dialect::{MavAutopilot, MavMessage};
use reforest_bridge::geo::ned_to_enu;
use reforest_bridge::medium::{self, RADIO_COMPONENT_ID, RadioPayload};
use reforest_bridge::{AUTOPILOT_COMPONENT_ID, Autopilot, Telemetry, tlog};

use super::{ViewDrone, ViewDrop, ViewFrame, ViewTotals, radio_edges};
use crate::vehicle::{
    TEXT_BATTERY_DEPLETED, TEXT_CRASHED, TEXT_SEED_RELEASED, TEXT_SERVICED, Vehicle,
};
use crate::world::env::{DropRecord, Env};

/// A run rebuilt from its tlog.
#[derive(Debug, Clone)]
pub struct Replay {
    /// One frame per decision step, in order.
    pub frames: Vec<ViewFrame>,
    /// Entries skipped and a torn end, if any.
    pub read: tlog::Read,
}

/// One drone as the recording tells it.
#[derive(Debug, Clone)]
struct Heard {
    telemetry: Telemetry,
    autopilot: Autopilot,
    memory: Option<[f32; 2]>,
    /// A location saved since the step's telemetry: the agent sends it between steps, and the
    /// next step is the first to carry it.
    saved: Option<[f32; 2]>,
    /// A seed released this step, from where the drone was when it said so.
    released: Option<Vector3<f64>>,
    drops: u32,
    recharges: u32,
    flat: bool,
    crashed: bool,
    reward: f64,
}

/// The frames of the run recorded in `tlog`, flown in `env`'s world (its drone count, radio
/// and decision step too). An error when the bytes are not a tlog or hold no telemetry of
/// these drones.
pub fn replay(tlog_bytes: &[u8], env: &Env) -> Result<Replay, String> {
    let n = env.drones().len();
    let dt_us = (env.config().drones.decision_dt_s * 1e6).round().max(1.0);
    let mut heard: Vec<Heard> = (0..n)
        .map(|i| Heard {
            telemetry: Telemetry::new(reforest_bridge::sysid_of_drone(i as u8)),
            autopilot: Autopilot::ArduPilot,
            memory: None,
            saved: None,
            released: None,
            drops: 0,
            recharges: 0,
            flat: false,
            crashed: false,
            reward: 0.0,
        })
        .collect();
    let mut out = Frames {
        frames: Vec::new(),
        drops: Arc::new(Vec::new()),
        first: None,
    };
    let mut current: Option<u64> = None;
    let mut any = false;
    let read = tlog::read(tlog_bytes, |e| {
        if let Some(c) = current.filter(|&c| c != e.stamp_us && any) {
            out.close(env, &mut heard, c, dt_us);
        }
        out.first.get_or_insert(e.stamp_us);
        current = Some(e.stamp_us);
        let Some(i) = (e.header.system_id as usize)
            .checked_sub(1)
            .filter(|&i| i < n)
        else {
            return;
        };
        let h = &mut heard[i];
        match e.header.component_id {
            AUTOPILOT_COMPONENT_ID => {}
            RADIO_COMPONENT_ID => {
                if let Some(RadioPayload::Memory(v)) = medium::from_message(&e.msg) {
                    h.saved = Some([v[0], v[1]]);
                }
                return;
            }
            _ => return, // The camera's images, the agent's own frames.
        }
        match &e.msg {
            MavMessage::HEARTBEAT(b) => {
                h.autopilot = if b.autopilot == MavAutopilot::MAV_AUTOPILOT_PX4 {
                    Autopilot::Px4
                } else {
                    Autopilot::ArduPilot
                };
            }
            MavMessage::STATUSTEXT(s) => {
                let text = s.text.to_str().unwrap_or("").trim_end_matches('\0');
                match text {
                    TEXT_SEED_RELEASED => h.released = Some(position(env, &h.telemetry, i)),
                    TEXT_SERVICED => h.recharges += 1,
                    TEXT_BATTERY_DEPLETED => h.flat = true,
                    TEXT_CRASHED => h.crashed = true,
                    _ => {}
                }
            }
            MavMessage::LOCAL_POSITION_NED(_) => any = true,
            _ => {}
        }
        h.telemetry.apply(&e.header, &e.msg);
    })?;
    if let Some(c) = current.filter(|_| any) {
        out.close(env, &mut heard, c, dt_us);
    }
    if out.frames.is_empty() {
        return Err(format!(
            "no position of drones 1 to {n} in it (a tlog of another swarm, or of no flight?)"
        ));
    }
    Ok(Replay {
        frames: out.frames,
        read,
    })
}

/// The frames so far.
struct Frames {
    frames: Vec<ViewFrame>,
    /// Every drop so far, shared by the frames until the next.
    drops: Arc<Vec<ViewDrop>>,
    /// The first entry's stamp: the run's time zero.
    first: Option<u64>,
}

impl Frames {
    /// Ends the step stamped `stamp_us`: its frame.
    fn close(&mut self, env: &Env, heard: &mut [Heard], stamp_us: u64, dt_us: f64) {
        let since = stamp_us.saturating_sub(self.first.unwrap_or(stamp_us));
        let frame = take_frame(env, heard, &mut self.drops, since, dt_us);
        self.frames.push(frame);
    }
}

/// Where drone `i` is, ENU m in the area: its reported local position from the EKF origin
/// (the station), or where it starts before it has said.
fn position(env: &Env, t: &Telemetry, i: usize) -> Vector3<f64> {
    match t.pos_ned_m {
        Some(ned) => {
            let e = ned_to_enu(ned.map(f64::from));
            env.world().station.pos_enu_m + Vector3::new(e[0], e[1], e[2])
        }
        None => env.drones()[i].flight.pos_enu_m,
    }
}

/// The frame of the step stamped `since_first_us` after the recording's first entry.
fn take_frame(
    env: &Env,
    heard: &mut [Heard],
    drops: &mut Arc<Vec<ViewDrop>>,
    since_first_us: u64,
    dt_us: f64,
) -> ViewFrame {
    let step = (since_first_us as f64 / dt_us).round() as u64;
    let world = env.world();
    let mut positions = Vec::with_capacity(heard.len());
    let mut drones = Vec::with_capacity(heard.len());
    for (i, h) in heard.iter_mut().enumerate() {
        if let Some(from) = h.released.take() {
            let d = DropRecord::at(world, step.saturating_sub(1), i, from);
            h.drops += 1;
            h.reward += d.reward.total();
            Arc::make_mut(drops).push(ViewDrop::of(&d));
        }
        let t = &h.telemetry;
        let p = position(env, t, i);
        let v = t.vel_ned_m_s;
        positions.push(p);
        drones.push(ViewDrone {
            id: t.sysid,
            x: p.x as f32,
            y: p.y as f32,
            z: p.z as f32,
            agl: (p.z - world.terrain.height_at(p.x, p.y)) as f32,
            yaw: t.yaw_rad.unwrap_or(0.0).to_degrees().rem_euclid(360.0),
            speed: v[0].hypot(v[1]),
            climb: -v[2],
            mode: Vehicle::mode_name_of(h.autopilot, t.custom_mode),
            armed: t.armed,
            battery: t.battery_frac.unwrap_or(1.0),
            seed: t.has_seed.unwrap_or(false),
            memory: h.memory,
            reward: h.reward as f32,
            drops: h.drops,
            recharges: h.recharges,
            down: h.flat || h.crashed,
        });
    }
    let edges = radio_edges(&env.config().radio, &positions, |j| {
        heard[j].memory.is_some()
    });
    for h in heard.iter_mut() {
        h.memory = h.saved.or(h.memory);
    }
    let totals = ViewTotals {
        drops: drops.len() as u64,
        paying: drops.iter().filter(|d| d.value > 0.0).count() as u64,
        recharges: heard.iter().map(|h| u64::from(h.recharges)).sum(),
        out_of_energy: heard.iter().filter(|h| h.flat).count() as u64,
        crashes: heard.iter().filter(|h| h.crashed).count() as u64,
        reward: heard.iter().map(|h| h.reward).sum(),
    };
    ViewFrame {
        step,
        t: since_first_us as f64 / 1e6,
        drones,
        edges,
        drops: Arc::clone(drops),
        totals,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fleet::Fleet;
    use crate::vehicle::Outgoing;
    use crate::world::config::{ScenarioConfig, WorldConfig};
    use reforest_bridge::dialect::{HEARTBEAT_DATA, MavType};
    use reforest_bridge::mavlink::MavHeader;
    use reforest_bridge::{DropSeed, Setpoint, frame, vocab};

    const EPOCH_US: u64 = 1_700_000_000_000_000;
    const GCS: MavHeader = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };

    /// A fleet flown by hand with every frame recorded as the server records it.
    struct Rig {
        fleet: Fleet,
        tlog: Vec<u8>,
        live: Vec<ViewFrame>,
    }

    impl Rig {
        fn entry(tlog: &mut Vec<u8>, stamp: u64, h: MavHeader, m: &MavMessage) {
            tlog.extend(stamp.to_be_bytes());
            tlog.extend(frame::to_bytes(h, m));
        }

        fn stamp(&self) -> u64 {
            EPOCH_US + self.fleet.now().as_micros()
        }

        fn sent(tlog: &mut Vec<u8>, stamp: u64, sysid: u8, out: &mut Vec<Outgoing>) {
            for o in out.drain(..) {
                let h = MavHeader {
                    system_id: u32::from(sysid),
                    component_id: o.component,
                    sequence: 0,
                };
                Rig::entry(tlog, stamp, h, &o.msg);
            }
        }

        /// A message from the ground station to drone `i`, recorded, with its answers.
        fn send(&mut self, i: usize, m: MavMessage) {
            let stamp = self.stamp();
            Rig::entry(&mut self.tlog, stamp, GCS, &m);
            let mut out = Vec::new();
            self.fleet.handle(i, &GCS, &m, &mut out);
            let sysid = self.fleet.vehicles()[i].sysid();
            Rig::sent(&mut self.tlog, stamp, sysid, &mut out);
        }

        fn report(&mut self) {
            let stamp = self.stamp();
            for i in 0..self.fleet.vehicles().len() {
                let mut out = Vec::new();
                self.fleet.report(i, &mut out);
                let sysid = self.fleet.vehicles()[i].sysid();
                Rig::sent(&mut self.tlog, stamp, sysid, &mut out);
            }
            let frame = ViewFrame::of(&self.fleet, self.live.last());
            self.live.push(frame);
        }

        fn step(&mut self) {
            for i in 0..self.fleet.vehicles().len() {
                let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    mavtype: MavType::MAV_TYPE_GCS,
                    ..Default::default()
                });
                self.send(i, hb);
            }
            let tlog = &mut self.tlog;
            let mut events = Vec::new();
            self.fleet.step(&mut events, |_, sysid, now, out| {
                Rig::sent(tlog, EPOCH_US + now.as_micros(), sysid, out);
            });
            self.report();
        }
    }

    #[test]
    fn a_recorded_flight_replays_as_the_live_view_showed_it() {
        let cfg = ScenarioConfig::of(WorldConfig::new(4, 3, 2.0), 3);
        let env = Env::new(cfg.clone()).expect("env");
        let mut rig = Rig {
            fleet: Fleet::powered_up(Env::new(cfg).expect("env"), Default::default(), EPOCH_US),
            tlog: Vec::new(),
            live: Vec::new(),
        };
        rig.report();
        for i in 0..3 {
            let sys = i as u8 + 1;
            for id in [32, 30, 147, 252] {
                // LOCAL_POSITION_NED, ATTITUDE, BATTERY_STATUS, NAMED_VALUE_INT at 10 Hz
                rig.send(i, vocab::set_message_interval(sys, id, 100_000.0));
            }
            rig.send(i, Autopilot::ArduPilot.set_external_control(sys));
            rig.send(i, vocab::arm(sys, true));
            rig.send(i, vocab::takeoff(sys, 20.0));
        }
        for _ in 0..120 {
            rig.step();
        }
        // Drone 1 flies off turning, drone 2 releases its seed, drone 3 saves a location.
        let memory = medium::to_message(RadioPayload::Memory([11.0, -7.0, 30.0]), 0);
        let radio = MavHeader {
            system_id: 3,
            component_id: RADIO_COMPONENT_ID,
            sequence: 0,
        };
        for k in 0..80 {
            let ms = rig.fleet.now().as_boot_millis();
            let sp = Setpoint {
                forward_m_s: 6.0,
                yaw_rate_rad_s: 0.3,
                climb_m_s: 0.0,
            };
            rig.send(0, sp.to_message(1, ms));
            if k == 10 {
                rig.send(1, DropSeed.to_message(2));
                let stamp = rig.stamp();
                Rig::entry(&mut rig.tlog, stamp, radio, &memory);
                rig.fleet.set_memory(2, Vector3::new(11.0, -7.0, 30.0));
            }
            rig.step();
        }

        let r = replay(&rig.tlog, &env).expect("replay");
        assert_eq!(r.read, tlog::Read::default());
        assert_eq!(r.frames.len(), rig.live.len());
        for (got, want) in r.frames.iter().zip(&rig.live) {
            assert_eq!(got.step, want.step);
            assert!((got.t - want.t).abs() < 1e-9);
            assert_eq!(got.edges, want.edges, "step {}", want.step);
            for (g, w) in got.drones.iter().zip(&want.drones) {
                let at = format!("step {} drone {}", want.step, w.id);
                assert!((g.x - w.x).abs() < 1e-3 && (g.y - w.y).abs() < 1e-3, "{at}");
                assert!(
                    (g.z - w.z).abs() < 1e-3 && (g.agl - w.agl).abs() < 1e-2,
                    "{at}"
                );
                let dyaw = (g.yaw - w.yaw + 540.0).rem_euclid(360.0) - 180.0;
                assert!(dyaw.abs() < 0.01, "{at}: yaw {} against {}", g.yaw, w.yaw);
                assert!((g.speed - w.speed).abs() < 1e-3, "{at}");
                assert!((g.climb - w.climb).abs() < 1e-3, "{at}");
                assert!((g.battery - w.battery).abs() <= 0.006, "{at}");
                assert_eq!(
                    (g.seed, g.drops, g.memory, g.down),
                    (w.seed, w.drops, w.memory, w.down),
                    "{at}"
                );
                // The mode is on the wire once a second, with the HEARTBEAT.
                if want.step % 10 == 0 {
                    assert_eq!((g.mode, g.armed), (w.mode, w.armed), "{at}");
                }
            }
        }
        let (got, want) = (
            r.frames.last().expect("frames"),
            rig.live.last().expect("frames"),
        );
        // It flew: drone 1 went far, turning; every drone is in GUIDED and armed.
        assert!(want.drones[0].x.hypot(want.drones[0].y) > 30.0);
        assert!(want.drones.iter().all(|d| d.mode == "GUIDED" && d.armed));
        // The drop: where and when, and what it paid, as the simulator paid it.
        assert_eq!(want.drops.len(), 1);
        let (g, w) = (got.drops[0], want.drops[0]);
        assert_eq!((g.drone, g.step), (w.drone, w.step));
        assert!((g.x - w.x).abs() < 1e-3 && (g.y - w.y).abs() < 1e-3);
        assert!((g.value - w.value).abs() < 1e-4 && (g.reward - w.reward).abs() < 1e-3);
        assert_eq!(got.totals.drops, 1);
        assert!(!got.drones[1].seed && got.drones[0].seed);
        // Memory edges: drone 3's links carry a message once it saved its location.
        assert!(got.edges.iter().any(|&(from, _, msg)| from == 2 && msg));
    }

    #[test]
    fn bytes_that_are_no_tlog_of_this_swarm_are_refused() {
        let env = Env::new(ScenarioConfig::of(WorldConfig::new(4, 3, 2.0), 2)).expect("env");
        assert!(
            replay(b"this is not a tlog at all", &env)
                .expect_err("refused")
                .contains("byte 0")
        );
        assert!(
            replay(&[], &env)
                .expect_err("refused")
                .contains("no position")
        );
    }
}
