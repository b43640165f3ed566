//! Faults as a user meets them, on loopback with bounded waits: an agent killed with SIGKILL
//! (its drone's failsafe, `sitl`'s supervision and restarts), `sitl` stopped by SIGINT or
//! killed outright, ports already taken.

mod common;

use std::io::Read as _;
use std::net::UdpSocket;
use std::path::Path;
use std::process::Child;
use std::time::{Duration, Instant};

use common::{SpawnPiped, free_base, free_udp_port, reforest, wait};
use reforest_bridge::dialect::{MavMessage, MavModeFlag};
use reforest_bridge::frame::{self, DecodeStats};
use rustix::process::{Pid, Signal, kill_process};

/// A process killed on drop.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn signal(pid: u32, sig: Signal) {
    let pid = Pid::from_raw(i32::try_from(pid).expect("pid")).expect("pid");
    kill_process(pid, sig).expect("signal sent");
}

/// What a ground station has seen of vehicle 1.
#[derive(Debug, Default)]
struct Seen {
    /// `time_boot_ms` of the latest LOCAL_POSITION_NED.
    ms: u32,
    xy: Option<[f32; 2]>,
    /// Where it was first seen: the station, where it boots.
    start_xy: Option<[f32; 2]>,
    relative_alt_m: f32,
    mode: u32,
    armed: bool,
    /// EXTENDED_SYS_STATE says in the air (take-off over).
    in_air: bool,
    texts: Vec<String>,
}

impl Seen {
    fn apply(&mut self, m: &MavMessage) {
        match m {
            MavMessage::LOCAL_POSITION_NED(p) => {
                self.ms = p.time_boot_ms;
                self.xy = Some([p.x, p.y]);
                self.start_xy.get_or_insert([p.x, p.y]);
            }
            MavMessage::GLOBAL_POSITION_INT(g) => self.relative_alt_m = g.relative_alt as f32 / 1e3,
            MavMessage::HEARTBEAT(h) => {
                self.mode = h.custom_mode;
                self.armed = h
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
            }
            MavMessage::EXTENDED_SYS_STATE(e) => {
                self.in_air = e.landed_state
                    == reforest_bridge::dialect::MavLandedState::MAV_LANDED_STATE_IN_AIR;
            }
            MavMessage::STATUSTEXT(t) => self.texts.push(
                t.text
                    .to_str()
                    .unwrap_or("")
                    .trim_end_matches('\0')
                    .to_string(),
            ),
            _ => {}
        }
    }

    fn distance_to_station_m(&self) -> f32 {
        match (self.xy, self.start_xy) {
            (Some(a), Some(b)) => ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt(),
            _ => f32::INFINITY,
        }
    }
}

/// Reads vehicle 1's traffic on `gcs` into `seen` until `done` holds or `limit` passes.
fn watch_until(
    gcs: &UdpSocket,
    seen: &mut Seen,
    limit: Duration,
    mut done: impl FnMut(&Seen) -> bool,
) -> bool {
    let end = Instant::now() + limit;
    let mut buf = vec![0u8; 65_536];
    while Instant::now() < end {
        let Ok(n) = gcs.recv(&mut buf) else {
            continue;
        };
        frame::decode_datagram(&buf[..n], &mut DecodeStats::default(), |h, m| {
            if h.system_id == 1 && h.component_id == 1 {
                seen.apply(&m);
            }
        });
        if done(seen) {
            return true;
        }
    }
    false
}

const GUIDED: u32 = 4;
const RTL: u32 = 6;

/// One drone flown by a scripted agent process: `reforest sim` (x5) and `reforest agent`,
/// the sim's GCS traffic on the returned socket; (sim, agent, GCS socket, agent port).
fn one_flying_drone() -> (Proc, Proc, UdpSocket, u16) {
    let gcs = UdpSocket::bind("127.0.0.1:0").expect("bind");
    gcs.set_read_timeout(Some(Duration::from_millis(200)))
        .expect("timeout");
    let gcs_addr = gcs.local_addr().expect("addr").to_string();
    let port = free_base(1);
    let sim = Proc(
        reforest()
            .args(["sim", "--drones", "1", "--speedup", "5", "--steps", "20000"])
            .args(["--tcp-port", "0", "--radio-port", "0"])
            .args(["--agent-port", &port.to_string(), "--gcs", &gcs_addr])
            .spawn_piped("sim starts"),
    );
    let agent = Proc(
        reforest()
            .args(["agent", "--model", "scripted", "--sysid", "1"])
            .arg(format!("--connect=udpin:127.0.0.1:{port}"))
            .spawn_piped("agent starts"),
    );
    (sim, agent, gcs, port)
}

#[test]
fn a_killed_agent_is_noticed_and_its_drone_returns_and_lands_at_the_station() {
    let (_sim, mut agent, gcs, _) = one_flying_drone();
    let mut seen = Seen::default();
    let flying = watch_until(&gcs, &mut seen, Duration::from_secs(60), |s| {
        s.armed && s.mode == GUIDED && s.relative_alt_m > 15.0
    });
    assert!(flying, "the agent never took off: {seen:?}");
    let _ = agent.0.kill(); // SIGKILL: no goodbye.
    let _ = agent.0.wait();
    let killed_ms = seen.ms;
    let failsafe = watch_until(&gcs, &mut seen, Duration::from_secs(30), |s| {
        s.texts.iter().any(|t| t.contains("GCS Failsafe"))
    });
    assert!(failsafe, "no GCS failsafe after the agent died: {seen:?}");
    let after_s = f64::from(seen.ms - killed_ms) / 1000.0;
    eprintln!("kill -9 of the agent to the GCS failsafe: {after_s:.1} s simulated");
    assert!(
        after_s <= 5.0 + 1.0,
        "failsafe {after_s} s after the kill (FS_GCS_TIMEOUT 5 s + 1 s)"
    );
    assert!(
        watch_until(&gcs, &mut seen, Duration::from_secs(10), |s| s.mode == RTL),
        "the vehicle is in RTL: {seen:?}"
    );
    let landed = watch_until(&gcs, &mut seen, Duration::from_secs(120), |s| {
        !s.armed && s.relative_alt_m.abs() < 1.0
    });
    assert!(landed, "did not land and disarm: {seen:?}");
    assert!(
        seen.distance_to_station_m() < 3.0,
        "landed {} m from the station",
        seen.distance_to_station_m()
    );
}

/// The pid of `reforest agent --sysid=SYSID` started by `parent`, waiting up to 10 s.
fn agent_pid(parent: u32, sysid: u8) -> u32 {
    let end = Instant::now() + Duration::from_secs(10);
    let want = format!("--sysid={sysid}");
    while Instant::now() < end {
        for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
            let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
                continue;
            };
            let stat = std::fs::read_to_string(e.path().join("stat")).unwrap_or_default();
            // pid (comm) state ppid ...: comm may hold spaces, so read after the last ')'.
            let ppid = stat
                .rsplit(')')
                .next()
                .and_then(|rest| rest.split_whitespace().nth(1))
                .and_then(|p| p.parse::<u32>().ok());
            let cmdline = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
            let args: Vec<String> = cmdline
                .split(|&b| b == 0)
                .map(|a| String::from_utf8_lossy(a).into_owned())
                .collect();
            if ppid == Some(parent) && args.iter().any(|a| a == &want) {
                return pid;
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!("no agent {sysid} under pid {parent}");
}

/// Waits up to `limit` for `file` to contain `needle` `times` times.
fn log_says(file: &Path, needle: &str, times: usize, limit: Duration) -> bool {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        let text = std::fs::read_to_string(file).unwrap_or_default();
        if text.matches(needle).count() >= times {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    false
}

/// `reforest sitl` with two scripted drones in real time, into `out`, with free ports.
fn sitl(out: &Path, steps: &str, extra: &[&str]) -> (Proc, u16) {
    let agents = free_base(2);
    let radio = free_udp_port().to_string();
    let child = reforest()
        .args([
            "sitl",
            "--drones",
            "2",
            "--model",
            "scripted",
            "--speedup",
            "10",
        ])
        .args(["--steps", steps, "--agent-port", &agents.to_string()])
        .args(["--radio-port", &radio])
        .args(extra)
        .arg("--out")
        .arg(out)
        .spawn_piped("sitl starts");
    (Proc(child), agents)
}

fn metrics(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).expect("metrics.json"))
        .expect("json")
}

/// Waits for `p` to exit; its exit code (None: killed by a signal) and what it printed.
fn exit_of(p: &mut Proc, limit: Duration) -> (Option<i32>, String) {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        if let Ok(Some(status)) = p.0.try_wait() {
            let mut out = String::new();
            for s in [
                p.0.stdout
                    .take()
                    .map(|s| Box::new(s) as Box<dyn std::io::Read>),
                p.0.stderr
                    .take()
                    .map(|s| Box::new(s) as Box<dyn std::io::Read>),
            ]
            .into_iter()
            .flatten()
            {
                let mut s = s;
                let _ = s.read_to_string(&mut out);
            }
            return (status.code(), out);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!("still running after {limit:?}");
}

#[test]
fn sitl_restarts_a_killed_agent_which_takes_its_drone_back() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (mut run, _) = sitl(dir.path(), "1200", &[]);
    let log = dir.path().join("agent_1.log");
    assert!(
        log_says(&log, "vehicle locked", 1, Duration::from_secs(30)),
        "agent 1 never flew"
    );
    signal(agent_pid(run.0.id(), 1), Signal::KILL);
    // Restarted, it brings its drone up again in the air and flies on.
    assert!(
        log_says(&log, "vehicle locked", 2, Duration::from_secs(30)),
        "the restarted agent never took its drone back:\n{}",
        std::fs::read_to_string(&log).unwrap_or_default()
    );
    let (code, out) = exit_of(&mut run, Duration::from_secs(120));
    assert_eq!(code, Some(0), "{out}");
    assert!(out.contains("agent 1 killed by SIGKILL"), "{out}");
    let m = metrics(dir.path());
    let a = &m["agents"][0];
    assert_eq!(a["status"], "restarted", "{a}");
    assert_eq!(a["restarts"], 1);
    assert_eq!(a["exits"][0]["status"], "killed by SIGKILL");
    assert_eq!(m["agents"][1]["status"], "ok");
    assert_eq!(m["interrupted"], false);
}

#[test]
fn sitl_without_restarts_fails_when_an_agent_dies() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (mut run, _) = sitl(dir.path(), "600", &["--restart-agents", "0"]);
    assert!(log_says(
        &dir.path().join("agent_2.log"),
        "vehicle locked",
        1,
        Duration::from_secs(30)
    ));
    signal(agent_pid(run.0.id(), 2), Signal::KILL);
    let (code, out) = exit_of(&mut run, Duration::from_secs(120));
    assert_eq!(code, Some(1), "{out}");
    assert!(out.contains("agent 2 died for good"), "{out}");
    let m = metrics(dir.path());
    assert_eq!(m["agents"][1]["status"], "died");
    assert_eq!(m["agents"][0]["status"], "ok");
}

#[test]
fn sigint_stops_sitl_with_130_and_every_file_complete() {
    stopped_by(Signal::INT, 130, "SIGINT");
}

#[test]
fn sigterm_stops_sitl_with_143_and_every_file_complete() {
    stopped_by(Signal::TERM, 143, "SIGTERM");
}

fn stopped_by(sig: Signal, want: i32, name: &str) {
    let dir = tempfile::tempdir().expect("tempdir");
    let (mut run, _) = sitl(dir.path(), "100000", &[]);
    assert!(log_says(
        &dir.path().join("agent_1.log"),
        "vehicle locked",
        1,
        Duration::from_secs(30)
    ));
    signal(run.0.id(), sig);
    let (code, out) = exit_of(&mut run, Duration::from_secs(30));
    assert_eq!(code, Some(want), "{out}");
    assert!(out.contains(&format!("interrupted by {name}")), "{out}");
    let m = metrics(dir.path());
    assert_eq!(m["interrupted"], true);
    for f in ["run.tlog", "metrics.csv", "summary.txt", "flight_paths.png"] {
        assert!(dir.path().join(f).exists(), "{f} missing");
    }
    assert_eq!(tlog_tail(&dir.path().join("run.tlog")), 0, "whole entries");
    for i in 1..=2 {
        // SIGTERM first: each agent wrote its final stats line and exited cleanly.
        let log = std::fs::read_to_string(dir.path().join(format!("agent_{i}.log"))).expect("log");
        assert!(log.contains(&format!("agent {i}: ")), "agent {i}:\n{log}");
        assert_eq!(m["agents"][i - 1]["final"], "exit code 0");
    }
}

#[test]
fn a_killed_sitl_leaves_no_agent_behind_and_a_readable_tlog() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (mut run, agents) = sitl(dir.path(), "100000", &[]);
    assert!(log_says(
        &dir.path().join("agent_2.log"),
        "vehicle locked",
        1,
        Duration::from_secs(30)
    ));
    let pids = [agent_pid(run.0.id(), 1), agent_pid(run.0.id(), 2)];
    let _ = run.0.kill();
    let _ = run.0.wait();
    // The agents see their parent die and exit, freeing their ports.
    let end = Instant::now() + Duration::from_secs(10);
    let gone = |pid: u32| !Path::new(&format!("/proc/{pid}")).exists() || zombie(pid);
    while Instant::now() < end && !pids.iter().all(|&p| gone(p)) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(pids.iter().all(|&p| gone(p)), "agents still running");
    for port in [agents, agents + 1] {
        assert!(
            UdpSocket::bind(("127.0.0.1", port)).is_ok(),
            "port {port} still taken"
        );
    }
    assert_eq!(tlog_tail(&dir.path().join("run.tlog")), 0, "whole entries");
}

fn zombie(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| {
            s.rsplit(')')
                .next()
                .unwrap_or("")
                .trim_start()
                .starts_with('Z')
        })
        .unwrap_or(true)
}

/// Bytes after the last whole entry of a tlog (8-byte stamp, then a MAVLink 2 frame).
fn tlog_tail(path: &Path) -> usize {
    let bytes = std::fs::read(path).expect("tlog");
    let mut at = 0;
    while at + 8 + 3 <= bytes.len() {
        let f = &bytes[at + 8..];
        assert_eq!(f[0], 0xFD, "a MAVLink 2 frame at byte {}", at + 8);
        let signed = f[2] & 1 != 0;
        let len = 10 + usize::from(f[1]) + 2 + if signed { 13 } else { 0 };
        if at + 8 + len > bytes.len() {
            break;
        }
        at += 8 + len;
    }
    bytes.len() - at
}

#[test]
fn sitl_names_a_taken_port_and_its_flag_before_creating_anything() {
    let dir = tempfile::tempdir().expect("tempdir");
    let base = free_base(2);
    let _taken = UdpSocket::bind(("127.0.0.1", base + 1)).expect("bind");
    let out = dir.path().join("run");
    let mut run = Proc(
        reforest()
            .args(["sitl", "--drones", "2", "--model", "scripted"])
            .args(["--agent-port", &base.to_string()])
            .args(["--radio-port", &free_udp_port().to_string()])
            .arg("--out")
            .arg(&out)
            .spawn_piped("sitl starts"),
    );
    let (ok, said) = wait(&mut run.0, Duration::from_secs(30));
    assert!(!ok, "{said}");
    assert!(
        said.contains(&format!("UDP port {}", base + 1)) && said.contains("--agent-port"),
        "{said}"
    );
    assert!(!out.exists(), "the run folder was created");

    let radio = UdpSocket::bind("127.0.0.1:0").expect("bind");
    let port = radio.local_addr().expect("addr").port();
    let mut run = Proc(
        reforest()
            .args(["sitl", "--drones", "2", "--model", "scripted"])
            .args(["--agent-port", &free_base(2).to_string()])
            .args(["--radio-port", &port.to_string()])
            .arg("--out")
            .arg(&out)
            .spawn_piped("sitl starts"),
    );
    let (ok, said) = wait(&mut run.0, Duration::from_secs(30));
    assert!(!ok, "{said}");
    assert!(
        said.contains(&format!("UDP port {port}")) && said.contains("--radio-port"),
        "{said}"
    );
    assert!(!out.exists(), "the run folder was created");
}

#[test]
fn an_agent_ignores_forged_telemetry_and_floods_from_other_ports() {
    let (_sim, mut agent, gcs, port) = one_flying_drone();
    let mut seen = Seen::default();
    assert!(
        watch_until(&gcs, &mut seen, Duration::from_secs(60), |s| {
            s.armed && s.mode == GUIDED && s.in_air
        }),
        "the agent never took off: {seen:?}"
    );
    // The agent saw the take-off end (its bring-up done) and locked onto its vehicle.
    let airborne_ms = seen.ms;
    watch_until(&gcs, &mut seen, Duration::from_secs(10), |s| {
        s.ms > airborne_ms + 1000
    });
    // A forger on another port speaks as vehicle 1 (heartbeat and position frames), then
    // floods the agent's port, for 10 simulated seconds.
    let forger = UdpSocket::bind("127.0.0.1:0").expect("bind");
    forger.set_nonblocking(true).expect("nonblocking");
    let me = reforest_bridge::mavlink::MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };
    let mut forged = frame::to_bytes(
        me,
        &MavMessage::HEARTBEAT(reforest_bridge::dialect::HEARTBEAT_DATA {
            custom_mode: GUIDED,
            ..Default::default()
        }),
    );
    forged.extend(frame::to_bytes(
        me,
        &MavMessage::LOCAL_POSITION_NED(reforest_bridge::dialect::LOCAL_POSITION_NED_DATA {
            time_boot_ms: seen.ms + 100,
            ..Default::default()
        }),
    ));
    let start_xy = seen.xy.expect("position");
    let start_ms = seen.ms;
    let mut travelled = 0.0f32;
    let mut last = start_xy;
    let mut k = 0u64;
    let to = ("127.0.0.1", port);
    while seen.ms < start_ms + 10_000 {
        for _ in 0..200 {
            let bytes: &[u8] = if k % 2 == 0 { &forged } else { &[0xFD; 1200] };
            let _ = forger.send_to(bytes, to);
            k += 1;
        }
        let mut buf = [0u8; 2048];
        assert!(
            forger.recv_from(&mut buf).is_err(),
            "the agent answered the forger"
        );
        watch_until(&gcs, &mut seen, Duration::from_millis(1), |_| true);
        if let Some(xy) = seen.xy {
            travelled += ((xy[0] - last[0]).powi(2) + (xy[1] - last[1]).powi(2)).sqrt();
            last = xy;
        }
        assert!(k < 50_000_000, "bounded");
    }
    assert!(
        travelled > 10.0,
        "the drone flew {travelled} m in 10 s under the flood ({k} datagrams)"
    );
    let _ = agent.0.kill();
    let (_, said) = wait(&mut agent.0, Duration::from_secs(5));
    assert!(
        said.contains("datagrams from an address other than the vehicle's ignored"),
        "{said}"
    );
}

#[test]
fn a_lossy_laggy_swarm_still_plants_and_recharges() {
    // The soak: 10 drones, 20 % loss, 50 ms latency, 20 ms jitter, 5 % duplicates
    // on every agent link, both ways, 3000 steps in real time.
    let dir = tempfile::tempdir().expect("tempdir");
    let agents = free_base(10);
    let mut run = Proc(
        reforest()
            .args([
                "sitl",
                "--drones",
                "10",
                "--model",
                "scripted",
                "--speedup",
                "10",
            ])
            .args(["--steps", "3000", "--json"])
            .args(["--agent-port", &agents.to_string()])
            .args(["--radio-port", &free_udp_port().to_string()])
            .args(["--link-loss", "0.2", "--link-latency-ms", "50"])
            .args(["--link-jitter-ms", "20", "--link-duplicate", "0.05"])
            .arg("--out")
            .arg(dir.path())
            .spawn_piped("sitl starts"),
    );
    let (code, out) = exit_of(&mut run, Duration::from_secs(300));
    assert_eq!(code, Some(0), "{out}");
    let m = metrics(dir.path());
    for (i, d) in m["per_drone"]
        .as_array()
        .expect("per drone")
        .iter()
        .enumerate()
    {
        assert!(
            d["drops"].as_u64() >= Some(1),
            "drone {} planted nothing: {d}",
            i + 1
        );
        assert!(
            d["recharges"].as_u64() >= Some(1),
            "drone {} never recharged: {d}",
            i + 1
        );
        assert_eq!(d["crashes"], 0, "drone {}", i + 1);
    }
    for a in m["agents"].as_array().expect("agents") {
        assert_eq!(a["status"], "ok", "{a}");
    }
}

#[test]
fn lockstep_keeps_stepping_under_loss() {
    // A lost frame or answer costs a resend (100 ms), not the step's timeout.
    let dir = tempfile::tempdir().expect("tempdir");
    let t0 = Instant::now();
    let (mut run, _) = sitl(
        dir.path(),
        "150",
        &["--lockstep", "--link-loss", "0.2", "--json"],
    );
    let (code, out) = exit_of(&mut run, Duration::from_secs(240));
    assert_eq!(code, Some(0), "{out}");
    let m = metrics(dir.path());
    assert_eq!(m["steps"], 150);
    eprintln!(
        "lockstep, 2 drones, 20 % loss: 150 steps in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
}
