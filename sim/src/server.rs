//! The SITL vehicle server: the thin tokio layer that puts the env and its vehicles on the
//! network. All behaviour is in [`crate::vehicle`] and [`crate::env`]; this file owns the
//! sockets, the wall clock and the routing.
//!
//! | endpoint (defaults) | direction | carries |
//! |---|---|---|
//! | UDP to `127.0.0.1:14540+i` (PX4 SITL numbering) | vehicle `i` sends there, answers whoever writes to it | vehicle `i`'s traffic: the agent link |
//! | TCP `127.0.0.1:5760+10i` (ArduPilot SITL numbering) | listens | vehicle `i`'s traffic |
//! | UDP to `127.0.0.1:14550` | sends there, answers whoever writes to it | every vehicle's traffic; commands routed by target system (0 = all) |
//! | UDP `127.0.0.1:14600` | listens | the radio medium ([`reforest_bridge::medium`]) |
//!
//! Clocks: real time with a speed-up factor, or lockstep (see the contract in
//! [`reforest_bridge`]). Every frame sent or received can be recorded as a `.tlog`: an
//! 8-byte big-endian microsecond timestamp before each raw frame, as MAVProxy writes them.

use std::collections::HashMap;
use std::future::Future;
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use mavlink::MavHeader;
use nalgebra::Vector3;
use reforest_bridge::SimTime;
use reforest_bridge::dialect::MavMessage;
use reforest_bridge::frame::{self, DecodeStats, FrameDecoder};
use reforest_bridge::geo::GeoOrigin;
use reforest_bridge::medium::{self, RADIO_COMPONENT_ID, RadioPayload};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, UdpSocket};
use tokio::sync::mpsc;
use tokio::time::Instant;

use crate::World;
use crate::config::ScenarioConfig;
use crate::env::{DroneCounters, DropRecord, Env, Tracks};
use crate::vehicle::{Outgoing, Vehicle, VehicleStats, View};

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
    /// Unix time at simulated time zero, microseconds (SYSTEM_TIME, tlog stamps).
    pub unix_epoch_us: u64,
    /// Publish swarm totals here after every step (for a progress display).
    pub progress: Option<tokio::sync::watch::Sender<Progress>>,
    /// Record every drone's position every this many steps (for flight-path pictures).
    pub path_every_steps: Option<u64>,
}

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
            unix_epoch_us: 0,
            progress: None,
            path_every_steps: None,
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

/// Bytes queued for one TCP connection's writer task.
type TcpOut = mpsc::UnboundedSender<Arc<Vec<u8>>>;

/// Largest UDP datagram the server packs frames into, bytes: under a 1500-byte Ethernet MTU
/// with IP and UDP headers, so real radios and tunnels carry it unfragmented.
pub const MAX_DATAGRAM: usize = 1400;

/// In lockstep, while no controller has answered, the current frame is sent again this often.
const RESEND_UNANSWERED: Duration = Duration::from_millis(100);

/// Most GCS peers answered besides the configured destination.
const MAX_GCS_PEERS: usize = 16;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Link {
    Agent(usize),
    Tcp(usize, u64),
    Gcs,
    Radio,
}

#[derive(Debug)]
enum Inbound {
    Bytes {
        link: Link,
        from: SocketAddr,
        bytes: Vec<u8>,
    },
    TcpOpen {
        vehicle: usize,
        conn: u64,
        tx: mpsc::UnboundedSender<Arc<Vec<u8>>>,
    },
    TcpClosed {
        vehicle: usize,
        conn: u64,
    },
}

/// A bound server, ready to run.
#[derive(Debug)]
pub struct Server {
    cfg: ServerConfig,
    env: Env,
    vehicles: Vec<Vehicle>,
    agent_socks: Vec<Arc<UdpSocket>>,
    agent_peer: Vec<Option<SocketAddr>>,
    gcs_sock: Option<Arc<UdpSocket>>,
    gcs_peers: Vec<SocketAddr>,
    radio_sock: Option<Arc<UdpSocket>>,
    radio_peers: HashMap<u8, SocketAddr>,
    tcp_conns: Vec<Vec<(u64, TcpOut)>>,
    tcp_decoders: HashMap<(usize, u64), FrameDecoder>,
    seq: Vec<[u8; 256]>,
    /// Encoded frames waiting to be sent, per vehicle, and where each frame ends.
    outbox: Vec<Vec<u8>>,
    outbox_ends: Vec<Vec<usize>>,
    radio_seq: u8,
    addrs: ServerAddrs,
    rx: mpsc::UnboundedReceiver<Inbound>,
    /// Held so that `rx` stays open even with no socket tasks.
    _tx: mpsc::UnboundedSender<Inbound>,
    tlog: Option<std::io::BufWriter<std::fs::File>>,
    stats: LinkStats,
    pending: Vec<Outgoing>,
    buf: Vec<u8>,
    tracks: Option<Tracks>,
    /// Each vehicle's first telemetry (bytes, frame ends), repeated in lockstep until its
    /// controller answers: a late agent sees exactly what an early one saw.
    initial: Vec<(Vec<u8>, Vec<usize>)>,
}

/// Hands received bytes to the main loop; false once the server has stopped.
fn forward(
    tx: &mpsc::UnboundedSender<Inbound>,
    link: Link,
    from: SocketAddr,
    bytes: &[u8],
) -> bool {
    tx.send(Inbound::Bytes {
        link,
        from,
        bytes: bytes.to_vec(),
    })
    .is_ok()
}

fn spawn_udp_reader(sock: Arc<UdpSocket>, link: Link, tx: mpsc::UnboundedSender<Inbound>) {
    tokio::spawn(async move {
        let mut buf = vec![0u8; 65_536];
        loop {
            match sock.recv_from(&mut buf).await {
                Ok((n, from)) => {
                    if !forward(&tx, link, from, &buf[..n]) {
                        return;
                    }
                }
                // ICMP "port unreachable" from a peer that is not listening yet: keep going.
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => continue,
                Err(_) => return,
            }
        }
    });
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
        let (tx, rx) = mpsc::unbounded_channel();
        let mut addrs = ServerAddrs::default();

        let mut agent_socks = Vec::new();
        if !cfg.agent_out.is_empty() {
            for i in 0..n {
                let sock = Arc::new(UdpSocket::bind(cfg.agent_bind).await?);
                addrs.agent.push(sock.local_addr()?);
                spawn_udp_reader(sock.clone(), Link::Agent(i), tx.clone());
                agent_socks.push(sock);
            }
        }
        for (i, addr) in cfg.tcp_listen.iter().enumerate().take(n) {
            let listener = TcpListener::bind(addr).await?;
            addrs.tcp.push(listener.local_addr()?);
            let tx = tx.clone();
            tokio::spawn(async move {
                let mut next_conn = 0u64;
                while let Ok((stream, _)) = listener.accept().await {
                    let _ = stream.set_nodelay(true);
                    let conn = next_conn;
                    next_conn += 1;
                    let from = stream
                        .peer_addr()
                        .unwrap_or_else(|_| SocketAddr::from(([0, 0, 0, 0], 0)));
                    let (mut read, mut write) = stream.into_split();
                    let (out_tx, mut out_rx) = mpsc::unbounded_channel::<Arc<Vec<u8>>>();
                    if tx
                        .send(Inbound::TcpOpen {
                            vehicle: i,
                            conn,
                            tx: out_tx,
                        })
                        .is_err()
                    {
                        return;
                    }
                    tokio::spawn(async move {
                        while let Some(bytes) = out_rx.recv().await {
                            if write.write_all(&bytes).await.is_err() {
                                return;
                            }
                        }
                    });
                    let tx = tx.clone();
                    tokio::spawn(async move {
                        let mut buf = vec![0u8; 16_384];
                        loop {
                            match read.read(&mut buf).await {
                                Ok(0) | Err(_) => {
                                    let _ = tx.send(Inbound::TcpClosed { vehicle: i, conn });
                                    return;
                                }
                                Ok(k) => {
                                    if !forward(&tx, Link::Tcp(i, conn), from, &buf[..k]) {
                                        return;
                                    }
                                }
                            }
                        }
                    });
                }
            });
        }
        let gcs_sock = match cfg.gcs_out {
            Some(_) => {
                let sock = Arc::new(UdpSocket::bind(cfg.gcs_bind).await?);
                addrs.gcs = Some(sock.local_addr()?);
                spawn_udp_reader(sock.clone(), Link::Gcs, tx.clone());
                Some(sock)
            }
            None => None,
        };
        let radio_sock = match cfg.radio_listen {
            Some(addr) => {
                let sock = Arc::new(UdpSocket::bind(addr).await?);
                addrs.radio = Some(sock.local_addr()?);
                spawn_udp_reader(sock.clone(), Link::Radio, tx.clone());
                Some(sock)
            }
            None => None,
        };
        let tlog = match &cfg.tlog {
            Some(p) => Some(std::io::BufWriter::new(std::fs::File::create(p)?)),
            None => None,
        };
        let vehicles = (0..n)
            .map(|i| Vehicle::new(i, cfg.geo, cfg.unix_epoch_us))
            .collect();
        Ok(Server {
            env,
            vehicles,
            agent_peer: vec![None; agent_socks.len()],
            agent_socks,
            gcs_sock,
            gcs_peers: Vec::new(),
            radio_sock,
            radio_peers: HashMap::new(),
            tcp_conns: vec![Vec::new(); n],
            tcp_decoders: HashMap::new(),
            seq: vec![[0u8; 256]; n],
            outbox: vec![Vec::with_capacity(4096); n],
            outbox_ends: vec![Vec::with_capacity(64); n],
            radio_seq: 0,
            addrs,
            rx,
            _tx: tx,
            tlog,
            stats: LinkStats::default(),
            pending: Vec::new(),
            buf: Vec::with_capacity(512),
            tracks: cfg.path_every_steps.map(|every| Tracks::new(n, every)),
            initial: Vec::new(),
            cfg,
        })
    }

    /// The bound addresses.
    pub fn addrs(&self) -> &ServerAddrs {
        &self.addrs
    }

    /// The env (world, drones, counters).
    pub fn env(&self) -> &Env {
        &self.env
    }

    /// Runs until `max_steps` or until `shutdown` completes; the tlog is flushed either way.
    pub async fn run(mut self, shutdown: impl Future<Output = ()>) -> std::io::Result<RunSummary> {
        tokio::pin!(shutdown);
        // Initial telemetry so controllers see every vehicle at once.
        self.report_all_initial();

        let dt = Duration::from_secs_f64(self.env.config().drones.decision_dt_s);
        let mut late_ticks = 0u64;
        let mut tick_time = TickTime::default();
        let mut live = vec![false; self.vehicles.len()];
        match self.cfg.clock {
            Clock::RealTime { speedup } => {
                let period = dt.div_f64(speedup.max(1e-3));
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
                        inbound = self.rx.recv() => match inbound {
                            Some(i) => { self.inbound(i); self.drain_inbound(); }
                            None => break,
                        },
                    }
                }
            }
            Clock::Lockstep { timeout, startup } => 'run: loop {
                if self.done() {
                    break;
                }
                let frame_ms = self.env.time().as_boot_millis();
                // Before the first step every vehicle's controller is waited for.
                let starting = self.env.step_count() == 0;
                let deadline = Instant::now() + if starting { startup } else { timeout };
                loop {
                    for (i, v) in self.vehicles.iter().enumerate() {
                        if v.last_answer_ms() == Some(frame_ms) {
                            live[i] = true;
                        }
                    }
                    let waiting = self
                        .vehicles
                        .iter()
                        .zip(&live)
                        .any(|(v, &l)| (l || starting) && v.last_answer_ms() != Some(frame_ms));
                    let any_live = live.iter().any(|&l| l);
                    if any_live && !waiting {
                        break;
                    }
                    if Instant::now() >= deadline {
                        for (i, v) in self.vehicles.iter().enumerate() {
                            if v.last_answer_ms() != Some(frame_ms) {
                                live[i] = false;
                            }
                        }
                        break;
                    }
                    // Controllers still starting: repeat the frame every so often so a late
                    // listener can answer this step.
                    let resend = starting || !any_live;
                    let wake = if resend {
                        deadline.min(Instant::now() + RESEND_UNANSWERED)
                    } else {
                        deadline
                    };
                    tokio::select! {
                        biased;
                        _ = &mut shutdown => break 'run,
                        _ = tokio::time::sleep_until(wake) => if resend {
                            if starting { self.resend_initial(frame_ms) } else { self.resend_frame() }
                        },
                        inbound = self.rx.recv() => match inbound {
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
            },
        }

        if let Some(t) = self.tlog.as_mut() {
            t.flush()?;
        }
        let n = self.env.drones().len();
        Ok(RunSummary {
            steps: self.env.step_count(),
            late_ticks,
            tick_max_us: tick_time.max_us,
            tick_mean_us: tick_time.total_us as f64 / tick_time.count.max(1) as f64,
            counters: self.env.counters().to_vec(),
            drops: self.env.drops().to_vec(),
            vehicles: self.vehicles.iter().map(|v| v.stats).collect(),
            links: self.stats,
            sim_time: self.env.time(),
            paths: self
                .tracks
                .map_or_else(|| vec![Vec::new(); n], Tracks::into_paths),
        })
    }

    fn done(&self) -> bool {
        self.cfg
            .max_steps
            .is_some_and(|m| self.env.step_count() >= m)
    }

    /// Handles what has arrived, at most a bounded batch, so a flood cannot hold the loop.
    fn drain_inbound(&mut self) {
        const MAX_BATCH: usize = 1024;
        for _ in 0..MAX_BATCH {
            let Ok(i) = self.rx.try_recv() else { return };
            self.inbound(i);
        }
    }

    /// Runs `f` on vehicle `i` with its view of the world, then queues what it emitted.
    fn with_vehicle<R>(
        &mut self,
        i: usize,
        f: impl FnOnce(&mut Vehicle, &View<'_>, &crate::camera::Frame, &mut Vec<Outgoing>) -> R,
    ) -> R {
        let d = self.env.drones()[i].clone();
        let frame = self.env.frames()[i];
        let mut out = std::mem::take(&mut self.pending);
        let view = View {
            drone: &d,
            world: self.env.world(),
            limits: self.env.limits(),
        };
        let r = f(&mut self.vehicles[i], &view, &frame, &mut out);
        self.pending = out;
        self.send_pending(i);
        r
    }

    fn report_all_initial(&mut self) {
        let now = self.env.time();
        for i in 0..self.vehicles.len() {
            self.with_vehicle(i, |v, view, frame, out| {
                v.report(now, view, &Default::default(), frame, out)
            });
        }
        self.initial = self
            .outbox
            .iter()
            .cloned()
            .zip(self.outbox_ends.iter().cloned())
            .collect();
        self.flush_all();
    }

    /// Sends the first telemetry again, byte for byte, to vehicles whose controller has not
    /// answered frame `frame_ms` yet (nothing in the vehicles or the tlog changes).
    fn resend_initial(&mut self, frame_ms: u32) {
        for i in 0..self.vehicles.len() {
            if self.vehicles[i].last_answer_ms() == Some(frame_ms) {
                continue;
            }
            if let Some((bytes, ends)) = self.initial.get(i) {
                self.outbox[i].clone_from(bytes);
                self.outbox_ends[i].clone_from(ends);
                self.flush(i);
            }
        }
    }

    /// Handles every datagram waiting on the radio socket now, then whatever the socket
    /// tasks already queued.
    fn drain_radio_now(&mut self) {
        if let Some(sock) = self.radio_sock.clone() {
            let mut buf = std::mem::take(&mut self.buf);
            buf.resize(65_536, 0);
            while let Ok((n, from)) = sock.try_recv_from(&mut buf) {
                self.inbound(Inbound::Bytes {
                    link: Link::Radio,
                    from,
                    bytes: buf[..n].to_vec(),
                });
            }
            self.buf = buf;
        }
        self.drain_inbound();
    }

    fn resend_frame(&mut self) {
        let now = self.env.time();
        for i in 0..self.vehicles.len() {
            self.with_vehicle(i, |v, view, _, out| v.frame_messages(now, view, out));
        }
        self.flush_all();
    }

    /// One decision step: controls, the world, telemetry, the radio.
    fn tick(&mut self) {
        let now = self.env.time();
        let mut controls = Vec::with_capacity(self.vehicles.len());
        for i in 0..self.vehicles.len() {
            controls.push(self.with_vehicle(i, |v, view, _, out| v.control(now, view, out)));
        }
        let outcomes = self.env.step_controls(&controls).drones.to_vec();
        let now = self.env.time();
        for (i, outcome) in outcomes.iter().enumerate() {
            self.with_vehicle(i, |v, view, frame, out| {
                v.report(now, view, outcome, frame, out)
            });
        }
        self.relay_radio(now);
        self.flush_all();
        self.record_progress();
    }

    fn record_progress(&mut self) {
        let step = self.env.step_count();
        if let Some(tracks) = &mut self.tracks {
            tracks.record(&self.env);
        }
        if let Some(tx) = &self.cfg.progress {
            let c = self.env.counters();
            let _ = tx.send(Progress {
                step,
                sim_time: self.env.time(),
                drops: c.iter().map(|c| c.drops).sum(),
                recharges: c.iter().map(|c| c.recharges).sum(),
                out_of_energy: c.iter().map(|c| c.out_of_energy).sum(),
                crashes: c.iter().map(|c| c.crashes).sum(),
                reward: c.iter().map(|c| c.cumulative_reward).sum(),
            });
        }
    }

    fn relay_radio(&mut self, now: SimTime) {
        let Some(sock) = self.radio_sock.clone() else {
            return;
        };
        for (rx, inbox) in self.env.inboxes().iter().enumerate() {
            let Some(&peer) = self.radio_peers.get(&self.vehicles[rx].sysid()) else {
                continue;
            };
            for m in inbox {
                let l = m.location_enu_m;
                let msg = medium::to_message(
                    RadioPayload::Neighbour([l.x as f32, l.y as f32, l.z as f32]),
                    now.as_micros(),
                );
                let header = MavHeader {
                    system_id: u32::from(self.vehicles[m.from].sysid()),
                    component_id: RADIO_COMPONENT_ID,
                    sequence: self.radio_seq,
                };
                self.radio_seq = self.radio_seq.wrapping_add(1);
                self.buf.clear();
                frame::encode(header, &msg, &mut self.buf);
                let _ = sock.try_send_to(&self.buf, peer);
                self.stats.radio_relayed += 1;
            }
        }
    }

    fn inbound(&mut self, inbound: Inbound) {
        match inbound {
            Inbound::TcpOpen { vehicle, conn, tx } => {
                self.tcp_conns[vehicle].push((conn, tx));
                self.tcp_decoders
                    .insert((vehicle, conn), FrameDecoder::new());
            }
            Inbound::TcpClosed { vehicle, conn } => {
                self.tcp_conns[vehicle].retain(|(c, _)| *c != conn);
                if let Some(d) = self.tcp_decoders.remove(&(vehicle, conn)) {
                    add_stats(&mut self.stats.decode, &d.stats);
                }
            }
            Inbound::Bytes { link, from, bytes } => {
                let mut msgs = Vec::new();
                match link {
                    Link::Tcp(v, c) => {
                        if let Some(d) = self.tcp_decoders.get_mut(&(v, c)) {
                            d.push(&bytes);
                            while let Some(r) = d.next_frame() {
                                if let Ok(m) = r {
                                    msgs.push(m);
                                }
                            }
                        }
                    }
                    _ => frame::decode_datagram(&bytes, &mut self.stats.decode, |h, m| {
                        msgs.push((h, m))
                    }),
                }
                // Answer whoever talks to us, as ArduPilot's udpin does (a bounded set).
                match link {
                    Link::Agent(i) if Some(&from) != self.cfg.agent_out.get(i) => {
                        self.agent_peer[i] = Some(from)
                    }
                    Link::Gcs
                        if Some(from) != self.cfg.gcs_out
                            && !self.gcs_peers.contains(&from)
                            && self.gcs_peers.len() < MAX_GCS_PEERS =>
                    {
                        self.gcs_peers.push(from)
                    }
                    _ => {}
                }
                for (h, m) in msgs {
                    self.record(&h, &m);
                    self.route(link, from, &h, &m);
                }
            }
        }
    }

    fn route(&mut self, link: Link, from: SocketAddr, h: &MavHeader, m: &MavMessage) {
        match link {
            Link::Agent(i) | Link::Tcp(i, _) => self.deliver(i, h, m),
            Link::Gcs => {
                let mut any = false;
                for i in 0..self.vehicles.len() {
                    if self.vehicles[i].accepts(m) {
                        any = true;
                        self.deliver(i, h, m);
                    }
                }
                if !any {
                    self.stats.misrouted += 1;
                }
            }
            Link::Radio => {
                let Ok(sysid) = u8::try_from(h.system_id) else {
                    return;
                };
                self.radio_peers.insert(sysid, from);
                if let Some(RadioPayload::Memory(v)) = medium::from_message(m) {
                    if let Some(i) = self.vehicles.iter().position(|veh| veh.sysid() == sysid) {
                        let loc = Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2]));
                        self.env.drone_mut(i).memory_enu_m = Some(loc);
                    }
                }
            }
        }
    }

    fn deliver(&mut self, i: usize, h: &MavHeader, m: &MavMessage) {
        if !self.vehicles[i].accepts(m) {
            self.stats.misrouted += 1;
            return;
        }
        let now = self.env.time();
        self.with_vehicle(i, |v, view, _, out| v.handle(now, h, m, view, out));
        self.flush(i);
    }

    fn record(&mut self, h: &MavHeader, m: &MavMessage) {
        if self.tlog.is_some() {
            let stamp = self.tlog_stamp();
            tlog_entry(&mut self.tlog, stamp, &frame::to_bytes(*h, m));
        }
    }

    /// Microseconds since the Unix epoch of the simulated now: the tlog's timestamps.
    fn tlog_stamp(&self) -> u64 {
        self.cfg.unix_epoch_us + self.env.time().as_micros()
    }

    /// Encodes vehicle `i`'s pending messages into its outbox (and the tlog).
    fn send_pending(&mut self, i: usize) {
        let sysid = self.vehicles[i].sysid();
        let stamp = self.tlog_stamp();
        for o in self.pending.drain(..) {
            let seq = &mut self.seq[i][usize::from(o.component)];
            let header = MavHeader {
                system_id: u32::from(sysid),
                component_id: o.component,
                sequence: *seq,
            };
            *seq = seq.wrapping_add(1);
            let start = self.outbox[i].len();
            frame::encode(header, &o.msg, &mut self.outbox[i]);
            self.outbox_ends[i].push(self.outbox[i].len());
            self.stats.sent += 1;
            tlog_entry(&mut self.tlog, stamp, &self.outbox[i][start..]);
        }
    }

    /// Sends vehicle `i`'s outbox on all of its links: UDP datagrams packed with whole frames
    /// up to [`MAX_DATAGRAM`] bytes (one syscall per datagram, not per message, which is what
    /// lets one core carry 100 vehicles), the whole buffer on TCP.
    fn flush(&mut self, i: usize) {
        if self.outbox[i].is_empty() {
            return;
        }
        let bytes = std::mem::take(&mut self.outbox[i]);
        let ends = std::mem::take(&mut self.outbox_ends[i]);
        let mut start = 0;
        let mut k = 0;
        while k < ends.len() {
            // Take frames while they fit (a single frame always goes, whatever its size).
            let mut end = ends[k];
            k += 1;
            while k < ends.len() && ends[k] - start <= MAX_DATAGRAM {
                end = ends[k];
                k += 1;
            }
            let datagram = &bytes[start..end];
            if let Some(sock) = self.agent_socks.get(i) {
                if let Some(to) = self.cfg.agent_out.get(i) {
                    let _ = sock.try_send_to(datagram, *to);
                }
                if let Some(peer) = self.agent_peer[i] {
                    let _ = sock.try_send_to(datagram, peer);
                }
            }
            if let Some(sock) = &self.gcs_sock {
                if let Some(to) = self.cfg.gcs_out {
                    let _ = sock.try_send_to(datagram, to);
                }
                for peer in &self.gcs_peers {
                    let _ = sock.try_send_to(datagram, *peer);
                }
            }
            start = end;
        }
        if !self.tcp_conns[i].is_empty() {
            let shared = Arc::new(bytes.clone());
            self.tcp_conns[i].retain(|(_, tx)| tx.send(shared.clone()).is_ok());
        }
        let mut bytes = bytes;
        bytes.clear();
        self.outbox[i] = bytes;
        let mut ends = ends;
        ends.clear();
        self.outbox_ends[i] = ends;
    }

    fn flush_all(&mut self) {
        for i in 0..self.vehicles.len() {
            self.flush(i);
        }
    }
}

/// Appends one tlog entry: the 8-byte big-endian timestamp, then the raw frame.
fn tlog_entry(tlog: &mut Option<std::io::BufWriter<std::fs::File>>, stamp_us: u64, frame: &[u8]) {
    if let Some(t) = tlog.as_mut() {
        let _ = t.write_all(&stamp_us.to_be_bytes());
        let _ = t.write_all(frame);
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

fn add_stats(a: &mut DecodeStats, b: &DecodeStats) {
    a.frames += b.frames;
    a.garbage_bytes += b.garbage_bytes;
    a.bad_frames += b.bad_frames;
    a.unknown_messages += b.unknown_messages;
}
