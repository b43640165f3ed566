//! The SITL vehicle server: the thin tokio layer that puts the fleet on the network. All
//! behaviour is in [`crate::fleet`] (the world and its vehicles, the lockstep rule); this
//! module owns the sockets ([`links`]), the wall clock, the tlog ([`tlog`]) and the radio
//! relay.
//!
//! | endpoint (defaults) | direction | carries |
//! |---|---|---|
//! | UDP to `127.0.0.1:14540+i` (PX4 SITL numbering) | vehicle `i` sends there, answers whoever writes to it | vehicle `i`'s traffic: the agent link |
//! | TCP `127.0.0.1:5760+10i` (ArduPilot SITL numbering) | listens | vehicle `i`'s traffic |
//! | UDP to `127.0.0.1:14550` | sends there, answers whoever writes to it | every vehicle's traffic; commands routed by target system (0 = all) |
//! | UDP `127.0.0.1:14600` | listens | the radio medium ([`reforest_bridge::medium`]) |
//!
//! Clocks: real time with a speed-up factor, or lockstep ([`crate::fleet::Lockstep`], the
//! contract in [`reforest_bridge`]). Every frame sent or received can be recorded as a
//! `.tlog`: an 8-byte big-endian microsecond timestamp before each raw frame, as MAVProxy
//! writes them.

use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use mavlink::MavHeader;
use nalgebra::Vector3;
use reforest_bridge::SimTime;
use reforest_bridge::dialect::MavMessage;
use reforest_bridge::frame::DecodeStats;
use reforest_bridge::geo::GeoOrigin;
use reforest_bridge::medium::{self, RADIO_COMPONENT_ID, RadioPayload};
use tokio::time::Instant;

use crate::World;
use crate::fleet::{Fleet, Lockstep, Verdict};
use crate::vehicle::{Outgoing, VehicleStats};
use crate::view::ViewFrame;
use crate::world::config::ScenarioConfig;
use crate::world::env::{DroneCounters, DropRecord, Env, Tracks};

pub mod faults;
mod links;
mod tlog;

use links::{Inbound, Link, Links, Outbox, Received};
use tlog::Tlog;

/// How simulated time relates to the wall clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Clock {
    /// One decision step every `dt / speedup` of wall time.
    RealTime {
        /// Speed-up factor (1 = real time).
        speedup: f64,
    },
    /// One decision step once every live controller answered the last one, or after `timeout`.
    /// The first step waits for every vehicle's controller, up to `startup`, so a swarm whose
    /// agents start at different moments still starts in step.
    Lockstep {
        /// Wall time to wait for silent controllers.
        timeout: Duration,
        /// Wall time to wait, before the first step, for every controller to answer.
        startup: Duration,
    },
}

/// Where the server listens and sends.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// The scenario (drones, world, radio).
    pub scenario: ScenarioConfig,
    /// Agent-link destinations, one per vehicle (empty: none).
    pub agent_out: Vec<SocketAddr>,
    /// Local address for the agent-link sockets (port 0 = any).
    pub agent_bind: SocketAddr,
    /// TCP listen addresses, one per vehicle (empty: none; port 0 = any).
    pub tcp_listen: Vec<SocketAddr>,
    /// GCS destination (None: no GCS link).
    pub gcs_out: Option<SocketAddr>,
    /// Local address of the GCS socket.
    pub gcs_bind: SocketAddr,
    /// Radio-medium listen address (None: no radio service).
    pub radio_listen: Option<SocketAddr>,
    /// The clock.
    pub clock: Clock,
    /// Record every frame here.
    pub tlog: Option<PathBuf>,
    /// Stop after this many decision steps.
    pub max_steps: Option<u64>,
    /// Geodetic origin of the map centre.
    pub geo: GeoOrigin,
    /// What every vehicle presents itself as: ArduCopter or PX4.
    pub autopilot: reforest_bridge::Autopilot,
    /// Unix time at simulated time zero, microseconds (SYSTEM_TIME, tlog stamps).
    pub unix_epoch_us: u64,
    /// Publish swarm totals here after every step (for a progress display).
    pub progress: Option<tokio::sync::watch::Sender<Progress>>,
    /// A live view: frames published, its time-scale and pause read.
    pub view: Option<ViewTap>,
    /// Record every drone's position every this many steps (for flight-path pictures).
    pub path_every_steps: Option<u64>,
    /// Most bytes queued for one TCP client before it is disconnected as not reading.
    pub tcp_backlog_bytes: usize,
    /// MAVLink 2 signing: with a key every frame the vehicles send is signed, and only frames
    /// signed with it (fresh) are accepted on the vehicle links (the radio medium is not
    /// signed). None: no signing, everything accepted.
    pub signing: Option<reforest_bridge::signing::SigningKey>,
    /// Faults injected on every agent link, both directions (loss, latency, duplicates),
    /// drawn from the scenario seed.
    pub link_faults: faults::LinkFaults,
}

/// The live view's side of a run: the latest [`ViewFrame`] is published to `frames` at most
/// every [`VIEW_PERIOD`] of wall time (and after the last step), so a slow or stalled viewer
/// costs the simulation nothing, it only misses frames; `control` sets the speed-up of a
/// real-time run and pauses either clock.
#[derive(Debug, Clone)]
pub struct ViewTap {
    /// Where frames go.
    pub frames: Arc<tokio::sync::watch::Sender<Arc<ViewFrame>>>,
    /// What the viewer asks.
    pub control: tokio::sync::watch::Receiver<ViewControl>,
}

/// What a viewer may change while a run goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewControl {
    /// Speed-up factor of a real-time run (ignored in lockstep).
    pub speedup: f64,
    /// Hold the clock: no step is taken until unpaused.
    pub paused: bool,
}

/// Frames go to the view at most this often (10 Hz).
pub const VIEW_PERIOD: Duration = Duration::from_millis(100);
/// A frame is due once this share of [`VIEW_PERIOD`] has passed since the last.
const VIEW_PERIOD_TOLERANCE: f64 = 0.8;

/// Swarm totals after a step, for progress displays.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Progress {
    /// Decision steps taken.
    pub step: u64,
    /// Simulated time.
    pub sim_time: SimTime,
    /// Seeds released.
    pub drops: u64,
    /// Station services.
    pub recharges: u64,
    /// Batteries run flat.
    pub out_of_energy: u64,
    /// Crashes.
    pub crashes: u64,
    /// Sum of every drone's cumulative reward.
    pub reward: f64,
}

impl ServerConfig {
    /// SITL defaults for `scenario`: the numbering in the module table, loopback only.
    pub fn sitl(scenario: ScenarioConfig, clock: Clock) -> ServerConfig {
        let n = scenario.drones.count;
        let lo = |port: usize| SocketAddr::from(([127, 0, 0, 1], u16::try_from(port).unwrap_or(0)));
        ServerConfig {
            agent_out: (0..n).map(|i| lo(14540 + i)).collect(),
            agent_bind: lo(0),
            tcp_listen: (0..n).map(|i| lo(5760 + 10 * i)).collect(),
            gcs_out: Some(lo(14550)),
            gcs_bind: lo(0),
            radio_listen: Some(lo(14600)),
            clock,
            tlog: None,
            max_steps: None,
            geo: GeoOrigin::default(),
            autopilot: reforest_bridge::Autopilot::ArduPilot,
            unix_epoch_us: 0,
            progress: None,
            view: None,
            path_every_steps: None,
            tcp_backlog_bytes: links::TCP_BACKLOG,
            signing: None,
            link_faults: faults::LinkFaults::default(),
            scenario,
        }
    }
}

/// The addresses actually bound (ports resolved).
#[derive(Debug, Clone, Default)]
pub struct ServerAddrs {
    /// Local address of each vehicle's agent-link socket.
    pub agent: Vec<SocketAddr>,
    /// TCP listeners.
    pub tcp: Vec<SocketAddr>,
    /// Local address of the GCS socket.
    pub gcs: Option<SocketAddr>,
    /// The radio medium.
    pub radio: Option<SocketAddr>,
}

/// Link statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Frames sent (counted once per message, whatever the number of links).
    pub sent: u64,
    /// What the decoders saw.
    pub decode: DecodeStats,
    /// Messages for a system id no vehicle has.
    pub misrouted: u64,
    /// Radio messages relayed to agents.
    pub radio_relayed: u64,
    /// Datagrams dropped unread because their socket's inbound queue was full (a flood).
    pub dropped_datagrams: u64,
    /// Bytes of those datagrams.
    pub dropped_bytes: u64,
    /// Frames refused by MAVLink 2 signing (unsigned, wrong signature, replayed).
    pub signing: reforest_bridge::signing::VerifyStats,
    /// TCP clients disconnected because they did not read what was sent to them.
    pub tcp_slow_disconnects: u64,
    /// Ground stations no longer answered: quiet too long, or displaced by a new one.
    pub gcs_peers_evicted: u64,
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// Decision steps taken.
    pub steps: u64,
    /// Steps that started more than half a period late (real time only).
    pub late_ticks: u64,
    /// Longest time one step took to compute and send, microseconds.
    pub tick_max_us: u64,
    /// Mean time one step took to compute and send, microseconds.
    pub tick_mean_us: f64,
    /// Per-drone counters.
    pub counters: Vec<DroneCounters>,
    /// Every seed released.
    pub drops: Vec<DropRecord>,
    /// Per-vehicle statistics.
    pub vehicles: Vec<VehicleStats>,
    /// Link statistics.
    pub links: LinkStats,
    /// Simulated time at the end.
    pub sim_time: SimTime,
    /// Each drone's recorded track (ENU m), if recording was asked for.
    pub paths: Vec<Vec<Vector3<f64>>>,
}

/// Largest UDP datagram the server packs frames into, bytes: under a 1500-byte Ethernet MTU
/// with IP and UDP headers, so real radios and tunnels carry it unfragmented.
pub const MAX_DATAGRAM: usize = 1400;

/// A paused run looks again this often whether it may go on.
const PAUSE_POLL: Duration = Duration::from_millis(50);

/// In lockstep, while no controller has answered, the current frame is sent again this often.
const RESEND_UNANSWERED: Duration = Duration::from_millis(100);

/// A bound server, ready to run.
#[derive(Debug)]
pub struct Server {
    cfg: ServerConfig,
    fleet: Fleet,
    links: Links,
    outbox: Outbox,
    tlog: Tlog,
    pending: Vec<Outgoing>,
    radio_seq: u8,
    /// Each vehicle's latest frame (bytes, frame ends), repeated in lockstep until its
    /// controller answers: a late agent sees exactly what an early one saw, and a frame or
    /// an answer lost on the way costs a resend, not the step's timeout.
    last_frame: Vec<(Vec<u8>, Vec<usize>)>,
    /// The last frame published to the view, and when.
    last_view: Option<(Instant, Arc<ViewFrame>)>,
}

impl Server {
    /// Generates the world and binds every socket.
    pub async fn bind(mut cfg: ServerConfig) -> std::io::Result<Server> {
        // SITL semantics: a flat drone is forced down and stays down, and episodes do not end
        // (the largest length the config accepts; `max_steps` stops a run).
        cfg.scenario.episode.respawn = false;
        cfg.scenario.episode.steps = 100_000_000;
        let world = Arc::new(World::generate(&cfg.scenario.world));
        let env = Env::with_world(cfg.scenario.clone(), world)
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e.to_string()))?;
        let n = env.drones().len();
        let links = Links::bind(&cfg, n).await?;
        let tlog = Tlog::create(cfg.tlog.as_deref())?;
        let mut fleet = Fleet::powered_up_as(cfg.autopilot, env, cfg.geo, cfg.unix_epoch_us);
        if let Some(every) = cfg.path_every_steps {
            fleet.record_tracks(every);
        }
        Ok(Server {
            fleet,
            links,
            outbox: Outbox::new(n, cfg.signing.clone()),
            tlog,
            pending: Vec::new(),
            radio_seq: 0,
            last_frame: Vec::new(),
            last_view: None,
            cfg,
        })
    }

    /// The bound addresses.
    pub fn addrs(&self) -> &ServerAddrs {
        &self.links.addrs
    }

    /// The env (world, drones, counters).
    pub fn env(&self) -> &Env {
        self.fleet.env()
    }

    /// Runs until `max_steps` or until `shutdown` completes; the tlog is flushed either way.
    pub async fn run(mut self, shutdown: impl Future<Output = ()>) -> std::io::Result<RunSummary> {
        tokio::pin!(shutdown);
        // Initial telemetry so controllers see every vehicle at once.
        self.report_all_initial();
        self.publish_view(true);

        let dt = Duration::from_secs_f64(self.fleet.env().config().drones.decision_dt_s);
        let mut late_ticks = 0u64;
        let mut tick_time = TickTime::default();
        match self.cfg.clock {
            Clock::RealTime { mut speedup } => {
                let mut period = dt.div_f64(speedup.max(1e-3));
                let mut next_tick = Instant::now() + period;
                loop {
                    if self.done() {
                        break;
                    }
                    tokio::select! {
                        // The tick goes before input: a flood of messages must not
                        // starve the clock of the other vehicles.
                        biased;
                        _ = &mut shutdown => break,
                        _ = tokio::time::sleep_until(next_tick) => {
                            if let Some(c) = self.view_control() {
                                if c.speedup != speedup && c.speedup > 0.0 {
                                    speedup = c.speedup;
                                    period = dt.div_f64(speedup.max(1e-3));
                                }
                                if c.paused {
                                    self.drain_inbound();
                                    next_tick = Instant::now() + PAUSE_POLL.min(period);
                                    continue;
                                }
                            }
                            let now = Instant::now();
                            if now > next_tick + period / 2 {
                                late_ticks += 1;
                            }
                            self.drain_inbound();
                            let t = Instant::now();
                            self.tick();
                            tick_time.record(t.elapsed());
                            next_tick += period;
                            if next_tick + period < now {
                                next_tick = now + period; // Fell far behind: do not burst.
                            }
                        }
                        inbound = self.links.rx.recv() => match inbound {
                            Some(i) => { self.inbound(i); self.drain_inbound(); }
                            None => break,
                        },
                    }
                }
            }
            Clock::Lockstep { timeout, startup } => {
                let t0 = Instant::now();
                let n = self.fleet.vehicles().len();
                let mut rule = Lockstep::new(n, timeout, startup, RESEND_UNANSWERED);
                let mut answers = Vec::with_capacity(n);
                'run: loop {
                    if self.done() {
                        break;
                    }
                    let frame_ms = self.fleet.now().as_boot_millis();
                    // Before the first step every vehicle's controller is waited for.
                    let first = self.fleet.env().step_count() == 0;
                    loop {
                        answers.clear();
                        answers.extend(self.fleet.answers());
                        let Verdict::Wait { until, resend } =
                            rule.poll(frame_ms, &answers, first, t0.elapsed())
                        else {
                            break;
                        };
                        tokio::select! {
                            biased;
                            _ = &mut shutdown => break 'run,
                            _ = tokio::time::sleep_until(t0 + until) => if resend {
                                self.resend_unanswered(frame_ms);
                            },
                            inbound = self.links.rx.recv() => match inbound {
                                Some(i) => { self.inbound(i); self.drain_inbound(); }
                                None => break 'run,
                            },
                        }
                    }
                    // A paused view holds the step (the agents wait on their frame).
                    while self.view_control().is_some_and(|c| c.paused) {
                        tokio::select! {
                            biased;
                            _ = &mut shutdown => break 'run,
                            _ = tokio::time::sleep(PAUSE_POLL) => {}
                            inbound = self.links.rx.recv() => match inbound {
                                Some(i) => { self.inbound(i); self.drain_inbound(); }
                                None => break 'run,
                            },
                        }
                    }
                    // An agent sends its radio message before its answer: take every datagram
                    // already queued on the radio socket, so this step sees it, as in-process.
                    self.drain_radio_now();
                    let t = Instant::now();
                    self.tick();
                    tick_time.record(t.elapsed());
                }
            }
        }

        self.publish_view(true);
        self.tlog.flush()?;
        let n = self.fleet.vehicles().len();
        let env = self.fleet.env();
        let mut links = self.links.stats();
        links.sent = self.outbox.sent;
        Ok(RunSummary {
            steps: env.step_count(),
            late_ticks,
            tick_max_us: tick_time.max_us,
            tick_mean_us: tick_time.total_us as f64 / tick_time.count.max(1) as f64,
            counters: env.counters().to_vec(),
            drops: env.drops().to_vec(),
            vehicles: self.fleet.vehicles().iter().map(|v| v.stats).collect(),
            links,
            sim_time: env.time(),
            paths: self
                .fleet
                .take_tracks()
                .map_or_else(|| vec![Vec::new(); n], Tracks::into_paths),
        })
    }

    fn done(&self) -> bool {
        self.cfg
            .max_steps
            .is_some_and(|m| self.fleet.env().step_count() >= m)
    }

    /// Handles what has arrived, at most a bounded batch, so a flood cannot hold the loop.
    fn drain_inbound(&mut self) {
        const MAX_BATCH: usize = 1024;
        for _ in 0..MAX_BATCH {
            let Ok(i) = self.links.rx.try_recv() else {
                return;
            };
            self.inbound(i);
        }
    }

    /// Microseconds since the Unix epoch of the simulated `now`: the tlog's timestamps.
    fn stamp(&self, now: SimTime) -> u64 {
        self.cfg.unix_epoch_us + now.as_micros()
    }

    /// Encodes vehicle `i`'s pending messages into its outbox (and the tlog).
    fn queue_pending(&mut self, i: usize) {
        let sysid = self.fleet.vehicles()[i].sysid();
        let stamp = self.stamp(self.fleet.now());
        self.outbox
            .queue(i, sysid, stamp, &mut self.pending, &mut self.tlog);
    }

    fn report_all_initial(&mut self) {
        for i in 0..self.fleet.vehicles().len() {
            self.fleet.report(i, &mut self.pending);
            self.queue_pending(i);
        }
        self.outbox.snapshot_into(&mut self.last_frame);
        self.flush_all();
    }

    /// Sends the current frame again, byte for byte, to vehicles whose controller has not
    /// answered frame `frame_ms` yet (nothing in the vehicles or the tlog changes).
    fn resend_unanswered(&mut self, frame_ms: u32) {
        for i in 0..self.fleet.vehicles().len() {
            if self.fleet.vehicles()[i].last_answer_ms() == Some(frame_ms) {
                continue;
            }
            if let Some(frame) = self.last_frame.get(i) {
                self.outbox.restore(i, frame);
                self.links.flush(i, &mut self.outbox);
            }
        }
    }

    /// Handles every datagram waiting on the radio socket now, then whatever the socket
    /// tasks already queued.
    fn drain_radio_now(&mut self) {
        for inbound in self.links.radio_now() {
            self.inbound(inbound);
        }
        self.drain_inbound();
    }

    /// One decision step: controls and the world ([`Fleet::step`]), telemetry, the radio.
    fn tick(&mut self) {
        let (outbox, tlog, epoch) = (&mut self.outbox, &mut self.tlog, self.cfg.unix_epoch_us);
        self.fleet.step(&mut self.pending, |i, sysid, now, out| {
            outbox.queue(i, sysid, epoch + now.as_micros(), out, tlog);
        });
        for i in 0..self.fleet.vehicles().len() {
            self.fleet.report(i, &mut self.pending);
            self.queue_pending(i);
        }
        self.relay_radio();
        self.links.expire_gcs_peers();
        if matches!(self.cfg.clock, Clock::Lockstep { .. }) {
            // Kept for re-sending to a controller that has not answered (a lost frame).
            self.outbox.snapshot_into(&mut self.last_frame);
        }
        self.flush_all();
        self.publish_progress();
        self.publish_view(false);
    }

    /// What the view asks, if there is one.
    fn view_control(&self) -> Option<ViewControl> {
        self.cfg.view.as_ref().map(|v| *v.control.borrow())
    }

    /// Publishes the view's frame if [`VIEW_PERIOD`] has passed since the last (or `force`).
    fn publish_view(&mut self, force: bool) {
        let Some(tap) = &self.cfg.view else {
            return;
        };
        let now = Instant::now();
        // Due a period after the last, less a little: ticks exactly a period apart (real
        // time x1) arrive a hair early or late, and each must still be shown.
        let due = self.last_view.as_ref().is_none_or(|(at, _)| {
            now.duration_since(*at) >= VIEW_PERIOD.mul_f64(VIEW_PERIOD_TOLERANCE)
        });
        if !(due || force) {
            return;
        }
        let frame = Arc::new(ViewFrame::of(
            &self.fleet,
            self.last_view.as_ref().map(|(_, f)| f.as_ref()),
        ));
        let _ = tap.frames.send(Arc::clone(&frame));
        self.last_view = Some((now, frame));
    }

    fn publish_progress(&self) {
        if let Some(tx) = &self.cfg.progress {
            let env = self.fleet.env();
            let c = env.counters();
            let _ = tx.send(Progress {
                step: env.step_count(),
                sim_time: env.time(),
                drops: c.iter().map(|c| c.drops).sum(),
                recharges: c.iter().map(|c| c.recharges).sum(),
                out_of_energy: c.iter().map(|c| c.out_of_energy).sum(),
                crashes: c.iter().map(|c| c.crashes).sum(),
                reward: c.iter().map(|c| c.cumulative_reward).sum(),
            });
        }
    }

    /// The radio medium's deliveries of this step, to each agent that has told us its
    /// radio address (`RF_NBR` from the neighbour's sysid).
    fn relay_radio(&mut self) {
        if self.links.radio_sock.is_none() {
            return;
        }
        let now = self.fleet.now();
        let env = self.fleet.env();
        let vehicles = self.fleet.vehicles();
        for (rx, inbox) in env.inboxes().iter().enumerate() {
            let Some(&peer) = self.links.radio_peers.get(&vehicles[rx].sysid()) else {
                continue;
            };
            for m in inbox {
                let l = m.location_enu_m;
                let msg = medium::to_message(
                    RadioPayload::Neighbour([l.x as f32, l.y as f32, l.z as f32]),
                    now.as_micros(),
                );
                let header = MavHeader {
                    system_id: u32::from(vehicles[m.from].sysid()),
                    component_id: RADIO_COMPONENT_ID,
                    sequence: self.radio_seq,
                };
                self.radio_seq = self.radio_seq.wrapping_add(1);
                self.links.send_radio(header, &msg, peer);
            }
        }
    }

    fn inbound(&mut self, inbound: Inbound) {
        let now_us = self.stamp(self.fleet.now());
        let Some(Received {
            link,
            from,
            msgs,
            unknown,
            other_lists,
        }) = self.links.receive(inbound, now_us)
        else {
            return;
        };
        if let Some(key) = self.links.take_new_key() {
            self.outbox.set_key(key);
        }
        for (h, m) in msgs {
            self.record(&h, &m);
            self.route(link, from, &h, &m);
        }
        for u in unknown {
            self.refuse_unknown_command(link, &u);
        }
        for (h, m, mission_type) in other_lists {
            self.record(&h, &m);
            self.answer_other_list(link, &h, &m, mission_type);
        }
    }

    /// The vehicles a message received on `link` may be for: the link's own, or every one
    /// for the ground station's.
    fn vehicles_on(&self, link: Link) -> Vec<usize> {
        match link {
            Link::Agent(i) | Link::Tcp(i, _) => vec![i],
            Link::Gcs => (0..self.fleet.vehicles().len()).collect(),
            Link::Radio => Vec::new(),
        }
    }

    /// Sends `msg` from vehicle `i`'s `component` at once, with `bytes` patched in at payload
    /// offset `at` (a field the dialect lacks).
    fn send_patched(
        &mut self,
        i: usize,
        component: u8,
        msg: &MavMessage,
        (at, bytes): (usize, &[u8]),
    ) {
        let sysid = self.fleet.vehicles()[i].sysid();
        let stamp = self.stamp(self.fleet.now());
        self.outbox.queue_patched(
            i,
            (sysid, component),
            msg,
            (at, bytes),
            stamp,
            &mut self.tlog,
        );
        self.links.flush(i, &mut self.outbox);
    }

    /// A fence or rally list message: every vehicle it is for answers (those lists are empty
    /// here), its reply carrying the same `mission_type`.
    fn answer_other_list(&mut self, link: Link, h: &MavHeader, m: &MavMessage, mission_type: u8) {
        for i in self.vehicles_on(link) {
            let Some(reply) = self.fleet.other_mission_list(i, h, m) else {
                continue;
            };
            let id = mavlink::Message::message_id(&reply);
            if let Some(at) = reforest_bridge::frame::mission_type_offset(id) {
                let autopilot = reforest_bridge::AUTOPILOT_COMPONENT_ID;
                self.send_patched(i, autopilot, &reply, (at, &[mission_type]));
            }
        }
    }

    /// A command of an id the dialect lacks: every vehicle it is for answers UNSUPPORTED
    /// (from its autopilot or its camera, whichever it was sent to) and counts it.
    fn refuse_unknown_command(&mut self, link: Link, u: &reforest_bridge::frame::UnknownCommand) {
        use reforest_bridge::dialect::{COMMAND_ACK_DATA, MavCmd, MavResult};
        // A stand-in id, the real one patched over it: a refusal's result is not zero, so
        // MAVLink 2 never cuts the three-byte payload short.
        let stand_in = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            result: MavResult::MAV_RESULT_UNSUPPORTED,
        });
        for i in self.vehicles_on(link) {
            if let Some(component) = self.fleet.refuse_unknown_command(i, u) {
                self.send_patched(i, component, &stand_in, (0, &u.command.to_le_bytes()));
            }
        }
    }

    fn route(&mut self, link: Link, from: SocketAddr, h: &MavHeader, m: &MavMessage) {
        match link {
            Link::Agent(i) | Link::Tcp(i, _) => self.deliver(i, h, m),
            Link::Gcs => {
                let mut any = false;
                for i in 0..self.fleet.vehicles().len() {
                    if self.fleet.accepts(i, m) {
                        any = true;
                        self.deliver(i, h, m);
                    }
                }
                if !any {
                    self.links.stats.misrouted += 1;
                }
            }
            Link::Radio => {
                let Ok(sysid) = u8::try_from(h.system_id) else {
                    return;
                };
                self.links.radio_peers.insert(sysid, from);
                if let Some(RadioPayload::Memory(v)) = medium::from_message(m) {
                    let vehicles = self.fleet.vehicles();
                    if let Some(i) = vehicles.iter().position(|veh| veh.sysid() == sysid) {
                        let loc = Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2]));
                        self.fleet.set_memory(i, loc);
                    }
                }
            }
        }
    }

    fn deliver(&mut self, i: usize, h: &MavHeader, m: &MavMessage) {
        if !self.fleet.handle(i, h, m, &mut self.pending) {
            self.links.stats.misrouted += 1;
            return;
        }
        self.queue_pending(i);
        self.links.flush(i, &mut self.outbox);
    }

    fn record(&mut self, h: &MavHeader, m: &MavMessage) {
        if self.tlog.is_on() {
            let stamp = self.stamp(self.fleet.now());
            self.tlog
                .entry(stamp, &reforest_bridge::frame::to_bytes(*h, m));
        }
    }

    fn flush_all(&mut self) {
        for i in 0..self.fleet.vehicles().len() {
            self.links.flush(i, &mut self.outbox);
        }
    }
}

#[derive(Debug, Default)]
struct TickTime {
    count: u64,
    total_us: u64,
    max_us: u64,
}

impl TickTime {
    fn record(&mut self, d: Duration) {
        let us = d.as_micros() as u64;
        self.count += 1;
        self.total_us += us;
        self.max_us = self.max_us.max(us);
    }
}
