//! `reforest eval`: the paper's metrics from in-process runs (no sockets, no processes).
//!
//! A run is `--steps` decision steps on one world, cut into episodes of `--episode-steps`;
//! every episode starts the swarm afresh at the station. Each metric is taken per drone per
//! episode (the swarm's mean over its drones), averaged over the run's episodes; the table
//! gives the mean and standard deviation of that over runs. Runs differ only in the
//! policy's random draws, so a deterministic policy is run once: its runs repeat bit for
//! bit (`in_process_runs_are_deterministic`).

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use reforest::inprocess::Swarm;
use reforest_sim::render;
use reforest_sim::world::env::{DroneCounters, TRACK_EVERY_STEPS};
use reforest_sim::world::reward::{VALUE_FAR_M, VALUE_NEAR_M};

/// Arguments of `reforest eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    #[command(flatten)]
    policy: crate::model_cmd::PolicyArgs,
    /// Scenario seed (the paper tests on the unseen seed 111), a range `FIRST-LAST`, or a
    /// comma-separated list of both (`100-109,112-171`): every seed is run, and the spread is
    /// then over seeds and runs.
    #[arg(long, default_value = "111", value_parser = parse_seeds)]
    seed: Seeds,
    /// Terrain difficulty, 1 to 10.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u8).range(1..=10))]
    difficulty: u8,
    /// Drones.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=250))]
    drones: u32,
    /// Decision steps per run. The default, with 10 drones, is the paper's 1e6 agent-steps
    /// per run.
    #[arg(long, default_value_t = 100_000)]
    steps: u64,
    /// Decision steps per episode (the last one may be shorter). Metrics are per episode.
    #[arg(long, default_value_t = 5000, value_parser = clap::value_parser!(u64).range(1..))]
    episode_steps: u64,
    /// Runs (the paper's protocol is 10). A deterministic policy repeats exactly, so it is
    /// run once and stands for all of them.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=1000))]
    runs: u32,
    /// Runs evaluated at the same time, one per thread [default: the CPU count].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=256))]
    jobs: Option<u32>,
    /// Print the results as JSON (progress still goes to stderr).
    #[arg(long)]
    json: bool,
    /// Evaluate these policies (bundled names or ONNX files) side by side with the scripted
    /// baseline and the random policy; alone, the four bundled ones: the paper's results
    /// table. --model is then ignored.
    #[arg(long, num_args = 0.., value_name = "MODEL")]
    compare: Option<Vec<String>>,
    /// Also draw each policy's flight paths and seed drops in its first episode on each seed
    /// (the paper's flight-path figure), as DIR/MODEL-seedSEED.png.
    #[arg(long, value_name = "DIR")]
    paths: Option<PathBuf>,
}

/// `--seed`: seeds and inclusive ranges, comma-separated, as written.
#[derive(Debug, Clone)]
struct Seeds {
    list: Vec<u64>,
    text: String,
}

impl Seeds {
    fn list(&self) -> &[u64] {
        &self.list
    }
}

impl std::fmt::Display for Seeds {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.text)
    }
}

/// The most seeds one `--seed` may name.
const MAX_SEEDS: usize = 10_000;

fn parse_seeds(s: &str) -> Result<Seeds, String> {
    let num = |t: &str| {
        t.trim().parse::<u64>().map_err(|_| {
            format!(
                "`{s}`: expected a seed like 111, a range like 100-109, or a list like 100-109,112"
            )
        })
    };
    let mut list: Vec<u64> = Vec::new();
    let mut seen = std::collections::BTreeSet::new();
    for part in s.split(',') {
        let (first, last) = match part.split_once('-') {
            Some((a, b)) => (num(a)?, num(b)?),
            None => (num(part)?, num(part)?),
        };
        if last < first {
            return Err(format!("`{s}`: a range goes from low to high"));
        }
        if last - first >= MAX_SEEDS as u64 || list.len() + (last - first) as usize >= MAX_SEEDS {
            return Err(format!("`{s}`: at most {MAX_SEEDS} seeds"));
        }
        for seed in first..=last {
            if !seen.insert(seed) {
                return Err(format!("`{s}`: seed {seed} is named twice"));
            }
            list.push(seed);
        }
    }
    Ok(Seeds {
        list,
        text: s.trim().to_string(),
    })
}

/// The metrics, in the table's order (the JSON names them). Per episode; docs/results.md
/// defines each.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Metric {
    DistanceReward,
    TreeDropCount,
    CumulativeReward,
    TreeDropReward,
    PayingDrops,
    OutOfEnergy,
    Recharges,
    Crashes,
    MeanDropDistance,
    DropsInBand,
    ExploredAreaKm2,
    ExploredShare,
}

impl Metric {
    /// Every metric, in table order: `ALL[m.index()] == m`.
    const ALL: [Metric; 12] = [
        Metric::DistanceReward,
        Metric::TreeDropCount,
        Metric::CumulativeReward,
        Metric::TreeDropReward,
        Metric::PayingDrops,
        Metric::OutOfEnergy,
        Metric::Recharges,
        Metric::Crashes,
        Metric::MeanDropDistance,
        Metric::DropsInBand,
        Metric::ExploredAreaKm2,
        Metric::ExploredShare,
    ];
    /// How many metrics there are.
    const COUNT: usize = Metric::ALL.len();

    /// Its place in table order.
    const fn index(self) -> usize {
        self as usize
    }

    /// Its name in the table and in the JSON.
    const fn name(self) -> &'static str {
        match self {
            Metric::DistanceReward => "distance reward",
            Metric::TreeDropCount => "tree drop count",
            Metric::CumulativeReward => "cumulative reward",
            Metric::TreeDropReward => "tree drop reward",
            Metric::PayingDrops => "paying drops",
            Metric::OutOfEnergy => "out of energy",
            Metric::Recharges => "recharges",
            Metric::Crashes => "crashes",
            Metric::MeanDropDistance => "mean drop distance to tree (m)",
            Metric::DropsInBand => "drops inside 2.5-75 m (share)",
            Metric::ExploredAreaKm2 => "explored area (km2)",
            Metric::ExploredShare => "explored area (share of map)",
        }
    }

    /// Per drone (a mean over the swarm) or of the whole swarm.
    const fn per_drone(self) -> bool {
        !matches!(
            self,
            Metric::MeanDropDistance
                | Metric::DropsInBand
                | Metric::ExploredAreaKm2
                | Metric::ExploredShare
        )
    }
}

/// One value per metric, indexed by [`Metric`].
#[derive(Debug, Clone, Copy, PartialEq)]
struct PerMetric<T>([T; Metric::COUNT]);

impl<T: Copy> PerMetric<T> {
    /// Each metric's value from `f`, called in table order.
    fn from_fn(f: impl FnMut(Metric) -> T) -> Self {
        PerMetric(Metric::ALL.map(f))
    }

    /// Each metric with its value, in table order.
    fn iter(&self) -> impl Iterator<Item = (Metric, T)> + '_ {
        Metric::ALL.iter().map(move |&m| (m, self[m]))
    }
}

impl<T> std::ops::Index<Metric> for PerMetric<T> {
    type Output = T;
    fn index(&self, m: Metric) -> &T {
        &self.0[m.index()]
    }
}

/// One row of metrics.
type Row = PerMetric<f64>;

/// One policy's results.
struct Evaluated {
    model: String,
    /// Whether its radio inbox was fed (`--comms`, resolved).
    communication: bool,
    runs: u32,
    /// Per metric (mean, std) over runs (and seeds).
    stats: PerMetric<(f64, f64)>,
    /// Per seed, in `--seed` order: each metric's mean over that seed's runs.
    per_seed: Vec<(u64, Row)>,
    wall_s: f64,
    agent_steps: u64,
}

/// A policy against the scripted baseline on one metric, paired over seeds: the statistics
/// of the per-seed differences.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Paired {
    /// Mean of the differences.
    mean: f64,
    /// Its standard error (sample standard deviation / sqrt(seeds)); NaN for one seed.
    se: f64,
    /// Seeds where the policy scored more than the baseline.
    better: usize,
    seeds: usize,
}

/// `policy - baseline` per seed, paired by seed (in any order): the differences in the
/// policy's seed order, the non-finite ones (a metric undefined on a seed) left out.
///
/// Both lists must hold the same seeds, once each. They always do here: every policy's
/// `per_seed` is built from the one `--seed` list, which holds no seed twice
/// (`parse_seeds`). A seed in one list only is therefore a bug upstream, and it is an error
/// rather than left out: dropping it would quietly shrink the `seeds` count the table and
/// JSON print, and compare the policy on other worlds than the baseline.
fn paired(policy: &[(u64, Row)], baseline: &[(u64, Row)], metric: Metric) -> Result<Paired> {
    let mut by_seed = std::collections::BTreeMap::new();
    for (seed, row) in baseline {
        if by_seed.insert(*seed, row).is_some() {
            bail!("seed {seed} appears twice in the baseline's results");
        }
    }
    let mut d = Vec::with_capacity(policy.len());
    let mut seen = std::collections::BTreeSet::new();
    for (seed, p) in policy {
        if !seen.insert(*seed) {
            bail!("seed {seed} appears twice in the policy's results");
        }
        let Some(b) = by_seed.get(seed) else {
            bail!("seed {seed} has a result for the policy but none for the baseline");
        };
        d.push(p[metric] - b[metric]);
    }
    if let Some(seed) = by_seed.keys().find(|s| !seen.contains(*s)) {
        bail!("seed {seed} has a result for the baseline but none for the policy");
    }
    d.retain(|x| x.is_finite());
    let n = d.len() as f64;
    let mean = d.iter().sum::<f64>() / n;
    let se = if d.len() > 1 {
        (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt()
    } else {
        f64::NAN
    };
    Ok(Paired {
        mean,
        se,
        better: d.iter().filter(|&&x| x > 0.0).count(),
        seeds: d.len(),
    })
}

/// The paper's three metrics: the ones `--compare` pairs against the baseline over seeds.
const PAPER_METRICS: [Metric; 3] = [
    Metric::DistanceReward,
    Metric::TreeDropCount,
    Metric::CumulativeReward,
];

/// Each paper metric of `e` against `baseline`, paired over seeds.
fn vs_baseline(e: &Evaluated, baseline: &Evaluated) -> Result<Vec<(Metric, Paired)>> {
    PAPER_METRICS
        .iter()
        .map(|&m| Ok((m, paired(&e.per_seed, &baseline.per_seed, m)?)))
        .collect()
}

/// One evaluation to do: a policy, how many runs it needs, and whether its radio is on.
#[derive(Clone)]
struct Job {
    policy: crate::model_cmd::PolicyArgs,
    runs: u32,
    /// `--comms`, resolved once (it may read the model's card).
    communication: bool,
}

/// Runs `reforest eval`.
pub fn run(args: &EvalArgs) -> Result<()> {
    if args.steps == 0 {
        bail!("--steps 0: expected at least one decision step");
    }
    let mut models = Vec::new();
    if let Some(compare) = &args.compare {
        let candidates: Vec<String> = if compare.is_empty() {
            crate::model_cmd::BUNDLED_MODELS
                .iter()
                .map(|s| s.to_string())
                .collect()
        } else {
            compare.clone()
        };
        for m in ["scripted".to_string(), "random".to_string()]
            .into_iter()
            .chain(candidates)
        {
            let mut p = args.policy.clone();
            if matches!(m.as_str(), "scripted" | "random") {
                (p.stochastic, p.deterministic) = (false, false);
            }
            p.model = m;
            models.push(p);
        }
    } else {
        models.push(args.policy.clone());
    }
    let jobs: Vec<Job> = models
        .into_iter()
        .map(|policy| {
            let runs = if policy.deterministic()? {
                1
            } else {
                args.runs
            };
            let communication = policy.communicates()?;
            Ok(Job {
                policy,
                runs,
                communication,
            })
        })
        .collect::<Result<_>>()?;
    // Every file is checked before any run starts.
    for j in &jobs {
        j.policy.load(0, 0)?;
    }
    if let Some(dir) = &args.paths {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let results = evaluate_all(args, &jobs)?;
    // With --compare the scripted baseline is the first column, the yardstick of the rest.
    let baseline = args.compare.is_some().then(|| &results[0]);
    if args.json {
        let v: Vec<serde_json::Value> = results
            .iter()
            .map(|e| result_json(args, e, baseline))
            .collect::<Result<_>>()?;
        let out = if args.compare.is_some() {
            serde_json::json!({ "policies": v })
        } else {
            v.into_iter().next().unwrap_or_default()
        };
        say!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    table(args, &results, baseline)
}

/// Every run of every job, `--jobs` at a time; results in job order.
fn evaluate_all(args: &EvalArgs, jobs: &[Job]) -> Result<Vec<Evaluated>> {
    let seeds = args.seed.list();
    let tasks: Vec<(usize, u32, u64)> = jobs
        .iter()
        .enumerate()
        .flat_map(|(k, j)| {
            let seeds = &seeds;
            (0..j.runs).flat_map(move |r| seeds.iter().map(move |&s| (k, r, s)))
        })
        .collect();
    let threads = args
        .jobs
        .map(|j| j as usize)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .min(tasks.len())
        .max(1);
    let episodes = args.steps.div_ceil(args.episode_steps);
    eprintln!(
        "reforest eval: {} policies, {} runs in all, {} episodes of up to {} steps each, {} drones, {} threads",
        jobs.len(),
        tasks.len(),
        episodes,
        args.episode_steps,
        args.drones,
        threads
    );
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let rows: Mutex<Vec<Option<Result<Row>>>> =
        Mutex::new((0..tasks.len()).map(|_| None).collect());
    let walls: Mutex<Vec<f64>> = Mutex::new(vec![0.0; jobs.len()]);
    let t0 = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                loop {
                    let t = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(k, r, seed)) = tasks.get(t) else {
                        break;
                    };
                    let started = Instant::now();
                    let row = one_run(args, &jobs[k], r, seed);
                    let secs = started.elapsed().as_secs_f64();
                    let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                    eprintln!(
                        "  [{n}/{}] {} seed {seed} run {}: {:.1} s ({:.0} agent-steps/s)",
                        tasks.len(),
                        jobs[k].policy.model,
                        r + 1,
                        secs,
                        (args.steps * u64::from(args.drones)) as f64 / secs
                    );
                    if let Ok(mut w) = walls.lock() {
                        w[k] += secs;
                    }
                    if let Ok(mut rows) = rows.lock() {
                        rows[t] = Some(row);
                    }
                }
            });
        }
    });
    let rows = rows.into_inner().unwrap_or_default();
    let walls = walls.into_inner().unwrap_or_default();
    eprintln!("reforest eval: done in {:.1} s", t0.elapsed().as_secs_f64());
    let mut per_job: Vec<Vec<(u64, Row)>> = vec![Vec::new(); jobs.len()];
    for (row, &(k, _, seed)) in rows.into_iter().zip(&tasks) {
        match row {
            Some(Ok(r)) => per_job[k].push((seed, r)),
            Some(Err(e)) => return Err(e),
            None => bail!("an evaluation thread stopped before its run finished"),
        }
    }
    jobs.iter()
        .zip(per_job)
        .zip(walls)
        .map(|((j, rows), wall_s)| {
            let all: Vec<Row> = rows.iter().map(|(_, r)| *r).collect();
            let per_seed = seeds
                .iter()
                .map(|&s| {
                    let runs: Vec<Row> = rows
                        .iter()
                        .filter(|(t, _)| *t == s)
                        .map(|(_, r)| *r)
                        .collect();
                    let stats = mean_std(&runs);
                    (s, Row::from_fn(|m| stats[m].0))
                })
                .collect();
            Ok(Evaluated {
                model: j.policy.model.clone(),
                communication: j.communication,
                runs: j.runs,
                stats: mean_std(&all),
                per_seed,
                wall_s,
                agent_steps: args.steps
                    * u64::from(args.drones)
                    * u64::from(j.runs)
                    * seeds.len() as u64,
            })
        })
        .collect()
}

/// One run: its episodes, each metric averaged over them.
fn one_run(args: &EvalArgs, job: &Job, run: u32, seed: u64) -> Result<Row> {
    let policy_args = &job.policy;
    // Run r of a sampled policy draws from a sub-seed of the scenario seed and r (run 0: the
    // seed itself, as `reforest sitl --seed` draws).
    let draws = if run == 0 {
        seed
    } else {
        reforest_bridge::seed::sub_seed(seed, u64::from(run))
    };
    let policy = policy_args.load(u64::from(run), draws)?;
    let mut cfg = reforest_sim::ScenarioConfig::default();
    cfg.world.seed = seed;
    cfg.world.difficulty = args.difficulty;
    cfg.drones.count = args.drones as usize;
    cfg.episode.steps = args.episode_steps;
    // An MA policy flies with the radio off, as it was trained (`--comms`).
    cfg.radio.enabled = job.communication;
    let mut swarm = Swarm::new(cfg, policy)?;
    let draw = args.paths.as_deref().filter(|_| run == 0);
    if draw.is_some() {
        swarm.record_tracks(TRACK_EVERY_STEPS);
    }
    let mut episodes = Vec::new();
    let mut left = args.steps;
    while left > 0 {
        let steps = left.min(args.episode_steps);
        if !episodes.is_empty() {
            swarm.restart();
        }
        swarm.run(steps);
        let tracks = swarm.take_tracks();
        let env = swarm.env();
        episodes.push(episode_metrics(env.counters(), env.coverage()));
        if let (Some(dir), Some(tracks)) = (draw, tracks) {
            let img = render::flight_paths(env.world(), tracks.paths(), env.drops(), 900);
            let file = dir.join(paths_file_name(&policy_args.model, seed));
            std::fs::write(&file, img.encode_png())
                .with_context(|| format!("writing {}", file.display()))?;
        }
        left -= steps;
    }
    // Each metric's mean over the episodes where it is defined (NaN where it never is).
    let stats = mean_std(&episodes);
    Ok(Row::from_fn(|m| stats[m].0))
}

/// `--paths`' picture of a policy (a bundled name, `scripted`, `random` or a file: its
/// stem) on a seed.
fn paths_file_name(model: &str, seed: u64) -> String {
    let stem = Path::new(model)
        .file_stem()
        .map_or_else(|| model.to_string(), |s| s.to_string_lossy().into_owned());
    format!("{stem}-seed{seed}.png")
}

/// The metrics of one episode from the env's counters.
fn episode_metrics(c: &[DroneCounters], coverage: &reforest_sim::world::coverage::Coverage) -> Row {
    let n = c.len() as f64;
    let per_drone = |f: &dyn Fn(&DroneCounters) -> f64| c.iter().map(f).sum::<f64>() / n;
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
    let in_band = |d: &f64| (VALUE_NEAR_M..=VALUE_FAR_M).contains(d);
    let share = if dists.is_empty() {
        f64::NAN
    } else {
        dists.iter().filter(|d| in_band(d)).count() as f64 / dists.len() as f64
    };
    Row::from_fn(|m| match m {
        Metric::DistanceReward => per_drone(&|c| c.distance_bonus_reward),
        Metric::TreeDropCount => per_drone(&|c| c.drops as f64),
        Metric::CumulativeReward => per_drone(&|c| c.cumulative_reward),
        Metric::TreeDropReward => per_drone(&|c| c.drop_proximity_reward + c.distance_bonus_reward),
        Metric::PayingDrops => per_drone(&|c| {
            c.drop_tree_distances_m
                .iter()
                .filter(|d| in_band(d))
                .count() as f64
        }),
        Metric::OutOfEnergy => per_drone(&|c| c.out_of_energy as f64),
        Metric::Recharges => per_drone(&|c| c.recharges as f64),
        Metric::Crashes => per_drone(&|c| c.crashes as f64),
        Metric::MeanDropDistance => mean_d,
        Metric::DropsInBand => share,
        Metric::ExploredAreaKm2 => coverage.area_m2() / 1e6,
        Metric::ExploredShare => coverage.fraction(),
    })
}

/// Per metric, the mean and (population) standard deviation over runs.
fn mean_std(rows: &[Row]) -> PerMetric<(f64, f64)> {
    PerMetric::from_fn(|m| {
        let v: Vec<f64> = rows
            .iter()
            .map(|r| r[m])
            .filter(|x| x.is_finite())
            .collect();
        if v.is_empty() {
            return (f64::NAN, f64::NAN);
        }
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
        (mean, var.sqrt())
    })
}

fn result_json(
    args: &EvalArgs,
    e: &Evaluated,
    baseline: Option<&Evaluated>,
) -> Result<serde_json::Value> {
    let metrics: serde_json::Map<String, serde_json::Value> = e
        .stats
        .iter()
        .map(|(m, (mean, std))| {
            (
                m.name().to_string(),
                serde_json::json!({
                    "mean": finite_or_null(mean), "std": finite_or_null(std),
                    "per_drone": m.per_drone(),
                }),
            )
        })
        .collect();
    let per_seed: Vec<serde_json::Value> = e
        .per_seed
        .iter()
        .map(|(seed, row)| {
            let mut m = serde_json::Map::new();
            m.insert("seed".into(), serde_json::json!(seed));
            for (metric, v) in row.iter() {
                m.insert(metric.name().into(), finite_or_null(v));
            }
            serde_json::Value::Object(m)
        })
        .collect();
    let mut out = serde_json::json!({
        "model": e.model, "communication": e.communication, "seeds": args.seed.list(),
        "difficulty": args.difficulty, "drones": args.drones,
        "steps": args.steps, "episode_steps": args.episode_steps, "runs": e.runs,
        "runs_requested": args.runs, "per_episode": metrics, "per_seed": per_seed,
        "wall_s": e.wall_s, "agent_steps_per_s": e.agent_steps as f64 / e.wall_s.max(1e-9),
    });
    if let Some(b) = baseline.filter(|b| !std::ptr::eq(*b, e)) {
        let vs: serde_json::Map<String, serde_json::Value> = vs_baseline(e, b)?
            .into_iter()
            .map(|(m, p)| {
                (
                    m.name().to_string(),
                    serde_json::json!({
                        "mean": finite_or_null(p.mean), "se": finite_or_null(p.se),
                        "seeds_better": p.better, "seeds": p.seeds,
                    }),
                )
            })
            .collect();
        out["vs_baseline"] = serde_json::json!({ "baseline": b.model, "paired_over_seeds": vs });
    }
    Ok(out)
}

/// The side-by-side table (one column per policy).
fn table(args: &EvalArgs, results: &[Evaluated], baseline: Option<&Evaluated>) -> Result<()> {
    // The pairings first, so that an error stops the table before any line of it.
    let mut vs_lines = Vec::new();
    if let Some(b) = baseline.filter(|b| b.per_seed.len() > 1) {
        for m in PAPER_METRICS {
            let mut line = format!("{:<40}", format!("{}, vs baseline", m.name()));
            for e in results {
                let cell = if std::ptr::eq(e, b) {
                    "-".to_string()
                } else {
                    let p = paired(&e.per_seed, &b.per_seed, m)?;
                    format!("{:+.2} +- {:.2} ({}/{})", p.mean, p.se, p.better, p.seeds)
                };
                line.push_str(&format!(" {cell:>24}"));
            }
            vs_lines.push(line);
        }
    }
    say!(
        "reforest eval: seed {}, difficulty {}, {} drones, {} steps per run in episodes of {}; per episode, mean +- std over runs (and seeds){}",
        args.seed,
        args.difficulty,
        args.drones,
        args.steps,
        args.episode_steps,
        if baseline.is_some_and(|b| b.per_seed.len() > 1) {
            "; \"vs baseline\": the difference from the scripted baseline, paired over seeds, mean +- standard error (seeds where higher / seeds)"
        } else {
            ""
        }
    );
    let name = |m: &str| {
        std::path::Path::new(m)
            .file_stem()
            .map_or_else(|| m.to_string(), |s| s.to_string_lossy().into_owned())
    };
    let mut header = format!("{:<40}", "metric");
    for e in results {
        header.push_str(&format!(" {:>24}", name(&e.model)));
    }
    say!("{header}");
    for m in Metric::ALL {
        let label = if m.per_drone() {
            format!("{}, per drone", m.name())
        } else {
            format!("{}, swarm", m.name())
        };
        let mut line = format!("{label:<40}");
        for e in results {
            let (mean, std) = e.stats[m];
            line.push_str(&format!(" {:>24}", format!("{mean:.3} +- {std:.3}")));
        }
        say!("{line}");
    }
    for line in vs_lines {
        say!("{line}");
    }
    let mut radio = format!("{:<40}", "radio inbox (--comms)");
    for e in results {
        radio.push_str(&format!(
            " {:>24}",
            if e.communication { "on" } else { "off" }
        ));
    }
    say!("{radio}");
    let mut runs = format!("{:<40}", "runs (a deterministic policy runs once)");
    for e in results {
        runs.push_str(&format!(" {:>24}", e.runs));
    }
    say!("{runs}");
    let mut speed = format!("{:<40}", "agent-steps/s (one thread)");
    for e in results {
        speed.push_str(&format!(
            " {:>24.0}",
            e.agent_steps as f64 / e.wall_s.max(1e-9)
        ));
    }
    say!("{speed}");
    Ok(())
}

fn finite_or_null(v: f64) -> serde_json::Value {
    if v.is_finite() {
        serde_json::json!(v)
    } else {
        serde_json::Value::Null
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A row with `v` for `metric` and NaN for every other metric.
    fn row(metric: Metric, v: f64) -> Row {
        Row::from_fn(|m| if m == metric { v } else { f64::NAN })
    }

    /// Per-seed rows of one metric.
    fn rows(metric: Metric, seeds_values: &[(u64, f64)]) -> Vec<(u64, Row)> {
        seeds_values
            .iter()
            .map(|&(s, v)| (s, row(metric, v)))
            .collect()
    }

    const D: Metric = Metric::DistanceReward;

    #[test]
    fn metrics_are_in_table_order_with_their_names() {
        for (i, m) in Metric::ALL.iter().enumerate() {
            assert_eq!(m.index(), i, "{m:?}");
        }
        // The names are the JSON keys, pinned one by one in tests/cli.rs; here: distinct,
        // and in the table's order (the swarm's area figures last).
        let names: Vec<&str> = Metric::ALL.iter().map(|m| m.name()).collect();
        let distinct: std::collections::BTreeSet<&str> = names.iter().copied().collect();
        assert_eq!(distinct.len(), names.len(), "{names:?}");
        assert_eq!(
            names[10..],
            ["explored area (km2)", "explored area (share of map)"]
        );
        let per_drone: Vec<bool> = Metric::ALL.iter().map(|m| m.per_drone()).collect();
        // The first eight are per drone, the last four of the swarm.
        assert_eq!(per_drone, (0..12).map(|i| i < 8).collect::<Vec<_>>());
        assert_eq!(
            PAPER_METRICS.map(Metric::name),
            ["distance reward", "tree drop count", "cumulative reward"]
        );
    }

    #[test]
    fn a_row_is_indexed_by_metric() {
        let r = Row::from_fn(|m| m.index() as f64 * 10.0);
        assert_eq!(r[Metric::TreeDropCount], 10.0);
        assert_eq!(r[Metric::ExploredShare], 110.0);
        let order: Vec<Metric> = r.iter().map(|(m, _)| m).collect();
        assert_eq!(order, Metric::ALL);
    }

    /// Five seeds, differences 2, 4, -2, 6, 0: mean 2, sample variance
    /// (0 + 4 + 16 + 16 + 4) / 4 = 10, se sqrt(10 / 5) = sqrt(2); higher on 3 (a tie is not).
    #[test]
    fn paired_statistics_on_a_hand_computed_example() {
        let policy = rows(D, &[(1, 3.0), (2, 5.0), (3, 2.0), (4, 10.0), (5, 7.0)]);
        let baseline = rows(D, &[(1, 1.0), (2, 1.0), (3, 4.0), (4, 4.0), (5, 7.0)]);
        let p = paired(&policy, &baseline, D).expect("same seeds");
        assert_eq!(p.mean, 2.0);
        assert!((p.se - 2f64.sqrt()).abs() < 1e-12, "se {}", p.se);
        assert_eq!((p.better, p.seeds), (3, 5));
        // The other metrics of these rows are NaN: nothing to pair.
        let none = paired(&policy, &baseline, Metric::Crashes).expect("same seeds");
        assert_eq!((none.better, none.seeds), (0, 0));
        assert!(none.mean.is_nan() && none.se.is_nan());
    }

    #[test]
    fn seeds_are_paired_by_key_not_by_position() {
        let sorted_p = rows(D, &[(1, 3.0), (2, 5.0), (3, 2.0), (4, 10.0)]);
        let sorted_b = rows(D, &[(1, 1.0), (2, 1.0), (3, 4.0), (4, 4.0)]);
        let want = paired(&sorted_p, &sorted_b, D).expect("same seeds");
        assert_eq!((want.mean, want.better, want.seeds), (2.5, 3, 4));
        // Shuffled differently on each side: by position, seed 4's 10 would meet seed 1's 1.
        let shuffled_p = rows(D, &[(4, 10.0), (1, 3.0), (3, 2.0), (2, 5.0)]);
        let shuffled_b = rows(D, &[(2, 1.0), (3, 4.0), (1, 1.0), (4, 4.0)]);
        assert_eq!(
            paired(&shuffled_p, &shuffled_b, D).expect("same seeds"),
            want
        );
        assert_eq!(paired(&shuffled_p, &sorted_b, D).expect("same seeds"), want);
    }

    #[test]
    fn a_seed_on_one_side_only_is_an_error() {
        let three = rows(D, &[(1, 1.0), (2, 2.0), (3, 3.0)]);
        let two = rows(D, &[(1, 1.0), (2, 2.0)]);
        let other = rows(D, &[(1, 1.0), (2, 2.0), (4, 3.0)]);
        let twice = rows(D, &[(1, 1.0), (2, 2.0), (1, 3.0)]);
        for (policy, baseline, want) in [
            (
                &three,
                &two,
                "seed 3 has a result for the policy but none for the baseline",
            ),
            (
                &two,
                &three,
                "seed 3 has a result for the baseline but none for the policy",
            ),
            (
                &three,
                &other,
                "seed 3 has a result for the policy but none for the baseline",
            ),
            (
                &twice,
                &three,
                "seed 1 appears twice in the policy's results",
            ),
            (
                &three,
                &twice,
                "seed 1 appears twice in the baseline's results",
            ),
        ] {
            let err = paired(policy, baseline, D).expect_err("mismatched seeds");
            assert_eq!(format!("{err:#}"), want);
        }
    }

    #[test]
    fn one_pair_has_no_standard_error() {
        let p = paired(&rows(D, &[(7, 4.0)]), &rows(D, &[(7, 5.5)]), D).expect("same seed");
        assert_eq!(p.mean, -1.5);
        assert!(p.se.is_nan(), "se {}", p.se);
        assert_eq!((p.better, p.seeds), (0, 1));
    }

    /// A metric undefined on a seed (NaN, e.g. the mean drop distance of a policy that never
    /// dropped) or infinite there leaves that seed out of the pairing.
    #[test]
    fn non_finite_differences_are_left_out() {
        let m = Metric::MeanDropDistance;
        let policy = rows(
            m,
            &[
                (1, 12.0),
                (2, f64::NAN),
                (3, 20.0),
                (4, f64::INFINITY),
                (5, 8.0),
            ],
        );
        let baseline = rows(
            m,
            &[(1, 10.0), (2, 9.0), (3, 16.0), (4, 3.0), (5, f64::NAN)],
        );
        // Seeds 1 and 3 remain: differences 2 and 4, mean 3, sample variance 2, se 1.
        let p = paired(&policy, &baseline, m).expect("same seeds");
        assert_eq!(p.mean, 3.0);
        assert!((p.se - 1.0).abs() < 1e-12, "se {}", p.se);
        assert_eq!((p.better, p.seeds), (2, 2));
        // Infinity on both sides is no difference either (inf - inf = NaN).
        let inf = paired(
            &rows(m, &[(1, f64::INFINITY)]),
            &rows(m, &[(1, f64::INFINITY)]),
            m,
        )
        .expect("same seed");
        assert_eq!(inf.seeds, 0);
    }

    #[test]
    fn mean_std_is_per_metric_over_the_finite_values() {
        let a = Row::from_fn(|m| match m {
            Metric::DistanceReward => 1.0,
            Metric::Crashes => f64::NAN,
            _ => 0.0,
        });
        let b = Row::from_fn(|m| match m {
            Metric::DistanceReward => 3.0,
            Metric::Crashes => 5.0,
            _ => 0.0,
        });
        let s = mean_std(&[a, b]);
        assert_eq!(s[Metric::DistanceReward], (2.0, 1.0));
        assert_eq!(s[Metric::Crashes], (5.0, 0.0));
        assert_eq!(s[Metric::Recharges], (0.0, 0.0));
        let nothing = mean_std(&[]);
        assert!(nothing[Metric::DistanceReward].0.is_nan());
    }
}
