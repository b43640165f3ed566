//! `reforest bench`: headline speeds a user can compare across machines.

use std::time::{Duration, Instant};

use anyhow::Result;
use clap::{Args, Subcommand};
use nalgebra::Vector3;
use reforest_sim::world::config::ScenarioConfig;
use reforest_sim::world::env::{Action, Env, steer_towards};
use reforest_sim::{World, render};

/// Arguments of `reforest bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: BenchWhat,
}

#[derive(Debug, Subcommand)]
enum BenchWhat {
    /// World core on one thread: generation time, and drone-steps per second (one drone-step is
    /// one 0.1 s decision step with 10 physics steps of the PID layer), with and without the camera.
    World {
        /// Seconds to measure each case for.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Drones in the swarm.
        #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=1000))]
        drones: u32,
        /// Scenario seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// SITL server: (a) share of late ticks for many vehicles in real time on one core,
    /// (b) lockstep steps/s against an in-process responder, (c) COMMAND_LONG -> COMMAND_ACK
    /// round trip on loopback.
    Sitl {
        /// Vehicles of the real-time case (a).
        #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u32).range(1..=250))]
        vehicles: u32,
        /// Wall seconds of the real-time and lockstep cases.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Vehicles of the lockstep case (b).
        #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=250))]
        lockstep_vehicles: u32,
        /// Round trips of case (c).
        #[arg(long, default_value_t = 2000)]
        round_trips: u32,
    },
    /// Training binding by itself: agent-steps/s of the batched env (world, vehicle core and
    /// agent core per drone, observations built), its actions the scripted baseline's,
    /// computed outside the timing.
    Train {
        /// Threads the worlds step on (the trainer's default: the cores, at most 2).
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..=64))]
        threads: Option<u32>,
        /// Seconds to measure for.
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
        /// Worlds stepped side by side (the recipe's 16).
        #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u32).range(1..=256))]
        worlds: u32,
        /// Drones per world.
        #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=100))]
        drones: u32,
    },
    /// ONNX policy: (a) inference latency per backend, batch 1 and 10, for the reference
    /// model (or `--model FILE`), and the resident memory after 100,000 more decisions; (b)
    /// lockstep SITL with agent processes flying it: swarm-steps/s and each agent's peak
    /// memory.
    Policy(crate::bench_policy::PolicyBenchArgs),
    /// MAVLink framing under hostile bytes: decoding cost per byte of the worst patterns
    /// known (nothing but start markers, maximum-length headers with bad checksums, nested
    /// headers) against random bytes with valid frames among them, one 65,000-byte datagram
    /// at a time.
    Framing {
        /// Datagrams decoded per pattern (the median is reported).
        #[arg(long, default_value_t = 200)]
        repeats: u32,
    },
    /// Faulty links: `reforest sitl` with the scripted swarm in real time (x10), clean and
    /// with 20 % loss, 50 ms latency, 20 ms jitter and 5 % duplicates on every agent link:
    /// drops, recharges, crashes and the agents' fate side by side.
    Faults {
        /// Decision steps of each run.
        #[arg(long, default_value_t = 3000)]
        steps: u64,
        /// Drones.
        #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=100))]
        drones: u32,
    },
}

/// Runs `reforest bench`.
pub fn run(args: &BenchArgs) -> Result<()> {
    match &args.what {
        BenchWhat::World {
            seconds,
            drones,
            seed,
        } => world(*seconds, *drones as usize, *seed),
        BenchWhat::Sitl {
            vehicles,
            seconds,
            lockstep_vehicles,
            round_trips,
        } => crate::bench_sitl::run(
            *vehicles as usize,
            *seconds,
            *lockstep_vehicles as usize,
            *round_trips as usize,
        ),
        BenchWhat::Train {
            threads,
            seconds,
            worlds,
            drones,
        } => train(
            threads.map(|t| t as usize),
            *seconds,
            *worlds as usize,
            *drones as usize,
        ),
        BenchWhat::Policy(a) => crate::bench_policy::run(a),
        BenchWhat::Framing { repeats } => framing(*repeats as usize),
        BenchWhat::Faults { steps, drones } => faults(*steps, *drones),
    }
}

fn faults(steps: u64, drones: u32) -> Result<()> {
    use anyhow::Context as _;
    let exe = std::env::current_exe().context("finding the reforest binary")?;
    let faulty = [
        "--link-loss=0.2",
        "--link-latency-ms=50",
        "--link-jitter-ms=20",
        "--link-duplicate=0.05",
    ];
    say!("faults: {drones} scripted drones, {steps} steps, real time x10");
    for (name, flags) in [
        ("clean links", &[][..]),
        ("20 % loss, 50 +- 20 ms, 5 % dup", &faulty[..]),
    ] {
        let dir = tempfile::tempdir()?;
        // Ports the OS has free now: a running `reforest sim` keeps the defaults.
        let base = reforest::free_udp_base(drones as u16 + 1)?;
        let t0 = Instant::now();
        let out = std::process::Command::new(&exe)
            .args(["sitl", "--model", "scripted", "--speedup", "10", "--json"])
            .arg(format!("--drones={drones}"))
            .arg(format!("--steps={steps}"))
            .arg(format!("--agent-port={base}"))
            .arg(format!("--radio-port={}", base + drones as u16))
            .args(flags)
            .arg("--out")
            .arg(dir.path())
            .output()
            .context("running reforest sitl")?;
        let wall = t0.elapsed().as_secs_f64();
        let m: serde_json::Value = serde_json::from_slice(&out.stdout).with_context(|| {
            format!(
                "reforest sitl failed: {}",
                String::from_utf8_lossy(&out.stderr)
            )
        })?;
        let per: &[serde_json::Value] = m["per_drone"].as_array().map_or(&[], Vec::as_slice);
        let sum = |k: &str| per.iter().filter_map(|d| d[k].as_u64()).sum::<u64>();
        let every = |k: &str| per.iter().all(|d| d[k].as_u64().unwrap_or(0) >= 1);
        let agents: &[serde_json::Value] = m["agents"].as_array().map_or(&[], Vec::as_slice);
        let lost = agents.iter().filter(|a| a["status"] == "died").count();
        let restarts: u64 = agents.iter().filter_map(|a| a["restarts"].as_u64()).sum();
        say!(
            "  {name:<34} drops {:>3} (every drone: {}), recharges {:>3} (every drone: {}), crashes {}, out of energy {}, agents lost {lost}, restarts {restarts}, {wall:.0} s",
            sum("drops"),
            if every("drops") { "yes" } else { "no" },
            sum("recharges"),
            if every("recharges") { "yes" } else { "no" },
            sum("crashes"),
            sum("out_of_energy"),
        );
    }
    Ok(())
}

fn framing(repeats: usize) -> Result<()> {
    use reforest_bridge::frame::{DecodeStats, decode_datagram, hostile, to_bytes};
    let n = 65_000;
    // Random bytes with a valid HEARTBEAT every 1000 bytes, as a busy link carries.
    let mut random = hostile::noise(n, 11);
    let beat = to_bytes(
        reforest_bridge::vocab::GROUND_STATION,
        &reforest_bridge::vocab::companion_heartbeat(),
    );
    for k in (0..n - beat.len()).step_by(1000) {
        random[k..k + beat.len()].copy_from_slice(&beat);
    }
    let median_ns_per_byte = |bytes: &[u8]| {
        let mut t: Vec<f64> = (0..repeats.max(1))
            .map(|_| {
                let t0 = Instant::now();
                decode_datagram(bytes, &mut DecodeStats::default(), |_, _| {});
                t0.elapsed().as_secs_f64() * 1e9 / bytes.len() as f64
            })
            .collect();
        t.sort_by(f64::total_cmp);
        t[t.len() / 2]
    };
    let base = median_ns_per_byte(&random);
    say!("framing: median decode cost per byte, {repeats} datagrams of {n} bytes each");
    say!(
        "  {:<42} {base:>7.2} ns/byte  (1.0x)",
        "random bytes with valid frames"
    );
    for (name, bytes) in hostile::patterns(n) {
        let c = median_ns_per_byte(&bytes);
        say!(
            "  {name:<42} {c:>7.2} ns/byte  ({:.1}x), {:.0} MB/s on one core",
            c / base,
            1e3 / c
        );
    }
    Ok(())
}

fn train(threads: Option<usize>, seconds: f64, worlds: usize, drones: usize) -> Result<()> {
    use reforest_train::{Buffers, VecEnv, VecEnvConfig};

    // One seed: no world is generated ahead in the background while the timing runs.
    let cfg = VecEnvConfig {
        seeds: vec![0],
        worlds,
        drones,
        ..Default::default()
    };
    let mut env = match threads {
        Some(t) => VecEnv::with_threads(cfg, t)?,
        None => VecEnv::new(cfg)?,
    };
    let n = env.num_agents();
    let mut out = Buffers::new(n);
    let (mut cont, mut disc) = (vec![0.0f32; 3 * n], vec![0i64; 2 * n]);
    env.reset(&mut out)?;
    let (mut stepping, mut steps, mut decisions) = (Duration::ZERO, 0u64, 0u64);
    let budget = Duration::from_secs_f64(seconds.max(0.1));
    let start = Instant::now();
    while stepping < budget && start.elapsed() < 4 * budget {
        out.scripted_actions(&mut cont, &mut disc);
        decisions += out.active.iter().filter(|&&a| a).count() as u64;
        let t0 = Instant::now();
        env.step(&cont, &disc, &mut out)?;
        stepping += t0.elapsed();
        steps += 1;
    }
    let agent_steps = steps * n as u64;
    say!(
        "training binding: {:.0} agent-steps/s on {} thread(s) ({worlds} worlds x {drones} \
         drones, {steps} steps, {:.0} % of them decisions)",
        agent_steps as f64 / stepping.as_secs_f64(),
        env.threads(),
        100.0 * decisions as f64 / agent_steps.max(1) as f64
    );
    Ok(())
}

fn world(seconds: f64, drones: usize, seed: u64) -> Result<()> {
    let mut cfg = ScenarioConfig::default();
    cfg.world.seed = seed;
    cfg.drones.count = drones;
    cfg.validate()?;

    let mut gen_s = Vec::new();
    let mut world = None;
    for _ in 0..3 {
        let t0 = Instant::now();
        world = Some(World::generate(&cfg.world));
        gen_s.push(t0.elapsed().as_secs_f64());
    }
    gen_s.sort_by(f64::total_cmp);
    let world = std::sync::Arc::new(world.expect("generated three times"));
    say!(
        "world generation: {:.3} s median of 3 (seed {seed}, difficulty {}, {} m grid, {} trees)",
        gen_s[1],
        cfg.world.difficulty,
        cfg.world.cell_m,
        world.trees.len()
    );

    for camera in [true, false] {
        let mut c = cfg.clone();
        c.drones.camera = camera;
        c.episode.steps = 100_000_000;
        let mut env = Env::with_world(c, world.clone())?;
        // Each drone roams between sample waypoints at 30 m, the way a policy would.
        let targets = render::sample_positions(&world, 64, seed);
        let mut goal: Vec<usize> = (0..drones).collect();
        let mut actions = vec![Action::default(); drones];
        let budget = Duration::from_secs_f64(seconds.max(0.1));
        let mut steps = 0u64;
        let t0 = Instant::now();
        while t0.elapsed() < budget {
            for _ in 0..100 {
                for (i, d) in env.drones().iter().enumerate() {
                    let t: Vector3<f64> = targets[goal[i] % targets.len()];
                    if (d.flight.pos_enu_m.xy() - t.xy()).norm() < 15.0 {
                        goal[i] += 7;
                    }
                    actions[i] = steer_towards(d, t, 30.0);
                }
                env.step(&actions);
                steps += 1;
            }
        }
        let rate = (steps * drones as u64) as f64 / t0.elapsed().as_secs_f64();
        say!(
            "drone-steps/s: {:.0}   ({drones} drones, {} Hz physics, camera {})",
            rate,
            cfg.drones.physics_hz,
            if camera { "on" } else { "off" }
        );
    }
    Ok(())
}
