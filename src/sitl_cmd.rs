//! `reforest sitl`: the simulator in this process, one `reforest agent` process per drone.

use std::fmt::Write as _;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use reforest_sim::render;
use reforest_sim::server::{Clock, Progress, RunSummary, Server, ServerConfig};

use crate::supervise::Supervisor;
use reforest_sim::world::env::DroneCounters;
use reforest_sim::world::reward::{VALUE_FAR_M, VALUE_NEAR_M};

/// Arguments of `reforest sitl`.
#[derive(Debug, Args)]
pub struct SitlArgs {
    /// Drones, one agent process each.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=100))]
    drones: u32,
    /// The vehicles' autopilot (see `reforest sim --autopilot`); the agents fly it as such.
    #[arg(long, value_enum, default_value_t = crate::sim_cmd::AutopilotArg::Ardupilot)]
    autopilot: crate::sim_cmd::AutopilotArg,
    #[command(flatten)]
    policy: crate::model_cmd::PolicyArgs,
    /// Decision steps to run (0.1 s each).
    #[arg(long, default_value_t = 3000)]
    steps: u64,
    /// Scenario seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Terrain difficulty, 1 to 10.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u8).range(1..=10))]
    difficulty: u8,
    /// Times real time (ignored with --lockstep).
    #[arg(long, default_value_t = 10.0)]
    speedup: f64,
    /// Lockstep: as fast as the agents answer, deterministic timing.
    #[arg(long)]
    lockstep: bool,
    /// Run folder (created; files in it are replaced).
    #[arg(long, default_value = "out/sitl")]
    out: PathBuf,
    /// Print metrics.json to stdout at the end instead of the summary.
    #[arg(long)]
    json: bool,
    /// First UDP port of the agent links (vehicle i sends to PORT+i).
    #[arg(long, default_value_t = 14540)]
    agent_port: u16,
    /// UDP port of the radio medium.
    #[arg(long, default_value_t = 14600)]
    radio_port: u16,
    /// GCS destination to mirror all traffic to (for MAVProxy / QGroundControl), or none.
    #[arg(long, default_value = "none")]
    gcs: String,
    /// Restart an agent that exits or is killed, up to this many times each (0: never; its
    /// drone is then left to its lost-controller failsafe, RTL).
    #[arg(long, default_value_t = 3, value_name = "N")]
    restart_agents: u32,
    /// MAVLink 2 signing (see `reforest sim --signing-key`): the simulator and every agent
    /// sign with this key and accept only frames signed with it.
    #[arg(long, value_name = "FILE")]
    signing_key: Option<PathBuf>,
    #[command(flatten)]
    faults: crate::sim_cmd::LinkFaultArgs,
    #[command(flatten)]
    view: crate::view::ViewArg,
}

/// A memory line (`VmRSS:`, `VmHWM:`) of `/proc/PROC/status` (`PROC` a pid or `self`), MB.
pub(crate) fn proc_status_mb(proc: &str, field: &str) -> Option<f64> {
    let status = std::fs::read_to_string(format!("/proc/{proc}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Runs `reforest sitl`.
pub fn run(args: &SitlArgs) -> Result<()> {
    if !(args.lockstep || args.speedup > 0.0 && args.speedup <= 1000.0) {
        bail!(
            "--speedup {} is out of range: expected more than 0 and at most 1000",
            args.speedup
        );
    }
    if args.steps == 0 {
        bail!("--steps 0: expected at least one decision step");
    }
    // Load the policy once here so a bad model fails before any process starts.
    drop(args.policy.load(0, args.seed)?);
    // Bad fault flags and every port this run will bind, before anything starts and before
    // the run folder exists.
    args.faults.faults(Clock::RealTime { speedup: 1.0 })?;
    ports_free(args)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating run folder {}", args.out.display()))?;
    // An MA policy flies as it was trained (`--comms`): no radio, the medium silent.
    let comms = args.policy.communicates()?;
    let scenario = scenario(args.seed, args.difficulty, args.drones as usize, comms)?;
    let n = args.drones as usize;
    let clock = if args.lockstep {
        Clock::Lockstep {
            timeout: Duration::from_secs(2),
            // Every agent process must be up (and its policy loaded) before the first step.
            startup: Duration::from_secs(60),
        }
    } else {
        Clock::RealTime {
            speedup: args.speedup,
        }
    };
    let lo = |port: u32| -> Result<SocketAddr> {
        let port = u16::try_from(port).context("port beyond 65535: lower --agent-port")?;
        Ok(SocketAddr::from(([127, 0, 0, 1], port)))
    };
    let mut cfg = ServerConfig::sitl(scenario, clock);
    cfg.agent_out = (0..n as u32)
        .map(|i| lo(u32::from(args.agent_port) + i))
        .collect::<Result<_>>()?;
    cfg.tcp_listen = Vec::new();
    cfg.autopilot = args.autopilot.into();
    cfg.gcs_out = match args.gcs.as_str() {
        "none" => None,
        s => Some(
            s.parse()
                .with_context(|| format!("--gcs {s:?}: expected IP:PORT or none"))?,
        ),
    };
    cfg.radio_listen = Some(lo(u32::from(args.radio_port))?);
    let tlog = args.out.join("run.tlog");
    cfg.tlog = Some(tlog.clone());
    cfg.max_steps = Some(args.steps);
    cfg.path_every_steps = Some(reforest_sim::world::env::TRACK_EVERY_STEPS);
    cfg.unix_epoch_us = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0);
    cfg.signing = crate::sim_cmd::load_signing_key(args.signing_key.as_deref())?;
    cfg.link_faults = args.faults.faults(clock)?;
    // Agents run from this directory too, but an absolute path survives any change.
    let signing_key = match &args.signing_key {
        Some(p) => Some(
            std::fs::canonicalize(p).with_context(|| format!("--signing-key {}", p.display()))?,
        ),
        None => None,
    };
    let (tx, mut rx) = tokio::sync::watch::channel(Progress::default());
    cfg.progress = Some(tx);

    let exe = std::env::current_exe().context("finding the reforest binary to start agents")?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let stop = std::cell::Cell::new(None::<crate::sim_cmd::Stop>);
    let result = rt.block_on(async {
        let mut server_cfg = cfg.clone();
        let view = crate::view::listen_for(&args.view, &mut server_cfg, args.speedup, args.lockstep).await?;
        let server = Server::bind(server_cfg).await.context("binding the simulator's sockets (is another sim running? try --agent-port / --radio-port)")?;
        let world = server.env().world().clone();
        let view = match view {
            Some(v) => Some(v.serve(server.env())?),
            None => None,
        };
        if let Some(v) = view {
            eprintln!("reforest sitl: view at http://{v}/");
        }
        let mut agents = Supervisor::new(exe, args.restart_agents);
        for i in 0..n {
            let mut agent_args = vec![
                format!("--connect=udpin:{}", cfg.agent_out[i]),
                format!("--sysid={}", i + 1),
                format!("--seed={}", args.seed),
                args.autopilot.to_arg(),
            ];
            agent_args.extend(crate::sim_cmd::AreaArgs::of(&cfg.geo));
            agent_args.extend(args.policy.to_args()?);
            if comms {
                agent_args.push(format!("--radio=sim:127.0.0.1:{}", args.radio_port));
            }
            if let Some(k) = &signing_key {
                agent_args.push(format!("--signing-key={}", k.display()));
            }
            let sysid = u8::try_from(i + 1).context("at most 255 drones")?;
            agents.start(sysid, agent_args, &args.out.join(format!("agent_{}.log", i + 1)))?;
        }
        let bar = if args.json { ProgressBar::hidden() } else { ProgressBar::new(args.steps) };
        bar.set_style(
            ProgressStyle::with_template("{bar:30} {pos}/{len} steps  {msg}  [{elapsed_precise}]").unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        let first_step = std::cell::Cell::new(None::<(Instant, u64)>);
        // Progress, and the agents watched: one that dies is reported and restarted (not
        // once the run is being stopped).
        let watch = async {
            let mut look = tokio::time::interval(SUPERVISE_EVERY);
            let mut step = 0;
            loop {
                tokio::select! {
                    changed = rx.changed() => {
                        if changed.is_err() {
                            break;
                        }
                        let p = *rx.borrow();
                        step = p.step;
                        if p.step >= 1 && first_step.get().is_none() {
                            first_step.set(Some((Instant::now(), p.step)));
                        }
                        bar.set_position(p.step);
                        bar.set_message(format!(
                            "sim {:.0} s  drops {}  recharges {}  out of energy {}  crashes {}  reward {:.1}",
                            p.sim_time.as_secs_f64(),
                            p.drops,
                            p.recharges,
                            p.out_of_energy,
                            p.crashes,
                            p.reward
                        ));
                    }
                    _ = look.tick() => {
                        for line in agents.poll(step, stop.get().is_none()) {
                            tracing::warn!("{line}");
                        }
                    }
                }
            }
        };
        let shutdown = async {
            stop.set(Some(crate::sim_cmd::shutdown_signal().await));
        };
        let run = server.run(shutdown);
        tokio::pin!(run);
        let summary = tokio::select! {
            s = &mut run => s,
            _ = watch => run.await,
        };
        bar.finish_and_clear();
        if view.is_some() {
            // Time for the page to hear that the run ended.
            tokio::time::sleep(crate::view::END_GRACE).await;
        }
        // Whatever happened, the agents are stopped (SIGTERM first) before the files are
        // written, so their logs end with their final stats line.
        for line in agents.poll(summary.as_ref().map_or(0, |s| s.steps), false) {
            tracing::warn!("{line}");
        }
        agents.stop(Duration::from_secs(3));
        let summary = summary?;
        // Speed after the first step, so process start-up and policy loading do not count.
        let speed = first_step.get().map(|(t, first)| {
            let s = t.elapsed().as_secs_f64();
            summary.steps.saturating_sub(first) as f64 / s.max(1e-9)
        });
        Ok::<_, anyhow::Error>((summary, world, speed, agents))
    });
    let (summary, world, speed, agents) = result?;
    let interrupted = stop.get();

    let failures = agents.failures();
    let mut metrics = metrics_json(args, &summary, comms);
    metrics["swarm_steps_per_s"] = serde_json::json!(speed);
    metrics["agent_peak_rss_mb"] = serde_json::json!(agents.peak_mb());
    metrics["agents"] = agents.report();
    metrics["interrupted"] = serde_json::json!(interrupted.is_some());
    metrics["autopilot"] = serde_json::json!(match args.autopilot {
        crate::sim_cmd::AutopilotArg::Ardupilot => "ardupilot",
        crate::sim_cmd::AutopilotArg::Px4 => "px4",
    });
    drop(agents);
    let json = serde_json::to_string_pretty(&metrics)?;
    write(&args.out.join("metrics.json"), json.as_bytes())?;
    write(
        &args.out.join("metrics.csv"),
        metrics_csv(&summary.counters).as_bytes(),
    )?;
    let summary_text = summary_txt(args, &summary, comms);
    write(&args.out.join("summary.txt"), summary_text.as_bytes())?;
    let img = render::flight_paths(&world, &summary.paths, &summary.drops, 900);
    write(&args.out.join("flight_paths.png"), &img.encode_png())?;
    if args.json {
        say!("{json}");
    } else {
        say!("{summary_text}");
        say!(
            "run folder: {} (run.tlog, metrics.json, metrics.csv, summary.txt, flight_paths.png, agent_*.log)",
            args.out.display()
        );
    }
    if let Some(stop) = interrupted {
        return Err(crate::Exit::new(
            stop.exit_code(),
            format!(
                "interrupted by {} after {} steps; the run folder {} is complete",
                stop.name(),
                summary.steps,
                args.out.display()
            ),
        )
        .into());
    }
    if !failures.is_empty() {
        bail!(
            "{} (metrics.json lists every agent's exits)",
            failures.join("; ")
        );
    }
    Ok(())
}

/// How often the agents are looked at.
const SUPERVISE_EVERY: Duration = Duration::from_millis(200);

/// The scenario a `sitl` run flies (and `reforest view RUN_DIR` regenerates from its
/// `metrics.json`): the defaults with the run's seed, difficulty, drones and radio.
pub fn scenario(
    seed: u64,
    difficulty: u8,
    drones: usize,
    comms: bool,
) -> Result<reforest_sim::ScenarioConfig> {
    let mut scenario = reforest_sim::ScenarioConfig::default();
    scenario.world.seed = seed;
    scenario.world.difficulty = difficulty;
    scenario.drones.count = drones;
    scenario.radio.enabled = comms;
    scenario.validate()?;
    Ok(scenario)
}

/// Fails, naming the port and the flag that sets it, when a port this run must bind is taken.
fn ports_free(args: &SitlArgs) -> Result<()> {
    let taken = |port: u32| {
        u16::try_from(port)
            .ok()
            .is_some_and(|p| std::net::UdpSocket::bind(("127.0.0.1", p)).is_err())
    };
    if taken(u32::from(args.radio_port)) {
        bail!(
            "UDP port {} (the radio medium, --radio-port) is already in use on 127.0.0.1: is another reforest sim or sitl running? Choose a free port with --radio-port",
            args.radio_port
        );
    }
    for i in 0..args.drones {
        let port = u32::from(args.agent_port) + i;
        if port > u32::from(u16::MAX) {
            bail!(
                "--agent-port {} with {} drones needs ports beyond 65535: lower --agent-port",
                args.agent_port,
                args.drones
            );
        }
        if taken(port) {
            bail!(
                "UDP port {port} (agent {}'s link, --agent-port {} + {i}) is already in use on 127.0.0.1: is another reforest sim or sitl running? Choose a free range with --agent-port",
                i + 1,
                args.agent_port
            );
        }
    }
    Ok(())
}

fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// Planting precision of one drone: mean distance of its drops to the nearest tree, and the
/// share of drops inside the rewarded band.
fn precision(c: &DroneCounters) -> (Option<f64>, Option<f64>) {
    let d: Vec<f64> = c
        .drop_tree_distances_m
        .iter()
        .copied()
        .filter(|d| d.is_finite())
        .collect();
    if c.drop_tree_distances_m.is_empty() {
        return (None, None);
    }
    let mean = (!d.is_empty()).then(|| d.iter().sum::<f64>() / d.len() as f64);
    let inside = c
        .drop_tree_distances_m
        .iter()
        .filter(|&&d| (VALUE_NEAR_M..=VALUE_FAR_M).contains(&d))
        .count();
    (
        mean,
        Some(inside as f64 / c.drop_tree_distances_m.len() as f64),
    )
}

fn totals(counters: &[DroneCounters]) -> DroneCounters {
    let mut t = DroneCounters::default();
    for c in counters {
        t.cumulative_reward += c.cumulative_reward;
        t.drops += c.drops;
        t.drop_proximity_reward += c.drop_proximity_reward;
        t.distance_bonus_reward += c.distance_bonus_reward;
        t.return_reward += c.return_reward;
        t.battery_reward += c.battery_reward;
        t.out_of_energy += c.out_of_energy;
        t.recharges += c.recharges;
        t.crashes += c.crashes;
        t.fence_hits += c.fence_hits;
        t.distance_flown_m += c.distance_flown_m;
        t.drop_tree_distances_m
            .extend_from_slice(&c.drop_tree_distances_m);
    }
    t
}

fn metrics_json(args: &SitlArgs, s: &RunSummary, comms: bool) -> serde_json::Value {
    let row = |c: &DroneCounters| {
        let (mean, inside) = precision(c);
        let mut v = serde_json::to_value(c).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.remove("drop_tree_distances_m");
            o.insert("mean_drop_tree_distance_m".into(), serde_json::json!(mean));
            o.insert("drops_in_band_share".into(), serde_json::json!(inside));
        }
        v
    };
    serde_json::json!({
        "model": args.policy.model,
        "communication": comms,
        "seed": args.seed,
        "difficulty": args.difficulty,
        "drones": args.drones,
        "steps": s.steps,
        "sim_time_s": s.sim_time.as_secs_f64(),
        "clock": if args.lockstep { "lockstep".to_string() } else { format!("real time x{}", args.speedup) },
        "per_drone": s.counters.iter().map(row).collect::<Vec<_>>(),
        "totals": row(&totals(&s.counters)),
        "frames_sent": s.links.sent,
        "radio_relayed": s.links.radio_relayed,
        "bad_frames": s.links.decode.bad_frames,
        "dropped_datagrams": s.links.dropped_datagrams,
        "signing_refused": {
            "unsigned": s.links.signing.unsigned,
            "bad_signature": s.links.signing.bad_signature,
            "stale": s.links.signing.stale,
        },
        "signing": args.signing_key.is_some(),
        "late_ticks": s.late_ticks,
    })
}

fn metrics_csv(counters: &[DroneCounters]) -> String {
    let mut out = String::from(
        "drone,cumulative_reward,drops,drop_proximity_reward,distance_bonus_reward,return_reward,battery_reward,out_of_energy,recharges,crashes,fence_hits,distance_flown_m,mean_drop_tree_distance_m,drops_in_band_share\n",
    );
    let t = totals(counters);
    let rows = counters
        .iter()
        .enumerate()
        .map(|(i, c)| ((i + 1).to_string(), c))
        .chain(std::iter::once(("total".to_string(), &t)));
    for (name, c) in rows {
        let (mean, inside) = precision(c);
        let opt = |v: Option<f64>| v.map(|x| format!("{x:.3}")).unwrap_or_default();
        let _ = writeln!(
            out,
            "{name},{:.4},{},{:.4},{:.4},{:.4},{:.4},{},{},{},{},{:.1},{},{}",
            c.cumulative_reward,
            c.drops,
            c.drop_proximity_reward,
            c.distance_bonus_reward,
            c.return_reward,
            c.battery_reward,
            c.out_of_energy,
            c.recharges,
            c.crashes,
            c.fence_hits,
            c.distance_flown_m,
            opt(mean),
            opt(inside)
        );
    }
    out
}

fn summary_txt(args: &SitlArgs, s: &RunSummary, comms: bool) -> String {
    let t = totals(&s.counters);
    let (mean, inside) = precision(&t);
    let mut out = String::new();
    let _ = writeln!(
        out,
        "reforest sitl: {} drones flying {:?} (radio {}), seed {}, difficulty {}, {} steps ({:.0} s simulated)",
        args.drones,
        args.policy.model,
        if comms { "on" } else { "off" },
        args.seed,
        args.difficulty,
        s.steps,
        s.sim_time.as_secs_f64()
    );
    let _ = writeln!(out, "  seeds dropped      {}", t.drops);
    let _ = writeln!(
        out,
        "  cumulative reward  {:.2}  (drop {:.2}, distance bonus {:.2}, return {:.2}, battery {:.2})",
        t.cumulative_reward,
        t.drop_proximity_reward,
        t.distance_bonus_reward,
        t.return_reward,
        t.battery_reward
    );
    let _ = writeln!(out, "  recharges          {}", t.recharges);
    let _ = writeln!(out, "  out of energy      {}", t.out_of_energy);
    let _ = writeln!(out, "  crashes            {}", t.crashes);
    let _ = writeln!(
        out,
        "  distance flown     {:.1} km",
        t.distance_flown_m / 1000.0
    );
    match (mean, inside) {
        (Some(m), Some(i)) => {
            let _ = writeln!(
                out,
                "  planting precision mean {m:.1} m to the nearest tree, {:.0} % inside {VALUE_NEAR_M}-{VALUE_FAR_M} m",
                i * 100.0
            );
        }
        _ => {
            let _ = writeln!(out, "  planting precision (no drops)");
        }
    }
    let _ = write!(
        out,
        "  link               {} frames sent, {} bad frames received, {} late ticks",
        s.links.sent, s.links.decode.bad_frames, s.late_ticks
    );
    out
}
