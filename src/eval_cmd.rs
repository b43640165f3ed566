//! `reforest eval`: the paper's metrics from in-process runs (no sockets, no processes).

use std::time::Instant;

use anyhow::{Result, bail};
use clap::Args;
use reforest::inprocess::Swarm;
use reforest_sim::reward::{VALUE_FAR_M, VALUE_NEAR_M};

/// Arguments of `reforest eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    #[command(flatten)]
    policy: crate::model_cmd::PolicyArgs,
    /// Scenario seed (the paper tests on the unseen seed 111).
    #[arg(long, default_value_t = 111)]
    seed: u64,
    /// Terrain difficulty, 1 to 10.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u8).range(1..=10))]
    difficulty: u8,
    /// Drones.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=250))]
    drones: u32,
    /// Decision steps per run.
    #[arg(long, default_value_t = 5000)]
    steps: u64,
    /// Runs (a random policy draws differently each run; deterministic ones repeat exactly).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=1000))]
    runs: u32,
    /// Print the results as JSON.
    #[arg(long)]
    json: bool,
    /// Evaluate these ONNX files side by side with the scripted baseline and the random
    /// policy (the paper's results table); --model is then ignored.
    #[arg(long, num_args = 1.., value_name = "FILE")]
    compare: Vec<String>,
}

/// One policy's results: per metric (mean, std) over runs, and the wall time.
struct Evaluated {
    model: String,
    stats: Vec<(f64, f64)>,
    wall_s: f64,
}

/// The metrics, each a per-drone mean over the swarm of one run.
const METRICS: [&str; 9] = [
    "distance reward",
    "tree drop count",
    "cumulative reward",
    "tree drop reward",
    "out of energy",
    "recharges",
    "crashes",
    "mean drop distance to tree (m)",
    "drops inside 2.5-75 m (share)",
];

/// Runs `reforest eval`.
pub fn run(args: &EvalArgs) -> Result<()> {
    if args.steps == 0 {
        bail!("--steps 0: expected at least one decision step");
    }
    if !args.compare.is_empty() {
        return compare(args);
    }
    let e = evaluate(args, &args.policy)?;
    report(args, &e)
}

/// The paper's table: the files, the scripted baseline and the random policy, side by side.
fn compare(args: &EvalArgs) -> Result<()> {
    let mut models = vec!["scripted".to_string(), "random".to_string()];
    models.extend(args.compare.iter().cloned());
    let mut results = Vec::new();
    for m in &models {
        let mut p = args.policy.clone();
        p.model = m.clone();
        p.stochastic = p.stochastic && m.ends_with(".onnx");
        if !args.json {
            eprintln!("evaluating {m} ...");
        }
        results.push(evaluate(args, &p)?);
    }
    if args.json {
        let v: Vec<serde_json::Value> = results.iter().map(|e| result_json(args, e)).collect();
        say!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({ "policies": v }))?
        );
        return Ok(());
    }
    say!(
        "reforest eval --compare: seed {}, difficulty {}, {} drones, {} runs x {} steps; per drone, mean +- std over runs",
        args.seed,
        args.difficulty,
        args.drones,
        args.runs,
        args.steps
    );
    let name = |m: &str| {
        std::path::Path::new(m)
            .file_stem()
            .map_or_else(|| m.to_string(), |s| s.to_string_lossy().into_owned())
    };
    let mut header = format!("{:<32}", "metric");
    for e in &results {
        header.push_str(&format!(" {:>20}", name(&e.model)));
    }
    say!("{header}");
    for (k, metric) in METRICS.iter().enumerate() {
        let mut line = format!("{metric:<32}");
        for e in &results {
            let (m, s) = e.stats[k];
            line.push_str(&format!(" {:>20}", format!("{m:.3} +- {s:.3}")));
        }
        say!("{line}");
    }
    Ok(())
}

/// Runs `args.runs` in-process runs of `policy`.
fn evaluate(args: &EvalArgs, policy_args: &crate::model_cmd::PolicyArgs) -> Result<Evaluated> {
    let mut rows: Vec<[f64; METRICS.len()]> = Vec::new();
    let t0 = Instant::now();
    for r in 0..args.runs {
        let policy = policy_args.load(u64::from(r))?;
        let mut cfg = reforest_sim::ScenarioConfig::default();
        cfg.world.seed = args.seed;
        cfg.world.difficulty = args.difficulty;
        cfg.drones.count = args.drones as usize;
        let mut swarm = Swarm::new(cfg, policy)?;
        swarm.run(args.steps);
        let c = swarm.env().counters();
        let n = c.len() as f64;
        let sum =
            |f: &dyn Fn(&reforest_sim::env::DroneCounters) -> f64| c.iter().map(f).sum::<f64>() / n;
        let dists: Vec<f64> = c
            .iter()
            .flat_map(|c| c.drop_tree_distances_m.iter().copied())
            .collect();
        let finite: Vec<f64> = dists.iter().copied().filter(|d| d.is_finite()).collect();
        let mean_d = if finite.is_empty() {
            f64::NAN
        } else {
            finite.iter().sum::<f64>() / finite.len() as f64
        };
        let in_band = if dists.is_empty() {
            f64::NAN
        } else {
            dists
                .iter()
                .filter(|&&d| (VALUE_NEAR_M..=VALUE_FAR_M).contains(&d))
                .count() as f64
                / dists.len() as f64
        };
        rows.push([
            sum(&|c| c.distance_bonus_reward),
            sum(&|c| c.drops as f64),
            sum(&|c| c.cumulative_reward),
            sum(&|c| c.drop_proximity_reward + c.distance_bonus_reward),
            sum(&|c| c.out_of_energy as f64),
            sum(&|c| c.recharges as f64),
            sum(&|c| c.crashes as f64),
            mean_d,
            in_band,
        ]);
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let stats: Vec<(f64, f64)> = (0..METRICS.len())
        .map(|k| {
            let v: Vec<f64> = rows
                .iter()
                .map(|r| r[k])
                .filter(|x| x.is_finite())
                .collect();
            if v.is_empty() {
                return (f64::NAN, f64::NAN);
            }
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
            (mean, var.sqrt())
        })
        .collect();
    Ok(Evaluated {
        model: policy_args.model.clone(),
        stats,
        wall_s,
    })
}

fn result_json(args: &EvalArgs, e: &Evaluated) -> serde_json::Value {
    let metrics: serde_json::Map<String, serde_json::Value> = METRICS
        .iter()
        .zip(&e.stats)
        .map(|(name, (m, s))| {
            (
                (*name).to_string(),
                serde_json::json!({ "mean": finite_or_null(*m), "std": finite_or_null(*s) }),
            )
        })
        .collect();
    serde_json::json!({
        "model": e.model, "seed": args.seed, "difficulty": args.difficulty, "drones": args.drones,
        "steps": args.steps, "runs": args.runs, "per_drone_means": metrics, "wall_s": e.wall_s,
    })
}

fn report(args: &EvalArgs, e: &Evaluated) -> Result<()> {
    let (stats, wall) = (&e.stats, e.wall_s);
    if args.json {
        say!("{}", serde_json::to_string_pretty(&result_json(args, e))?);
        return Ok(());
    }
    say!(
        "reforest eval: {:?} on seed {}, difficulty {}, {} drones, {} runs x {} steps ({:.1} s, {:.0} drone-steps/s)",
        args.policy.model,
        args.seed,
        args.difficulty,
        args.drones,
        args.runs,
        args.steps,
        wall,
        f64::from(args.runs) * args.steps as f64 * f64::from(args.drones) / wall
    );
    say!(
        "{:<32} {:>12} {:>10}   (per drone, mean over runs)",
        "metric",
        "mean",
        "std"
    );
    for (name, (m, s)) in METRICS.iter().zip(stats) {
        say!("{name:<32} {m:>12.3} {s:>10.3}");
    }
    Ok(())
}

fn finite_or_null(v: f64) -> serde_json::Value {
    if v.is_finite() {
        serde_json::json!(v)
    } else {
        serde_json::Value::Null
    }
}
