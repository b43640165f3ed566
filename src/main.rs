//! `reforest`: the one entry point — the SITL swarm, the simulator alone, one drone's agent,
//! in-process evaluation, policy files, pictures and benchmarks.

/// Prints a line to stdout; a closed pipe (`reforest bench ... | head -1`) ends the program
/// quietly instead of panicking the way `println!` does.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if writeln!(std::io::stdout(), $($t)*).is_err() {
            std::process::exit(0);
        }
    }};
}

mod agent_cmd;
mod bench;
mod bench_policy;
mod bench_sitl;
mod eval_cmd;
mod model_cmd;
mod render_cmd;
mod sim_cmd;
mod sitl_cmd;
mod supervise;
mod view;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Software-in-the-loop reforestation drone swarm (Siedler 2022, as real drone software).
#[derive(Debug, Parser)]
#[command(name = "reforest", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The main job: a SITL swarm. Starts the simulator and one agent process per drone,
    /// shows the swarm's progress, and writes a run folder: run.tlog, metrics.json,
    /// metrics.csv, summary.txt and flight_paths.png.
    ///
    /// With no flags: 10 drones, the bundled policy mac_0-99, seed 0, difficulty 5, 3000 steps
    /// (5 simulated minutes) at 10x real time, into out/sitl. Ctrl-C stops every process and
    /// still writes every file.
    Sitl(sitl_cmd::SitlArgs),
    /// Write the paper's pictures of a generated world as PNG files.
    ///
    /// Writes terrain.png (shaded relief with forest), forest.png, reforestation.png (where a
    /// seed is worth most: green good, red bad), heightmap.png and network.png (a sample swarm
    /// with its 200 m radio links). With --matrix, writes matrix.png: a difficulty x seed grid.
    Render(render_cmd::RenderArgs),
    /// Run the simulator alone: the world and one ArduCopter-compatible MAVLink vehicle per
    /// drone, waiting for any controller (pymavlink, MAVProxy, QGroundControl, an agent).
    ///
    /// Vehicle i (sysid i+1) sends to UDP 127.0.0.1:14540+i and listens on TCP 5760+10i; every
    /// vehicle's traffic also goes to the GCS at UDP 127.0.0.1:14550. Connect MAVProxy with
    /// `mavproxy.py --master=udpin:127.0.0.1:14550` or `--master=tcp:127.0.0.1:5760`.
    Sim(sim_cmd::SimArgs),
    /// Fly one drone: connect to its vehicle over MAVLink, build the observation, run the
    /// policy, send setpoints and seed drops, talk to neighbours over the radio.
    ///
    /// Against `reforest sim`: `reforest agent --connect udpin:127.0.0.1:14540 --sysid 1
    /// --model scripted --radio sim:127.0.0.1:14600` (vehicle i of `reforest sim` sends to 14540+i).
    Agent(agent_cmd::AgentArgs),
    /// Measure the headline speeds on this machine.
    Bench(bench::BenchArgs),
    /// The paper's metrics from in-process runs: agent and vehicle cores joined by an
    /// in-memory MAVLink link, no sockets, no processes.
    ///
    /// Distance reward, tree drops, cumulative reward, tree-drop reward, paying drops,
    /// out-of-energy, recharges, crashes, planting precision and explored area; per episode,
    /// mean and spread over runs. `reforest eval --compare` is the paper's results table: the
    /// four bundled policies beside the scripted baseline and the random policy on seed 111,
    /// 10 runs x 1e6 agent-steps.
    Eval(eval_cmd::EvalArgs),
    /// Policy files: check one against the ML-Agents interface (`inspect`), or write a
    /// reference model to try the runtime with (`reference`).
    Model(model_cmd::ModelArgs),
    /// Watch in the browser: `reforest view RUN_DIR` plays a finished `reforest sitl` run back
    /// from its run.tlog (play, pause, seek, speed); `reforest view --seed S --difficulty D`
    /// shows a generated world with a seed box and a difficulty slider. A running swarm has
    /// the same page: `reforest sim --view` or `reforest sitl --view`.
    View(view::ViewCmdArgs),
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sitl(args) => sitl_cmd::run(&args),
        Command::Render(args) => render_cmd::run(&args),
        Command::Sim(args) => sim_cmd::run(&args),
        Command::Agent(args) => agent_cmd::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Eval(args) => eval_cmd::run(&args),
        Command::Model(args) => model_cmd::run(&args),
        Command::View(args) => view::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.downcast_ref::<Exit>().is_some() => {
            let code = e.downcast_ref::<Exit>().map_or(1, |x| x.code);
            eprintln!("{e}");
            ExitCode::from(code)
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// An ending that is not a failure of the program but must not read as success: a run
/// stopped by a signal exits 128 + its number, as a shell reports it.
#[derive(Debug)]
pub(crate) struct Exit {
    code: u8,
    message: String,
}

impl Exit {
    pub(crate) fn new(code: u8, message: String) -> Exit {
        Exit { code, message }
    }
}

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Exit {}

/// Loads a scenario TOML file if one is given, else the defaults.
pub(crate) fn load_scenario(
    path: Option<&PathBuf>,
) -> anyhow::Result<reforest_sim::ScenarioConfig> {
    use anyhow::Context;
    match path {
        None => Ok(reforest_sim::ScenarioConfig::default()),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading scenario file {}", p.display()))?;
            reforest_sim::ScenarioConfig::from_toml(&text)
                .with_context(|| format!("in scenario file {}", p.display()))
        }
    }
}
