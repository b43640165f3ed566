//! `reforest sitl`'s agent processes: started, watched, restarted when they die, stopped with
//! SIGTERM first, and reported.
//!
//! Every agent is started with `--parent-pid` (this process): on Linux it asks the kernel for
//! SIGTERM when its parent dies, so a `sitl` killed with `kill -9` leaves no agent holding its
//! port.

use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

/// An agent that exits with an error sooner than this after its start could not start (a
/// bad model, a port taken): it never flew.
const START_GRACE: Duration = Duration::from_secs(2);

/// One agent process and what became of it.
#[derive(Debug)]
struct Agent {
    sysid: u8,
    args: Vec<String>,
    log: PathBuf,
    child: Option<Child>,
    started: Instant,
    /// Lived past [`START_GRACE`] at least once.
    ran: bool,
    restarts: u32,
    /// Every exit seen while the swarm flew: how, and at which step.
    exits: Vec<(String, u64)>,
    /// How it ended when the run stopped it (None while running, or if it had died).
    final_status: Option<String>,
    peak_mb: Option<f64>,
}

/// The agent processes of a run.
#[derive(Debug)]
pub struct Supervisor {
    exe: PathBuf,
    rust_log: String,
    max_restarts: u32,
    agents: Vec<Agent>,
}

/// How a process ended, in words: `exit code 1`, `killed by SIGKILL`.
pub fn describe(status: ExitStatus) -> String {
    if let Some(code) = status.code() {
        return format!("exit code {code}");
    }
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt as _;
        if let Some(sig) = status.signal() {
            let name = match sig {
                1 => "SIGHUP",
                2 => "SIGINT",
                6 => "SIGABRT",
                9 => "SIGKILL",
                11 => "SIGSEGV",
                15 => "SIGTERM",
                _ => "",
            };
            return if name.is_empty() {
                format!("killed by signal {sig}")
            } else {
                format!("killed by {name}")
            };
        }
    }
    format!("{status}")
}

impl Supervisor {
    /// No agents yet; each may be restarted `max_restarts` times.
    pub fn new(exe: PathBuf, max_restarts: u32) -> Supervisor {
        Supervisor {
            exe,
            rust_log: std::env::var("RUST_LOG").unwrap_or_else(|_| "info".into()),
            max_restarts,
            agents: Vec::new(),
        }
    }

    /// Starts `reforest agent ARGS` for `sysid`, logging to `log` (created afresh).
    pub fn start(&mut self, sysid: u8, args: Vec<String>, log: &Path) -> Result<()> {
        let file = File::create(log).with_context(|| format!("creating {}", log.display()))?;
        let child = self
            .spawn(&args, file)
            .with_context(|| format!("starting agent {sysid}"))?;
        self.agents.push(Agent {
            sysid,
            args,
            log: log.to_path_buf(),
            child: Some(child),
            started: Instant::now(),
            ran: false,
            restarts: 0,
            exits: Vec::new(),
            final_status: None,
            peak_mb: None,
        });
        self.sample();
        Ok(())
    }

    fn spawn(&self, args: &[String], log: File) -> std::io::Result<Child> {
        Command::new(&self.exe)
            .arg("agent")
            .args(args)
            .arg(format!("--parent-pid={}", std::process::id()))
            .env("RUST_LOG", &self.rust_log)
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()
    }

    /// Looks at every agent: one that has exited is reported and, if `restart` and its
    /// restarts are not used up, started again (its log goes on). Returns what to tell the
    /// user, a line per event; `step` is the swarm's step now.
    pub fn poll(&mut self, step: u64, restart: bool) -> Vec<String> {
        let mut said = Vec::new();
        for k in 0..self.agents.len() {
            let a = &mut self.agents[k];
            if a.started.elapsed() >= START_GRACE && a.child.is_some() {
                a.ran = true;
            }
            let Some(child) = a.child.as_mut() else {
                continue;
            };
            let Ok(Some(status)) = child.try_wait() else {
                continue;
            };
            let how = describe(status);
            // Killed by a signal, it had started; an error exit this early means it could not.
            a.ran |= status.code().is_none();
            a.child = None;
            a.exits.push((how.clone(), step));
            let head = format!("agent {} {how} at step {step}", a.sysid);
            if !restart {
                continue;
            }
            if a.restarts >= self.max_restarts {
                said.push(format!(
                    "{head}: not restarted ({} restarts used, --restart-agents {}); its drone is left to its failsafe",
                    a.restarts, self.max_restarts
                ));
                continue;
            }
            a.restarts += 1;
            let n = a.restarts;
            let log = a.log.clone();
            let args = a.args.clone();
            let started = OpenOptions::new()
                .append(true)
                .create(true)
                .open(&log)
                .and_then(|mut f| {
                    let _ = writeln!(
                        f,
                        "--- reforest sitl: restart {n} at step {step} ({how}) ---"
                    );
                    self.spawn(&args, f)
                });
            let a = &mut self.agents[k];
            match started {
                Ok(child) => {
                    a.child = Some(child);
                    a.started = Instant::now();
                    said.push(format!("{head}: restarted ({n} of {})", self.max_restarts));
                }
                Err(e) => said.push(format!("{head}: restart failed: {e}")),
            }
        }
        self.sample();
        said
    }

    /// Reads each running agent's peak resident memory (VmHWM); an agent that has exited
    /// keeps the peak it was last seen with.
    pub fn sample(&mut self) {
        for a in &mut self.agents {
            if let Some(now) = a.child.as_ref().and_then(|c| peak_rss_mb(c.id())) {
                a.peak_mb = Some(a.peak_mb.map_or(now, |p| p.max(now)));
            }
        }
    }

    /// Stops every agent still running: SIGTERM (each writes its final stats line and
    /// exits), then after `grace` SIGKILL for any still there.
    pub fn stop(&mut self, grace: Duration) {
        self.sample();
        for a in &mut self.agents {
            if let Some(c) = &a.child {
                terminate(c);
            }
        }
        let end = Instant::now() + grace;
        loop {
            let mut running = 0;
            for a in &mut self.agents {
                if let Some(c) = a.child.as_mut() {
                    match c.try_wait() {
                        Ok(Some(status)) => {
                            a.final_status = Some(describe(status));
                            a.child = None;
                        }
                        _ => running += 1,
                    }
                }
            }
            if running == 0 || Instant::now() >= end {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        for a in &mut self.agents {
            if let Some(mut c) = a.child.take() {
                let _ = c.kill();
                a.final_status = c
                    .wait()
                    .ok()
                    .map(|s| format!("{} (did not stop on SIGTERM within {grace:?})", describe(s)));
            }
        }
    }

    /// Each agent's peak resident memory, MB.
    pub fn peak_mb(&self) -> Vec<Option<f64>> {
        self.agents.iter().map(|a| a.peak_mb).collect()
    }

    /// Agents that are not flying at the end: their last exit was not followed by a
    /// restart (died for good), or they never lived past their start.
    pub fn failures(&self) -> Vec<String> {
        self.agents
            .iter()
            .filter_map(|a| {
                let (how, step) = a.exits.last()?;
                if a.final_status.is_some() || a.child.is_some() {
                    return None; // Restarted and flying at the end.
                }
                Some(if a.ran {
                    format!("agent {} died for good ({how} at step {step})", a.sysid)
                } else {
                    format!(
                        "agent {} could not start ({how}; see {})",
                        a.sysid,
                        a.log.display()
                    )
                })
            })
            .collect()
    }

    /// Per agent: its status, restarts, every exit and how it ended, for `metrics.json`.
    pub fn report(&self) -> serde_json::Value {
        let failed = self.failures();
        serde_json::Value::Array(
            self.agents
                .iter()
                .map(|a| {
                    let prefix = format!("agent {} ", a.sysid);
                    let status = match failed.iter().find(|f| f.starts_with(&prefix)) {
                        Some(f) if f.contains("could not start") => "could not start",
                        Some(_) => "died",
                        None if a.restarts > 0 => "restarted",
                        None => "ok",
                    };
                    serde_json::json!({
                        "sysid": a.sysid,
                        "status": status,
                        "restarts": a.restarts,
                        "exits": a.exits.iter().map(|(how, step)| serde_json::json!({"status": how, "step": step})).collect::<Vec<_>>(),
                        "final": a.final_status,
                        "peak_rss_mb": a.peak_mb,
                    })
                })
                .collect(),
        )
    }
}

impl Drop for Supervisor {
    /// No exit path leaves an agent running.
    fn drop(&mut self) {
        for a in &mut self.agents {
            if let Some(mut c) = a.child.take() {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
}

/// Asks `child` to stop (SIGTERM on Unix; elsewhere it is killed).
fn terminate(child: &Child) {
    #[cfg(unix)]
    {
        if let Some(pid) = i32::try_from(child.id())
            .ok()
            .and_then(rustix::process::Pid::from_raw)
        {
            let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
        }
    }
    #[cfg(not(unix))]
    {
        let _ = child;
    }
}

/// Peak resident set (VmHWM) of process `pid`, MB, from `/proc/PID/status`.
fn peak_rss_mb(pid: u32) -> Option<f64> {
    crate::sitl_cmd::proc_status_mb(&pid.to_string(), "VmHWM:")
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;

    #[test]
    fn an_agent_that_cannot_start_is_restarted_then_reported_as_such() {
        // `false agent ... --parent-pid N` exits 1 at once, as an agent that cannot start.
        let dir = tempfile::tempdir().expect("tempdir");
        let mut s = Supervisor::new(PathBuf::from("false"), 2);
        s.start(4, vec!["--sysid=4".into()], &dir.path().join("agent_4.log"))
            .expect("starts");
        let mut said = Vec::new();
        let end = Instant::now() + Duration::from_secs(10);
        while Instant::now() < end && said.iter().all(|l: &String| !l.contains("not restarted")) {
            said.extend(s.poll(7, true));
            std::thread::sleep(Duration::from_millis(20));
        }
        assert!(
            said[0].contains("agent 4 exit code 1 at step 7: restarted (1 of 2)"),
            "{said:?}"
        );
        assert!(
            said.last()
                .is_some_and(|l| l.contains("not restarted (2 restarts used")),
            "{said:?}"
        );
        let failures = s.failures();
        assert_eq!(failures.len(), 1);
        assert!(
            failures[0].starts_with("agent 4 could not start (exit code 1"),
            "{failures:?}"
        );
        let r = s.report();
        assert_eq!(r[0]["status"], "could not start");
        assert_eq!(r[0]["restarts"], 2);
        assert_eq!(r[0]["exits"].as_array().map(Vec::len), Some(3));
        let log = std::fs::read_to_string(dir.path().join("agent_4.log")).expect("log");
        assert_eq!(
            log.matches("--- reforest sitl: restart").count(),
            2,
            "{log}"
        );
    }
}
