//! `reforest view RUN_DIR`: a finished `reforest sitl` run played back on the page, from its
//! `run.tlog` (what the vehicles said, [`reforest_sim::view::replay`]) and its `metrics.json`
//! (the world to regenerate, and the run's totals), with play / pause, seek and speed.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use reforest_sim::server::{VIEW_PERIOD, ViewControl};
use reforest_sim::view::ViewFrame;
use reforest_sim::world::env::Env;
use tokio::sync::watch;

/// The files of a run folder a replay reads.
pub const TLOG: &str = "run.tlog";
/// See [`TLOG`].
pub const METRICS: &str = "metrics.json";

/// The speed a replay starts at: a 3000-step run (300 s) in 30 s.
pub const START_SPEEDUP: f64 = 10.0;

/// A run folder, read: its world, its frames and what the page says of it.
pub struct Recorded {
    /// The run's world, regenerated.
    pub env: Env,
    /// One frame per decision step.
    pub frames: Vec<Arc<ViewFrame>>,
    /// For the page's `hello`: the folder's name, the run's settings and totals.
    pub about: serde_json::Value,
}

/// Reads the run folder `dir`: what is missing is named, before anything is served.
pub fn read(dir: &Path) -> Result<Recorded> {
    if !dir.is_dir() {
        bail!(
            "{}: no such folder (a run folder is what `reforest sitl --out DIR` writes)",
            dir.display()
        );
    }
    let (tlog, metrics) = (dir.join(TLOG), dir.join(METRICS));
    let missing: Vec<&str> = [(TLOG, &tlog), (METRICS, &metrics)]
        .into_iter()
        .filter(|(_, p)| !p.is_file())
        .map(|(name, _)| name)
        .collect();
    if !missing.is_empty() {
        bail!(
            "{}: no {} in this folder; a replay needs the run folder of `reforest sitl` \
             (its run.tlog: what the vehicles said; its metrics.json: the world and totals)",
            dir.display(),
            missing.join(" and no ")
        );
    }
    let text = std::fs::read_to_string(&metrics)
        .with_context(|| format!("reading {}", metrics.display()))?;
    let m: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", metrics.display()))?;
    let field = |k: &str| {
        m.get(k)
            .with_context(|| format!("{}: no \"{k}\"", metrics.display()))
    };
    let uint = |k: &str| -> Result<u64> {
        field(k)?
            .as_u64()
            .with_context(|| format!("{}: \"{k}\" is not a whole number", metrics.display()))
    };
    let seed = uint("seed")?;
    let difficulty = u8::try_from(uint("difficulty")?).context("difficulty beyond 255")?;
    let drones = uint("drones")? as usize;
    let comms = field("communication")?.as_bool().with_context(|| {
        format!(
            "{}: \"communication\" is not true or false",
            metrics.display()
        )
    })?;
    let scenario = crate::sitl_cmd::scenario(seed, difficulty, drones, comms)
        .with_context(|| format!("{}: the scenario it names", metrics.display()))?;
    let env = Env::new(scenario)?;
    let bytes = std::fs::read(&tlog).with_context(|| format!("reading {}", tlog.display()))?;
    let replay = reforest_sim::view::replay::replay(&bytes, &env)
        .map_err(|e| anyhow::anyhow!("{}: {e}", tlog.display()))?;
    if replay.read.torn_tail > 0 {
        tracing::warn!(
            "{}: the last {} bytes make no whole entry (the recorder stopped mid-write); replaying what precedes",
            tlog.display(),
            replay.read.torn_tail
        );
    }
    let frames: Vec<Arc<ViewFrame>> = replay.frames.into_iter().map(Arc::new).collect();
    let last = frames.last().expect("a replay has frames");
    let name = dir
        .canonicalize()
        .unwrap_or_else(|_| PathBuf::from(dir))
        .file_name()
        .map_or_else(
            || dir.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
    let about = serde_json::json!({
        "name": name,
        "first_step": frames[0].step,
        "last_step": last.step,
        "t_end": last.t,
        "frames": frames.len(),
        "model": m.get("model"),
        "autopilot": m.get("autopilot"),
        "clock": m.get("clock"),
        "steps": m.get("steps"),
        "totals": m.get("totals"),
        "skipped_entries": replay.read.skipped,
    });
    Ok(Recorded { env, frames, about })
}

/// Plays `frames` into `out` at the controls' speed, pausing at the end; a step sent on
/// `seek` moves the playhead there, and each jump of the playhead (a seek, Play from the end)
/// is counted in `seeks`: the page starts its trails and plots again on each. Ends when every
/// sender of `seek` is gone.
pub async fn play(
    frames: Vec<Arc<ViewFrame>>,
    out: Arc<watch::Sender<Arc<ViewFrame>>>,
    control: Arc<watch::Sender<ViewControl>>,
    mut seek: watch::Receiver<Option<u64>>,
    seeks: watch::Sender<u64>,
    dt_s: f64,
) {
    let last = frames.len() - 1;
    let mut pos = 0.0f64; // In frames, fractional.
    let mut shown = usize::MAX;
    let mut was_paused = control.borrow().paused;
    let mut tick = tokio::time::interval(VIEW_PERIOD);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            changed = seek.changed() => {
                if changed.is_err() {
                    return;
                }
                if let Some(step) = *seek.borrow_and_update() {
                    pos = frames.partition_point(|f| f.step < step).min(last) as f64;
                    seeks.send_modify(|n| *n += 1);
                }
            }
        }
        let c = *control.borrow();
        if was_paused && !c.paused && pos as usize >= last {
            pos = 0.0; // Play at the end: from the start again.
            seeks.send_modify(|n| *n += 1);
        }
        was_paused = c.paused;
        if !c.paused && shown != usize::MAX {
            pos += c.speedup * VIEW_PERIOD.as_secs_f64() / dt_s;
        }
        let i = (pos as usize).min(last);
        if i == last && !c.paused {
            control.send_modify(|c| c.paused = true);
            was_paused = true;
        }
        if i != shown {
            shown = i;
            let _ = out.send(Arc::clone(&frames[i]));
        }
    }
}

/// How long `frames` last at `speedup`, for the message on the terminal.
pub fn duration_at(frames: &[Arc<ViewFrame>], speedup: f64) -> Duration {
    let t = frames.last().map_or(0.0, |f| f.t) - frames.first().map_or(0.0, |f| f.t);
    Duration::from_secs_f64((t / speedup).max(0.0))
}
