//! `reforest agent`: one drone's agent process.

use anyhow::{Result, bail};
use clap::Args;
use reforest_agent::core::AgentConfig;
use reforest_agent::runtime::{self, Link, RuntimeConfig};

use crate::sim_cmd::AutopilotArg;

/// Arguments of `reforest agent`.
#[derive(Debug, Args)]
pub struct AgentArgs {
    /// The vehicle link: udpin:IP:PORT (listen; `reforest sim` vehicle i sends to 127.0.0.1:14540+i)
    /// or udpout:IP:PORT (send there).
    #[arg(long, default_value = "udpin:127.0.0.1:14540")]
    connect: Link,
    #[command(flatten)]
    policy: crate::model_cmd::PolicyArgs,
    /// The vehicle's MAVLink system id.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=255))]
    sysid: u8,
    /// The mesh radio: `sim:IP:PORT` for the simulator's medium (`reforest sim` serves one at
    /// sim:127.0.0.1:14600), or `mesh:GROUP:PORT[@IFACE]` for a UDP multicast/broadcast mesh
    /// that gates by range at the receiver (e.g. mesh:239.255.76.67:14700). None by default.
    #[arg(long)]
    radio: Option<reforest_agent::radio::RadioUrl>,
    /// The vehicle's autopilot: ArduPilot Copter (GUIDED, NAV_TAKEOFF) or PX4 (setpoints
    /// stream first, then OFFBOARD, arm, and a climb in OFFBOARD for the take-off).
    #[arg(long, value_enum, default_value_t = AutopilotArg::Ardupilot)]
    autopilot: AutopilotArg,
    /// Take-off height above ground, m.
    #[arg(long, default_value_t = 20.0)]
    takeoff_alt: f32,
    /// Seed of the policy's draws: the random policy's, and an ONNX policy's samples when it
    /// flies its sampled outputs (`reforest sitl` passes its scenario seed).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Exit (as on SIGTERM) when this process, the one that started the agent, dies: what
    /// `reforest sitl` passes, so that no agent outlives it (Linux).
    #[arg(long, hide = true)]
    parent_pid: Option<u32>,
    /// MAVLink 2 signing of the vehicle link (the key file `reforest sim --signing-key`
    /// takes): sign everything sent, accept only frames signed with the key.
    #[arg(long, value_name = "FILE")]
    signing_key: Option<std::path::PathBuf>,
    #[command(flatten)]
    area: crate::sim_cmd::AreaArgs,
}

/// Runs `reforest agent`.
pub fn run(args: &AgentArgs) -> Result<()> {
    if !(args.takeoff_alt > 0.0 && args.takeoff_alt <= 120.0) {
        bail!(
            "--takeoff-alt {} is out of range: expected more than 0 and at most 120 m",
            args.takeoff_alt
        );
    }
    if let Some(parent) = args.parent_pid {
        exit_with_parent(parent)?;
    }
    let policy = args.policy.load(args.seed, args.seed)?;
    let mut core = AgentConfig::new(args.sysid);
    core.autopilot = args.autopilot.into();
    core.takeoff_alt_m = args.takeoff_alt;
    core.area_centre = args.area.origin()?;
    // An MA policy was trained with an empty inbox: it flies without the radio.
    let radio = match (&args.radio, args.policy.communicates()?) {
        (Some(url), false) => {
            tracing::warn!(
                "--comms off (the policy was trained without communication): not using the radio {url:?}"
            );
            None
        }
        (radio, _) => *radio,
    };
    let cfg = RuntimeConfig {
        link: args.connect,
        radio,
        core,
        signing: crate::sim_cmd::load_signing_key(args.signing_key.as_deref())?,
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let stats = rt.block_on(runtime::run(cfg, policy, async {
        crate::sim_cmd::shutdown_signal().await;
    }))?;
    say!(
        "agent {}: {} frames, {} decisions, {} drops ({} refused), {} take-offs",
        args.sysid,
        stats.frames,
        stats.decisions,
        stats.drops,
        stats.drops_refused,
        stats.takeoffs
    );
    Ok(())
}

/// Asks the kernel for SIGTERM when the parent dies, then checks the parent is still
/// `parent` (it may have died before the request).
#[cfg(target_os = "linux")]
fn exit_with_parent(parent: u32) -> Result<()> {
    use rustix::process::{Signal, getppid, set_parent_process_death_signal};
    set_parent_process_death_signal(Some(Signal::TERM))?;
    let now = getppid().map_or(0, |p| p.as_raw_nonzero().get());
    if i64::from(now) != i64::from(parent) {
        bail!("--parent-pid {parent}: the parent has already exited");
    }
    Ok(())
}

/// Elsewhere the agent notices a dead `sitl` by its vehicle's silence only.
#[cfg(not(target_os = "linux"))]
fn exit_with_parent(_parent: u32) -> Result<()> {
    Ok(())
}
