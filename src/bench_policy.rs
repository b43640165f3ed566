//! `reforest bench policy`: what the ONNX policy costs an agent.
//!
//! (a) Inference latency per backend for the reference model (convolutional, heavier than
//! the trainer's pooled network, so an upper bound for trained policies): batch 1
//! (one agent process) and batch 10 (the in-process evaluator), the median of many calls,
//! through the same `OnnxPolicy::act` an agent runs; then the process's resident memory after
//! `--decisions` more decisions at batch 1 (an agent's day, compressed: it must stay flat).
//! `ort` binds one backend per process, so each backend is timed in a child process
//! (`--latency-only`).
//! (b) Lockstep SITL with N agent processes flying that model: swarm-steps/s after the first
//! step, and each agent process's peak resident memory.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use reforest_agent::mlagents::{ModelSpec, build_model};
use reforest_agent::observation::Observation;
use reforest_agent::onnx_policy::{Actions, Backend, OnnxPolicy};
use reforest_agent::policy::Policy;

/// Arguments of `reforest bench policy`.
#[derive(Debug, Args)]
pub struct PolicyBenchArgs {
    /// The model to time (default: the reference model, written to a temporary file).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Seconds of timing per backend and batch size.
    #[arg(long, default_value_t = 2.0)]
    seconds: f64,
    /// Agent processes of the lockstep SITL case.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=100))]
    drones: u32,
    /// Decision steps of the lockstep SITL case (0 skips it).
    #[arg(long, default_value_t = 2000)]
    steps: u64,
    /// Decisions at batch 1 after timing, for the resident-memory figure (0 skips it).
    #[arg(long, default_value_t = 100_000)]
    decisions: u64,
    /// Time only this backend, in this process, and print JSON (used by the parent run).
    #[arg(long, hide = true, value_parser = crate::model_cmd::parse_backend)]
    latency_only: Option<Backend>,
}

/// Median wall time per `act` call for a batch of `batch`, µs.
fn latency_us(policy: &mut OnnxPolicy, batch: usize, seconds: f64) -> Result<f64> {
    let obs: Vec<Observation> = (0..batch)
        .map(|i| {
            let mut o = Observation::default();
            o.camera.iter_mut().enumerate().for_each(|(k, v)| {
                *v = ((k + i) % 13) as f32 / 12.0;
            });
            o.vector.iter_mut().enumerate().for_each(|(k, v)| {
                *v = ((k + 2 * i) % 7) as f32 / 7.0 - 0.5;
            });
            o
        })
        .collect();
    let mut out = Vec::new();
    for _ in 0..20 {
        policy.act(&obs, &mut out)?; // warm-up
    }
    let budget = Duration::from_secs_f64(seconds.max(0.05));
    let mut samples = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < budget || samples.len() < 50 {
        let t = Instant::now();
        policy.act(&obs, &mut out)?;
        samples.push(t.elapsed().as_secs_f64() * 1e6);
    }
    samples.sort_by(f64::total_cmp);
    Ok(samples[samples.len() / 2])
}

/// Resident memory before and after `decisions` decisions at batch 1 (None without /proc).
fn rss_after(policy: &mut OnnxPolicy, decisions: u64) -> Result<Option<(f64, f64)>> {
    let mut obs = Observation::default();
    let mut out = Vec::new();
    let resident_mb = || crate::sitl_cmd::proc_status_mb("self", "VmRSS:");
    let Some(start) = resident_mb() else {
        return Ok(None);
    };
    for i in 0..decisions {
        obs.vector[0] = (i % 100) as f32 / 100.0;
        policy.act(std::slice::from_ref(&obs), &mut out)?;
    }
    Ok(resident_mb().map(|end| (start, end)))
}

fn reference_model(dir: &Path) -> Result<PathBuf> {
    let p = dir.join("reference.onnx");
    std::fs::write(&p, build_model(&ModelSpec::default()))
        .with_context(|| format!("writing {}", p.display()))?;
    Ok(p)
}

/// Runs `reforest bench policy`.
pub fn run(args: &PolicyBenchArgs) -> Result<()> {
    let tmp = tempfile::tempdir().context("creating a temporary folder")?;
    let model = match &args.model {
        Some(m) => m.clone(),
        None => reference_model(tmp.path())?,
    };
    if let Some(backend) = args.latency_only {
        let mut p = OnnxPolicy::load(&model, backend, Actions::Deterministic)?;
        let b1 = latency_us(&mut p, 1, args.seconds)?;
        let b10 = latency_us(&mut p, 10, args.seconds)?;
        let rss = (args.decisions > 0)
            .then(|| rss_after(&mut p, args.decisions))
            .transpose()?
            .flatten();
        say!(
            "{}",
            serde_json::json!({
                "batch1_us": b1,
                "batch10_us": b10,
                "decisions": args.decisions,
                "rss_start_mb": rss.map(|r| r.0),
                "rss_end_mb": rss.map(|r| r.1),
            })
        );
        return Ok(());
    }
    let exe = std::env::current_exe().context("finding the reforest binary")?;
    say!(
        "policy: {}{}",
        model.display(),
        if args.model.is_none() {
            " (the reference architecture: two stride-2 3x3 convs, 16 and 32 channels; dense 128, 2 x 128)"
        } else {
            ""
        }
    );
    say!("(a) inference, median of calls through OnnxPolicy::act, one thread:");
    for backend in Backend::ALL {
        if !backend.compiled_in() {
            say!(
                "  {:<12} not in this build (feature `onnxruntime`)",
                backend.name()
            );
            continue;
        }
        let out = Command::new(&exe)
            .args(["bench", "policy", "--latency-only", backend.name()])
            .arg(format!("--seconds={}", args.seconds))
            .arg(format!("--decisions={}", args.decisions))
            .arg("--model")
            .arg(&model)
            .output()
            .with_context(|| format!("timing {backend}"))?;
        let text = String::from_utf8_lossy(&out.stdout);
        match serde_json::from_str::<serde_json::Value>(text.trim()) {
            Ok(v) if out.status.success() => {
                let b1 = v["batch1_us"].as_f64().unwrap_or(f64::NAN);
                let b10 = v["batch10_us"].as_f64().unwrap_or(f64::NAN);
                say!(
                    "  {:<12} batch 1: {b1:>7.1} us   batch 10: {b10:>7.1} us ({:.1} us per drone)",
                    backend.name(),
                    b10 / 10.0
                );
                if let (Some(start), Some(end)) =
                    (v["rss_start_mb"].as_f64(), v["rss_end_mb"].as_f64())
                {
                    say!(
                        "  {:<12} resident memory {start:.1} MB, after {} more decisions {end:.1} MB ({:+.2} MB)",
                        "",
                        args.decisions,
                        end - start
                    );
                }
            }
            _ => {
                let err = String::from_utf8_lossy(&out.stderr);
                say!(
                    "  {:<12} not timed: {}",
                    backend.name(),
                    err.trim().trim_start_matches("error: ")
                );
            }
        }
    }
    if args.steps == 0 {
        return Ok(());
    }
    let run_dir = tmp.path().join("sitl");
    let (agent_port, radio_port) = free_ports(args.drones as u16)?;
    let t0 = Instant::now();
    let out = Command::new(&exe)
        .args(["sitl", "--lockstep", "--json", "--backend", "tract"])
        .arg(format!("--drones={}", args.drones))
        .arg(format!("--steps={}", args.steps))
        .arg(format!("--agent-port={agent_port}"))
        .arg(format!("--radio-port={radio_port}"))
        .arg("--model")
        .arg(&model)
        .arg("--out")
        .arg(&run_dir)
        .output()
        .context("running reforest sitl")?;
    if !out.status.success() {
        bail!(
            "reforest sitl failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let wall = t0.elapsed().as_secs_f64();
    let m: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(run_dir.join("metrics.json")).context("reading metrics.json")?,
    )?;
    let speed = m["swarm_steps_per_s"].as_f64().unwrap_or(f64::NAN);
    let mut rss: Vec<f64> = m["agent_peak_rss_mb"]
        .as_array()
        .map(|a| a.iter().filter_map(serde_json::Value::as_f64).collect())
        .unwrap_or_default();
    rss.sort_by(f64::total_cmp);
    say!(
        "(b) lockstep SITL, {} agent processes (tract), {} steps: {speed:.0} swarm-steps/s after the first step ({:.0}x real time; {wall:.1} s wall in all)",
        args.drones,
        args.steps,
        speed / 10.0
    );
    if rss.is_empty() {
        say!("    agent peak RSS: not available on this system");
    } else {
        say!(
            "    agent peak RSS: median {:.1} MB, max {:.1} MB",
            rss[rss.len() / 2],
            rss[rss.len() - 1]
        );
    }
    Ok(())
}

/// A base port with `n` free consecutive UDP ports on loopback, and one more for the radio.
fn free_ports(n: u16) -> Result<(u16, u16)> {
    use std::net::UdpSocket;
    for _ in 0..50 {
        let base = UdpSocket::bind("127.0.0.1:0")?.local_addr()?.port();
        if base < 60_000 && (0..=n).all(|i| UdpSocket::bind(("127.0.0.1", base + i)).is_ok()) {
            return Ok((base, base + n));
        }
    }
    bail!("no {n} consecutive free UDP ports on 127.0.0.1")
}
