//! `reforest sim`: the simulator and its MAVLink vehicles, waiting for controllers.

use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use reforest_bridge::Autopilot;
use reforest_bridge::geo::GeoOrigin;
use reforest_sim::server::{Clock, Server, ServerConfig};

/// Which autopilot the vehicles are (`sim`, `sitl`) or the link talks to (`agent`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AutopilotArg {
    /// ArduPilot Copter: boots in STABILIZE; external control in GUIDED.
    Ardupilot,
    /// PX4 multicopter: boots in Hold; external control in OFFBOARD.
    Px4,
}

impl From<AutopilotArg> for Autopilot {
    fn from(a: AutopilotArg) -> Autopilot {
        match a {
            AutopilotArg::Ardupilot => Autopilot::ArduPilot,
            AutopilotArg::Px4 => Autopilot::Px4,
        }
    }
}

impl AutopilotArg {
    /// As a `reforest agent` argument.
    pub fn to_arg(self) -> String {
        match self {
            AutopilotArg::Ardupilot => "--autopilot=ardupilot".into(),
            AutopilotArg::Px4 => "--autopilot=px4".into(),
        }
    }
}

/// Arguments of `reforest sim`.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// Number of drones (vehicles), sysids 1..=N.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=250))]
    drones: u32,
    /// What every vehicle presents itself as: ArduPilot Copter, or a PX4 multicopter as PX4
    /// SITL (HEARTBEAT autopilot PX4, its custom modes, OFFBOARD rules, parameter names;
    /// docs/px4.md).
    #[arg(long, value_enum, default_value_t = AutopilotArg::Ardupilot)]
    autopilot: AutopilotArg,
    /// Scenario seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Terrain difficulty, 1 to 10.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u8).range(1..=10))]
    difficulty: u8,
    /// Scenario TOML file; the flags above override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Run this many times faster than real time.
    #[arg(long, default_value_t = 1.0)]
    speedup: f64,
    /// Lockstep: advance one decision step only when every live controller has answered.
    #[arg(long, conflicts_with = "speedup")]
    lockstep: bool,
    /// Lockstep: wall milliseconds to wait for a silent controller before stepping without it.
    #[arg(long, default_value_t = 1000)]
    lockstep_timeout_ms: u64,
    /// Address to bind and send on (loopback by default; nothing leaves the machine).
    #[arg(long, default_value = "127.0.0.1")]
    bind: IpAddr,
    /// Vehicle i sends its agent link to UDP port BASE+i.
    #[arg(long, default_value_t = 14540)]
    agent_port: u16,
    /// Vehicle i listens on TCP port BASE+10i (0: no TCP).
    #[arg(long, default_value_t = 5760)]
    tcp_port: u16,
    /// GCS destination for every vehicle's traffic ("none" to disable).
    #[arg(long, default_value = "127.0.0.1:14550")]
    gcs: String,
    /// UDP port of the radio medium (0: no radio).
    #[arg(long, default_value_t = 14600)]
    radio_port: u16,
    /// Record every frame to this .tlog file.
    #[arg(long)]
    tlog: Option<PathBuf>,
    /// MAVLink 2 signing: a file holding the 32-byte key as 64 hex characters, or one line of
    /// passphrase (hashed with SHA-256, as MAVProxy's `signing setup PASSPHRASE`). Every
    /// vehicle then signs what it sends and accepts only frames signed with the key.
    #[arg(long, value_name = "FILE")]
    signing_key: Option<PathBuf>,
    #[command(flatten)]
    faults: LinkFaultArgs,
    /// Stop after this many decision steps (default: run until Ctrl-C).
    #[arg(long)]
    steps: Option<u64>,
    /// A drone whose battery runs flat stays down for good, as in `reforest sitl` and `eval`.
    /// By default, once it is landed and disarmed on the station's pad (within its service
    /// radius), it is recharged and loaded there and can fly again.
    #[arg(long)]
    flat_stays_flat: bool,
    #[command(flatten)]
    area: AreaArgs,
    #[command(flatten)]
    view: crate::view::ViewArg,
}

/// Where the operating area (the simulator's map) lies on the globe: its centre at height 0.
/// `reforest sim` places the world there; `reforest agent` takes the same numbers to express
/// the vehicle's positions in the area's frame, as a real deployment sets its area.
#[derive(Debug, Clone, Copy, Args)]
pub struct AreaArgs {
    /// The operating area's centre (the map centre): latitude, degrees.
    #[arg(long, default_value_t = GeoOrigin::default().lat_deg, allow_negative_numbers = true)]
    pub lat: f64,
    /// The area's centre: longitude, degrees.
    #[arg(long, default_value_t = GeoOrigin::default().lon_deg, allow_negative_numbers = true)]
    pub lon: f64,
    /// The area's height 0 (the map's lowest point) above mean sea level, m.
    #[arg(long, default_value_t = GeoOrigin::default().alt_m, allow_negative_numbers = true)]
    pub alt: f64,
}

impl AreaArgs {
    /// As a geodetic origin; an error for a latitude or longitude off the globe.
    pub fn origin(&self) -> Result<GeoOrigin> {
        if !(-90.0..=90.0).contains(&self.lat) || !(-180.0..=180.0).contains(&self.lon) {
            bail!(
                "--lat {} / --lon {}: expected a latitude in -90..90 and a longitude in -180..180",
                self.lat,
                self.lon
            );
        }
        if !self.alt.is_finite() {
            bail!("--alt {}: expected a finite altitude in metres", self.alt);
        }
        Ok(GeoOrigin {
            lat_deg: self.lat,
            lon_deg: self.lon,
            alt_m: self.alt,
        })
    }

    /// The same, as `reforest agent` arguments.
    pub fn of(geo: &GeoOrigin) -> Vec<String> {
        vec![
            format!("--lat={}", geo.lat_deg),
            format!("--lon={}", geo.lon_deg),
            format!("--alt={}", geo.alt_m),
        ]
    }
}

/// Runs `reforest sim`.
pub fn run(args: &SimArgs) -> Result<()> {
    if !(args.speedup > 0.0 && args.speedup <= 1000.0) {
        bail!(
            "--speedup {} is out of range: expected more than 0 and at most 1000",
            args.speedup
        );
    }
    let geo = args.area.origin()?;
    let mut scenario = crate::load_scenario(args.config.as_ref())?;
    scenario.world.seed = args.seed;
    scenario.world.difficulty = args.difficulty;
    scenario.drones.count = args.drones as usize;
    scenario.episode.recharge_flat = !args.flat_stays_flat;
    scenario.validate()?;
    let clock = if args.lockstep {
        Clock::Lockstep {
            timeout: Duration::from_millis(args.lockstep_timeout_ms.max(1)),
            // Controllers started by hand may never all come: wait no longer than a step.
            startup: Duration::from_millis(args.lockstep_timeout_ms.max(1)),
        }
    } else {
        Clock::RealTime {
            speedup: args.speedup,
        }
    };
    let n = scenario.drones.count;
    let mut cfg = ServerConfig::sitl(scenario, clock);
    let at = |port: u32| -> Result<SocketAddr> {
        let port = u16::try_from(port).with_context(|| {
            format!("port {port} is beyond 65535: lower the base port or the drone count")
        })?;
        Ok(SocketAddr::new(args.bind, port))
    };
    cfg.agent_out = (0..n as u32)
        .map(|i| at(u32::from(args.agent_port) + i))
        .collect::<Result<_>>()?;
    cfg.agent_bind = SocketAddr::new(args.bind, 0);
    cfg.tcp_listen = if args.tcp_port == 0 {
        Vec::new()
    } else {
        (0..n as u32)
            .map(|i| at(u32::from(args.tcp_port) + 10 * i))
            .collect::<Result<_>>()?
    };
    cfg.gcs_out = match args.gcs.as_str() {
        "none" => None,
        s => Some(s.parse().with_context(|| {
            format!("--gcs {s:?}: expected IP:PORT like 127.0.0.1:14550, or none")
        })?),
    };
    cfg.gcs_bind = SocketAddr::new(args.bind, 0);
    cfg.radio_listen = (args.radio_port != 0).then(|| SocketAddr::new(args.bind, args.radio_port));
    cfg.tlog = args.tlog.clone();
    cfg.max_steps = args.steps;
    cfg.signing = load_signing_key(args.signing_key.as_deref())?;
    cfg.link_faults = args.faults.faults(clock)?;
    if !args.bind.is_loopback() && cfg.signing.is_none() {
        tracing::warn!(
            "--bind {} without --signing-key: anyone who can reach this address can command, reconfigure or disarm every vehicle (MAVLink is unauthenticated without signing)",
            args.bind
        );
    }
    cfg.geo = geo;
    cfg.autopilot = args.autopilot.into();
    cfg.unix_epoch_us = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0);

    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(async move {
        let mut server_cfg = cfg.clone();
        let view = crate::view::listen_for(&args.view, &mut server_cfg, args.speedup, args.lockstep).await?;
        let server = Server::bind(server_cfg).await.context("binding the simulator's sockets (is another `reforest sim` running?)")?;
        let view = match view {
            Some(v) => Some(v.serve(server.env())?),
            None => None,
        };
        let a = server.addrs();
        let st = server.env().world().station.pos_enu_m;
        say!(
            "reforest sim: {n} {} vehicles (sysid 1..={n}), seed {}, difficulty {}, station at ({:.0} E, {:.0} N), {}",
            match args.autopilot {
                AutopilotArg::Ardupilot => "ArduCopter",
                AutopilotArg::Px4 => "PX4",
            },
            args.seed,
            args.difficulty,
            st.x,
            st.y,
            match clock {
                Clock::Lockstep { timeout, .. } => format!("lockstep (timeout {} ms)", timeout.as_millis()),
                Clock::RealTime { speedup } => format!("real time x{speedup}"),
            }
        );
        if let (Some(first), Some(last)) = (cfg.agent_out.first(), cfg.agent_out.last()) {
            say!("  agent links: UDP to {first} .. {last}");
        }
        if let (Some(first), Some(last)) = (a.tcp.first(), a.tcp.last()) {
            say!("  TCP:         {first} .. {last}");
        }
        if let Some(g) = cfg.gcs_out {
            say!("  GCS:         UDP to {g} (all vehicles), e.g. mavproxy.py --master=udpin:{g}");
        }
        if let Some(r) = a.radio {
            say!("  radio:       UDP {r}");
        }
        if let Some(t) = &cfg.tlog {
            say!("  tlog:        {}", t.display());
        }
        if let Some(v) = view {
            say!("  view:        http://{v}/");
        }
        say!("Ctrl-C stops.");
        let stop = std::cell::Cell::new(None);
        let summary = server
            .run(async { stop.set(Some(shutdown_signal().await)) })
            .await?;
        let drops: u64 = summary.counters.iter().map(|c| c.drops).sum();
        say!(
            "stopped after {} steps ({:.1} s simulated): {} seeds dropped, {} frames sent, {} bad frames, {} late ticks",
            summary.steps,
            summary.sim_time.as_secs_f64(),
            drops,
            summary.links.sent,
            summary.links.decode.bad_frames,
            summary.late_ticks
        );
        if view.is_some() {
            // Time for the page to hear that the run ended.
            tokio::time::sleep(crate::view::END_GRACE).await;
        }
        let l = &summary.links;
        if l.dropped_datagrams + l.tcp_slow_disconnects > 0 {
            say!(
                "  floods: {} datagrams dropped at a full queue, {} TCP clients disconnected for not reading",
                l.dropped_datagrams,
                l.tcp_slow_disconnects
            );
        }
        if cfg.signing.is_some() {
            say!(
                "  signing: refused {} unsigned, {} wrongly signed, {} replayed frames",
                l.signing.unsigned,
                l.signing.bad_signature,
                l.signing.stale
            );
        }
        match stop.get() {
            Some(s) => Err(crate::Exit::new(
                s.exit_code(),
                format!("interrupted by {} after {} steps", s.name(), summary.steps),
            )
            .into()),
            None => Ok(()),
        }
    })
}

/// Faults injected on the agent links (`reforest sim` and `reforest sitl`).
#[derive(Debug, Clone, clap::Args)]
pub struct LinkFaultArgs {
    /// Fault injection: chance that a datagram between a vehicle and its controller is lost
    /// (both directions; drawn from the scenario seed).
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    link_loss: f64,
    /// Fault injection: delay of every datagram on the agent links, simulated milliseconds
    /// (wall milliseconds with --lockstep).
    #[arg(long, default_value_t = 0.0, value_name = "MS")]
    link_latency_ms: f64,
    /// Fault injection: each delay varies by up to this, uniformly, milliseconds.
    #[arg(long, default_value_t = 0.0, value_name = "MS")]
    link_jitter_ms: f64,
    /// Fault injection: chance that a datagram arrives twice.
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    link_duplicate: f64,
}

impl LinkFaultArgs {
    /// The faults, their delays in wall time for `clock`.
    pub fn faults(&self, clock: Clock) -> Result<reforest_sim::server::faults::LinkFaults> {
        for (flag, ms) in [
            ("--link-latency-ms", self.link_latency_ms),
            ("--link-jitter-ms", self.link_jitter_ms),
        ] {
            if !(0.0..=60_000.0).contains(&ms) {
                bail!("{flag} {ms}: expected 0 to 60000 ms");
            }
        }
        let scale = match clock {
            Clock::RealTime { speedup } => 1.0 / speedup,
            Clock::Lockstep { .. } => 1.0,
        };
        let wall = |ms: f64| std::time::Duration::from_secs_f64(ms * scale / 1000.0);
        let f = reforest_sim::server::faults::LinkFaults {
            loss: self.link_loss,
            latency: wall(self.link_latency_ms),
            jitter: wall(self.link_jitter_ms),
            duplicate: self.link_duplicate,
        };
        f.check().map_err(anyhow::Error::msg)?;
        Ok(f)
    }
}

/// The signing key of `--signing-key FILE`, if given.
pub fn load_signing_key(
    path: Option<&std::path::Path>,
) -> Result<Option<reforest_bridge::signing::SigningKey>> {
    path.map(|p| {
        reforest_bridge::signing::SigningKey::load(p)
            .with_context(|| format!("--signing-key {}", p.display()))
    })
    .transpose()
}

/// The signal that stopped a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// SIGINT (Ctrl-C).
    Interrupt,
    /// SIGTERM.
    Terminate,
}

impl Stop {
    /// The shell's exit status for a process ended by this signal: 128 + its number.
    pub fn exit_code(self) -> u8 {
        match self {
            Stop::Interrupt => 130,
            Stop::Terminate => 143,
        }
    }

    /// The signal's name.
    pub fn name(self) -> &'static str {
        match self {
            Stop::Interrupt => "SIGINT",
            Stop::Terminate => "SIGTERM",
        }
    }
}

/// Completes on SIGINT or SIGTERM, saying which.
pub async fn shutdown_signal() -> Stop {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(s) => s,
                Err(_) => {
                    let _ = ctrl_c.await;
                    return Stop::Interrupt;
                }
            };
        tokio::select! {
            _ = ctrl_c => Stop::Interrupt,
            _ = term.recv() => Stop::Terminate,
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
        Stop::Interrupt
    }
}
