//! End-to-end: `reforest sim` as a user runs it, flown and watched by independent clients
//! (pymavlink, MAVProxy, MAVSDK-Python with its mavsdk_server, dronekit), each installed into `target/tmp/pyenv` from PyPI by the first test
//! that needs it. Everything runs on loopback with bounded waits.

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::Duration;

use common::{SpawnPiped, free_base, free_udp_port, succeeds, succeeds_within, text, wait};

/// The test virtualenv's python, created on first use.
fn python() -> &'static Path {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(|| {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let reqs = std::fs::read_to_string(root.join("tests/python/requirements.txt"))
            .expect("requirements");
        let nodeps = std::fs::read_to_string(root.join("tests/python/requirements-nodeps.txt"))
            .expect("requirements");
        let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("pyenv");
        let py = venv.join("bin/python");
        let marker = venv.join("installed.txt");
        let want = format!("{reqs}\n--no-deps\n{nodeps}");
        if std::fs::read_to_string(&marker).ok().as_deref() == Some(want.as_str()) && py.exists() {
            return py;
        }
        succeeds(
            Command::new("python3")
                .args(["-m", "venv", "--clear"])
                .arg(&venv),
        );
        // `python -m pip install -q --disable-pip-version-check FLAGS... -r FILE`.
        let pip_install = |flags: &[&str], file: &str| {
            succeeds(
                Command::new(&py)
                    .args(["-m", "pip", "install", "-q", "--disable-pip-version-check"])
                    .args(flags)
                    .arg("-r")
                    .arg(root.join(file)),
            )
        };
        pip_install(&[], "tests/python/requirements.txt");
        pip_install(&["--no-deps"], "tests/python/requirements-nodeps.txt");
        std::fs::write(&marker, want).expect("marker");
        py
    })
}

/// A running `reforest sim`, killed on drop.
struct Sim(Child);

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn sim(args: &[&str]) -> Sim {
    // No TCP, and no radio unless the test asks for one: fixed default ports would collide.
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_reforest"));
    cmd.arg("sim").args(["--tcp-port", "0"]);
    if !args.contains(&"--radio-port") {
        cmd.args(["--radio-port", "0"]);
    }
    let child = cmd.args(args).spawn_piped("reforest sim starts");
    Sim(child)
}

/// Runs `tests/python/read_tlog.py` on `tlog`: per-type message counts and the systems seen.
fn read_tlog(py: &Path, tlog: &Path) -> serde_json::Value {
    let read = succeeds(
        Command::new(py)
            .arg(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/tests/python/read_tlog.py"
            ))
            .arg(tlog),
    );
    serde_json::from_str(text(&read.stdout).trim()).expect("json")
}

/// `reforest sim --drones DRONES --speedup SPEEDUP --steps STEPS`, its GCS endpoint a free
/// loopback port and its tlog `dir/NAME`: the running sim, the GCS address, the tlog path.
fn recorded_sim(
    dir: &Path,
    name: &str,
    drones: u16,
    speedup: &str,
    steps: &str,
) -> (Sim, String, PathBuf) {
    recorded_sim_with(dir, name, drones, speedup, steps, &[])
}

/// [`recorded_sim`] with more flags.
fn recorded_sim_with(
    dir: &Path,
    name: &str,
    drones: u16,
    speedup: &str,
    steps: &str,
    extra: &[&str],
) -> (Sim, String, PathBuf) {
    let tlog = dir.join(name);
    let gcs = format!("127.0.0.1:{}", free_udp_port());
    let agents = free_base(drones).to_string();
    let drones = drones.to_string();
    let mut all = vec![
        "--drones",
        &drones,
        "--speedup",
        speedup,
        "--steps",
        steps,
        "--gcs",
        &gcs,
        "--agent-port",
        &agents,
        "--tlog",
        tlog.to_str().expect("utf-8"),
    ];
    all.extend_from_slice(extra);
    let s = sim(&all);
    (s, gcs, tlog)
}

/// Waits up to `limit` for the sim `s` to stop by itself after `steps` steps; returns what it
/// printed.
fn stops_after(s: &mut Sim, steps: u64, limit: Duration) -> String {
    let out = succeeds_within(&mut s.0, limit, "sim");
    assert!(
        out.contains(&format!("stopped after {steps} steps")),
        "{out}"
    );
    out
}

#[test]
fn pymavlink_flies_a_vehicle_end_to_end() {
    let py = python();
    let gcs = free_udp_port();
    let agents = free_base(3).to_string();
    let gcs_addr = format!("127.0.0.1:{gcs}");
    let _sim = sim(&[
        "--drones",
        "3",
        "--speedup",
        "4",
        "--gcs",
        &gcs_addr,
        "--agent-port",
        &agents,
    ]);
    let mut client = Command::new(py)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/python/sitl_client.py"
        ))
        .args([
            "--connect",
            &format!("udpin:{gcs_addr}"),
            "--drones",
            "3",
            "--timeout",
            "90",
        ])
        .spawn_piped("python runs");
    let out = succeeds_within(&mut client, Duration::from_secs(120), "pymavlink client");
    for check in [
        "heartbeats from systems [1, 2, 3]",
        "seed drop ACCEPTED",
        "camera frame 16x16",
        "second drop FAILED",
        "all checks passed",
    ] {
        assert!(out.contains(check), "missing {check:?} in:\n{out}");
    }
}

/// Runs `tests/python/SCRIPT` against vehicle 1 of a one-drone `reforest sim` (at 3x real
/// time) on a free agent port, with `extra` arguments after the port; asserts every `check`
/// line is in what it printed.
fn client_flies_vehicle_1(script: &str, extra: &[String], checks: &[&str]) {
    client_flies_vehicle_1_of("ardupilot", script, extra, checks);
}

/// [`client_flies_vehicle_1`] with the vehicle presenting itself as `autopilot`.
fn client_flies_vehicle_1_of(autopilot: &str, script: &str, extra: &[String], checks: &[&str]) {
    let py = python();
    let agents = free_base(1).to_string();
    let gcs = format!("127.0.0.1:{}", free_udp_port());
    let _sim = sim(&[
        "--autopilot",
        autopilot,
        "--drones",
        "1",
        "--speedup",
        "3",
        "--gcs",
        &gcs,
        "--agent-port",
        &agents,
    ]);
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/python")
        .join(script);
    let mut client = Command::new(py)
        .arg(path)
        .arg(&agents)
        .args(extra)
        .spawn_piped("python client runs");
    let out = succeeds_within(&mut client, Duration::from_secs(300), script);
    for check in checks {
        assert!(out.contains(check), "missing {check:?} in:\n{out}");
    }
}

/// A free TCP port for mavsdk_server's gRPC (bound then released).
fn free_grpc_port() -> String {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port()
        .to_string()
}

#[test]
fn mavsdk_arms_takes_off_goes_to_a_location_flies_a_mission_and_returns() {
    client_flies_vehicle_1(
        "mavsdk_client.py",
        &[free_grpc_port()],
        &[
            "ok: health_all_ok",
            "ok: armed in the boot mode",
            "ok: took off to 10 m",
            "ok: goto_location arrived within",
            "ok: mission downloaded (5 items, home first)",
            "ok: a geofence upload is refused (ERROR)",
            "ok: geofence cleared, the mission untouched",
            "ok: mission flown to item 4 of 5",
            "ok: the gripper released the seed on the way",
            "ok: RTL landed",
        ],
    );
}

/// MAVSDK on `reforest sim --autopilot px4`, as on PX4 SITL: Hold at boot, bytewise INT32
/// parameters, take-off to MIS_TAKEOFF_ALT, go-to, offboard body velocity at MAVSDK's 20 Hz,
/// offboard stop into Hold, a three-waypoint mission with a gripper release numbered from 0
/// (no home item), Return and the auto-disarm.
#[test]
fn mavsdk_flies_the_px4_personality_offboard_and_mission_included() {
    client_flies_vehicle_1_of(
        "px4",
        "mavsdk_px4_client.py",
        &[free_grpc_port()],
        &[
            "ok: health_all_ok",
            "ok: boots in HOLD",
            "ok: params MAV_SYS_ID 1, COM_OBL_RC_ACT set 5 and back",
            "ok: armed in HOLD",
            "ok: took off to MIS_TAKEOFF_ALT 10 m, then HOLD",
            "ok: goto_location arrived within",
            "ok: offboard body velocity moved",
            "ok: offboard stop: HOLD",
            "ok: mission uploaded and downloaded (4 items from 0, no home item)",
            "ok: mission flown to item 3 of 4",
            "ok: the gripper released the seed on the way",
            "ok: RTL landed",
        ],
    );
}

#[test]
fn dronekit_waits_ready_takes_off_goes_to_and_downloads_the_mission() {
    client_flies_vehicle_1(
        "dronekit_client.py",
        &[],
        &[
            "ok: wait_ready(True): mode STABILIZE, GPS fix 3",
            "ok: is_armable and ekf_ok",
            "ok: simple_takeoff",
            "ok: simple_goto arrived within",
            "ok: commands.download(): 0 items, home",
            "ok: RTL landed",
        ],
    );
}

/// MAVProxy flies the industry's way of seeding beside the swarm: `wp load` of a QGC WPL 110
/// plan (take-off, a waypoint, a gripper release, another waypoint, RTL), `wp list`, then
/// GUIDED, arm, take-off, `guided LAT LON ALT`, and `mode auto`; the vehicle's tlog shows the
/// go-to reached, every navigation item reached, the seed released and the landing.
/// MAVProxy on the ground-station link `gcs`, its state in `dir`, its console on stdin.
fn mavproxy(py: &Path, gcs: &str, dir: &Path) -> Child {
    Command::new(py)
        .arg(py.parent().expect("bin").join("mavproxy.py"))
        .arg(format!("--master=udpin:{gcs}"))
        .arg("--state-basedir")
        .arg(dir)
        .stdin(Stdio::piped())
        .spawn_piped("mavproxy starts")
}

/// Types `steps` into `mp`'s console on a thread, each after its wait in seconds; stops at
/// the first write that fails (MAVProxy gone).
fn type_into<'a>(
    mp: &mut Child,
    steps: impl IntoIterator<Item = (u64, &'a str)>,
) -> std::thread::JoinHandle<()> {
    let mut stdin = mp.stdin.take().expect("stdin");
    let steps: Vec<(u64, String)> = steps.into_iter().map(|(w, c)| (w, c.to_string())).collect();
    std::thread::spawn(move || {
        for (wait_s, cmd) in steps {
            std::thread::sleep(Duration::from_secs(wait_s));
            if writeln!(stdin, "{cmd}").is_err() {
                return;
            }
        }
    })
}

#[test]
fn mavproxy_loads_a_qgc_plan_goes_where_guided_says_and_flies_the_plan_in_auto() {
    use std::io::BufRead;
    let py = python();
    let dir = tempfile::tempdir().expect("tempdir");
    let (mut s, gcs, tlog) = recorded_sim(dir.path(), "sim.tlog", 1, "2", "1700");
    // The first line names the station (home), in metres east and north of the map centre.
    let mut sim_out = std::io::BufReader::new(s.0.stdout.take().expect("stdout"));
    let mut first = String::new();
    sim_out.read_line(&mut first).expect("the sim's first line");
    let station = first
        .split_once("station at (")
        .and_then(|(_, r)| r.split_once(')'))
        .map(|(xy, _)| {
            let v: Vec<f64> = xy
                .split(',')
                .map(|p| {
                    p.trim()
                        .split(' ')
                        .next()
                        .unwrap_or("")
                        .parse()
                        .expect("a number")
                })
                .collect();
            (v[0], v[1])
        })
        .unwrap_or_else(|| panic!("no station in {first:?}"));
    let geo = reforest_bridge::geo::GeoOrigin::default();
    let at = |east: f64, north: f64| {
        let (lat, lon, _) = geo.to_global([station.0 + east, station.1 + north, 0.0]);
        (lat, lon)
    };
    let (home, wp1, wp2, guided) = (at(0.0, 0.0), at(30.0, 0.0), at(30.0, 30.0), at(0.0, 30.0));
    let plan = dir.path().join("plan.txt");
    let row = |seq: u8, frame: u8, cmd: u16, p1: f32, (lat, lon): (f64, f64), alt: f32| {
        let current = u8::from(seq == 0);
        format!("{seq}\t{current}\t{frame}\t{cmd}\t{p1}\t0\t0\t0\t{lat:.7}\t{lon:.7}\t{alt}\t1")
    };
    let rows = [
        "QGC WPL 110".to_string(),
        row(0, 0, 16, 0.0, home, 0.0),
        row(1, 3, 22, 0.0, (0.0, 0.0), 10.0),
        row(2, 3, 16, 0.0, wp1, 12.0),
        row(3, 3, 211, 1.0, (0.0, 0.0), 0.0),
        row(4, 3, 16, 0.0, wp2, 12.0),
        row(5, 3, 20, 0.0, (0.0, 0.0), 0.0),
    ];
    std::fs::write(&plan, rows.join("\n") + "\n").expect("plan");
    let mut mp = mavproxy(py, &gcs, dir.path());
    let load = format!("wp load {}", plan.display());
    let go = format!("guided {:.7} {:.7} 15", guided.0, guided.1);
    let script = type_into(
        &mut mp,
        [
            (5, load.as_str()),
            (3, "wp list"),
            (2, "mode guided"),
            (1, "arm throttle"),
            (1, "takeoff 10"),
            (5, go.as_str()),
            (6, "mode auto"),
            (30, "exit"),
        ],
    );
    let (_, mp_out) = wait(&mut mp, Duration::from_secs(80));
    let _ = script.join();
    let (_, _) = wait(&mut s.0, Duration::from_secs(60));
    drop(sim_out);
    for said in [
        "Sent all 6 waypoints",
        "Got MISSION_ACK: TYPE_MISSION: ACCEPTED",
        "NAV_TAKEOFF: ACCEPTED",
        "DO_REPOSITION: ACCEPTED",
        "Mode AUTO",
    ] {
        assert!(
            mp_out.contains(said),
            "MAVProxy did not say {said:?}:\n{mp_out}"
        );
    }
    assert!(!mp_out.contains("Traceback"), "{mp_out}");
    let probe = succeeds(
        Command::new(py)
            .arg(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/tests/python/mission_probe.py"
            ))
            .arg(&tlog)
            .args([guided, wp1, wp2].map(|(lat, lon)| format!("{lat:.7},{lon:.7}"))),
    );
    let v: serde_json::Value = serde_json::from_str(text(&probe.stdout).trim()).expect("json");
    let closest: Vec<f64> = v["closest_m"]
        .as_array()
        .expect("closest")
        .iter()
        .map(|c| c.as_f64().unwrap_or(f64::INFINITY))
        .collect();
    assert!(
        closest.iter().all(|&c| c < 2.5),
        "guided, wp1, wp2 within 2.5 m: {v}"
    );
    let reached: Vec<u64> = v["reached"]
        .as_array()
        .expect("reached")
        .iter()
        .filter_map(serde_json::Value::as_u64)
        .collect();
    assert_eq!(reached, vec![1, 2, 4, 5], "{v}");
    assert!(v["texts"].to_string().contains("Seed released"), "{v}");
    assert!(v["modes"].to_string().contains('3'), "AUTO flown: {v}");
    assert_eq!(
        v["armed_at_end"],
        serde_json::json!(false),
        "landed and disarmed: {v}"
    );
}

/// The scripts in `examples/` against a two-drone sim: one flies vehicle 1 by hand while the
/// other flies a seeding mission on vehicle 2, a third watches both from the GCS port, and the
/// run's tlog becomes a CSV with both drops.
#[test]
fn the_examples_fly_watch_and_convert_a_run() {
    let py = python();
    let dir = tempfile::tempdir().expect("tempdir");
    let agents = free_base(2);
    let base = agents.to_string();
    let tlog = dir.path().join("run.tlog");
    let gcs = format!("127.0.0.1:{}", free_udp_port());
    let mut s = sim(&[
        "--drones",
        "2",
        "--speedup",
        "3",
        "--steps",
        "1500",
        "--gcs",
        &gcs,
        "--agent-port",
        &base,
        "--tlog",
        tlog.to_str().expect("utf-8"),
    ]);
    let example = |name: &str| {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("examples")
            .join(name)
    };
    let run = |name: &str, args: &[String]| {
        Command::new(py)
            .arg(example(name))
            .args(args)
            .spawn_piped(name)
    };
    let link = |i: u16| format!("udpin:127.0.0.1:{}", agents + i);
    let mut watch = run(
        "watch_swarm.py",
        &[format!("--connect=udpin:{gcs}"), "--seconds=8".into()],
    );
    let mut by_hand = run("fly_by_hand.py", &[format!("--connect={}", link(0))]);
    let mut mission = run("seeding_mission.py", &[format!("--connect={}", link(1))]);
    let watched = succeeds_within(&mut watch, Duration::from_secs(30), "watch_swarm.py");
    let flown = succeeds_within(&mut by_hand, Duration::from_secs(150), "fly_by_hand.py");
    let seeded = succeeds_within(&mut mission, Duration::from_secs(200), "seeding_mission.py");
    stops_after(&mut s, 1500, Duration::from_secs(90));
    for (out, line) in [
        (&watched, "drone   1"),
        (&watched, "drone   2"),
        (&watched, "seed yes"),
        (&flown, "airborne at 10 m"),
        (&flown, "MAV_CMD_DO_GRIPPER: MAV_RESULT_ACCEPTED"),
        (&flown, "landed and disarmed"),
        (&seeded, "mission of 6 items accepted"),
        (&seeded, "vehicle: Seed released"),
        (&seeded, "reached item 4: MAV_CMD_NAV_WAYPOINT"),
        (&seeded, "mission flown: landed and disarmed"),
    ] {
        assert!(out.contains(line), "missing {line:?} in:\n{out}");
    }
    let csv = dir.path().join("run.csv");
    let said = succeeds(
        Command::new(py)
            .arg(example("tlog_to_csv.py"))
            .arg(&tlog)
            .arg(&csv),
    );
    let table = std::fs::read_to_string(&csv).expect("the CSV");
    let drops: Vec<&str> = table.lines().filter(|l| l.contains(",drop,")).collect();
    assert_eq!(drops.len(), 2, "a drop by each drone:\n{drops:?}");
    assert!(drops.iter().any(|l| l.split(',').nth(1) == Some("1")));
    assert!(drops.iter().any(|l| l.split(',').nth(1) == Some("2")));
    assert!(
        text(&said.stderr).contains("2 drops from 2 drones"),
        "{}",
        text(&said.stderr)
    );
}

#[test]
fn tlog_round_trips_through_pymavlink() {
    let py = python();
    let dir = tempfile::tempdir().expect("tempdir");
    let (mut s, _gcs, tlog) = recorded_sim(dir.path(), "run.tlog", 2, "20", "100");
    stops_after(&mut s, 100, Duration::from_secs(30));
    let v = read_tlog(py, &tlog);
    let text = v.to_string();
    let count = |t: &str| v["counts"][t].as_u64().unwrap_or(0);
    assert_eq!(count("BAD_DATA"), 0, "{text}");
    // 10 s simulated: 1 Hz heartbeats from 2 vehicles x 2 components, 10 Hz camera.
    assert!(count("HEARTBEAT") >= 40, "{text}");
    assert!(count("ENCAPSULATED_DATA") >= 2 * 2 * 100, "{text}");
    assert!(count("LOCAL_POSITION_NED") >= 2 * 4 * 10 - 2, "{text}");
    assert_eq!(v["systems"], serde_json::json!([1, 2]));
}

#[test]
fn mavproxy_connects_and_takes_off() {
    mavproxy_takes_off(None);
}

/// MAVProxy with `signing setup PASSPHRASE` against `reforest sim --signing-key` holding the
/// same passphrase: its signed commands fly the vehicle.
#[test]
fn mavproxy_with_signing_flies_a_signed_vehicle() {
    // One word: MAVProxy's `signing setup` takes the first word as the passphrase.
    mavproxy_takes_off(Some("reforest-swarm-passphrase"));
}

fn mavproxy_takes_off(passphrase: Option<&str>) {
    let py = python();
    let dir = tempfile::tempdir().expect("tempdir");
    let key = dir.path().join("key.txt");
    let mut extra = Vec::new();
    if let Some(p) = passphrase {
        std::fs::write(&key, format!("{p}\n")).expect("key file");
        extra = vec!["--signing-key", key.to_str().expect("utf-8")];
    }
    let (mut s, gcs, tlog) = recorded_sim_with(dir.path(), "sim.tlog", 1, "2", "460", &extra);
    let setup = passphrase.map(|p| format!("signing setup {p}"));
    let mut mp = mavproxy(py, &gcs, dir.path());
    // MAVProxy reads console commands from stdin. A slow start (a loaded CI machine) may
    // miss the first round before it has seen the vehicle, so the sequence goes three times;
    // repeats are harmless (the same mode, already armed, already flying).
    let round = [(1, "mode guided"), (1, "arm throttle"), (1, "takeoff 10")];
    let steps = setup
        .as_deref()
        .map(|cmd| (2, cmd))
        .into_iter()
        .chain([(3, "")])
        .chain(round)
        .chain(round)
        .chain(round)
        .chain([(8, "exit")]);
    let script = type_into(&mut mp, steps);
    let (_, mp_out) = wait(&mut mp, Duration::from_secs(40));
    let _ = script.join();
    let (_, _) = wait(&mut s.0, Duration::from_secs(30));
    for ack in [
        "DO_SET_MODE: ACCEPTED",
        "COMPONENT_ARM_DISARM: ACCEPTED",
        "NAV_TAKEOFF: ACCEPTED",
    ] {
        assert!(
            mp_out.contains(ack),
            "MAVProxy did not get {ack}:\n{mp_out}"
        );
    }
    assert!(!mp_out.contains("Traceback"), "{mp_out}");
    // The vehicle's own recording reads cleanly and shows it climbed to 10 m.
    assert_eq!(
        read_tlog(py, &tlog)["counts"]["BAD_DATA"]
            .as_u64()
            .unwrap_or(0),
        0
    );
    let probe = Command::new(py)
        .args(["-c", "import sys\nfrom pymavlink import mavutil\nl=mavutil.mavlink_connection(sys.argv[1])\nb=0\nwhile True:\n  m=l.recv_match(type='GLOBAL_POSITION_INT')\n  if m is None: break\n  b=max(b,m.relative_alt)\nprint(b)"])
        .arg(&tlog)
        .output()
        .expect("runs");
    let best_mm: f64 = String::from_utf8_lossy(&probe.stdout)
        .trim()
        .parse()
        .expect("a number");
    assert!(best_mm > 9000.0, "highest relative altitude {best_mm} mm");
}

#[test]
fn lockstep_sim_with_agent_processes_plants_seeds() {
    let agents = free_base(2);
    let radio = free_udp_port().to_string();
    let mut s = sim(&[
        "--drones",
        "2",
        "--lockstep",
        "--lockstep-timeout-ms",
        "2000",
        "--steps",
        "1500",
        "--gcs",
        "none",
        "--agent-port",
        &agents.to_string(),
        "--radio-port",
        &radio,
    ]);
    let mut kids: Vec<Sim> = (0..2u16)
        .map(|i| {
            let child = Command::new(env!("CARGO_BIN_EXE_reforest"))
                .args([
                    "agent",
                    "--model",
                    "scripted",
                    "--sysid",
                    &(i + 1).to_string(),
                ])
                .arg(format!("--connect=udpin:127.0.0.1:{}", agents + i))
                .arg(format!("--radio=127.0.0.1:{radio}"))
                .spawn_piped("agent starts");
            Sim(child)
        })
        .collect();
    let out = stops_after(&mut s, 1500, Duration::from_secs(90));
    let dropped: u64 = out
        .split("seeds dropped")
        .next()
        .and_then(|head| head.rsplit(' ').nth(1))
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(
        dropped >= 1,
        "the scripted agents planted nothing in 150 s: {out}"
    );
    kids.clear(); // Stops the agents.
}

#[test]
fn sitl_writes_a_complete_run_folder_and_the_scripted_swarm_plants() {
    // The issue's check: `reforest sitl --drones 3 --lockstep --steps 500` with the scripted
    // policy plants seeds.
    let dir = tempfile::tempdir().expect("tempdir");
    let m = sitl_metrics(
        dir.path(),
        &["--drones", "3", "--steps", "500", "--model", "scripted"],
    );
    for f in [
        "run.tlog",
        "metrics.json",
        "metrics.csv",
        "summary.txt",
        "flight_paths.png",
        "agent_1.log",
        "agent_2.log",
        "agent_3.log",
    ] {
        assert!(dir.path().join(f).exists(), "{f} missing");
    }
    assert_eq!(m["steps"], 500);
    assert_eq!(m["per_drone"].as_array().map(Vec::len), Some(3));
    // Every agent that ran has its peak memory: a number, within the agent's budget.
    let rss = m["agent_peak_rss_mb"]
        .as_array()
        .expect("agent_peak_rss_mb");
    assert_eq!(rss.len(), 3);
    assert!(
        rss.iter()
            .all(|r| r.as_f64().is_some_and(|mb| mb > 1.0 && mb < 60.0)),
        "agent_peak_rss_mb: {rss:?}"
    );
    let per_drone_drops: u64 = m["per_drone"]
        .as_array()
        .expect("array")
        .iter()
        .map(|d| d["drops"].as_u64().unwrap_or(0))
        .sum();
    assert_eq!(
        m["totals"]["drops"].as_u64(),
        Some(per_drone_drops),
        "totals add up"
    );
    assert!(
        per_drone_drops >= 1,
        "the scripted swarm planted nothing: {m}"
    );
    let csv = std::fs::read_to_string(dir.path().join("metrics.csv")).expect("csv");
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 5, "header, three drones, total:\n{csv}");
    assert!(lines[4].starts_with("total,"));
    let file = std::fs::File::open(dir.path().join("flight_paths.png")).expect("png");
    let info = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .expect("decodes");
    assert_eq!(info.info().width, 900);
    for i in 1..=3 {
        let log = std::fs::read_to_string(dir.path().join(format!("agent_{i}.log"))).expect("log");
        assert!(log.contains("vehicle link up"), "agent {i}: {log}");
    }
}

/// `sitl --autopilot px4`: the same agents fly PX4 vehicles end to end (OFFBOARD, arm, a
/// climb in OFFBOARD) with the bundled policy, and plant; the run says which autopilot flew.
#[test]
fn sitl_flies_the_px4_personality_end_to_end() {
    let dir = tempfile::tempdir().expect("tempdir");
    let m = sitl_metrics(
        dir.path(),
        &["--autopilot", "px4", "--drones", "3", "--steps", "600"],
    );
    assert_eq!(m["autopilot"], "px4");
    let drops = m["totals"]["drops"].as_u64().unwrap_or(0);
    assert!(drops >= 1, "the PX4 swarm planted nothing: {m}");
    assert!(
        m["totals"]["distance_flown_m"].as_f64().unwrap_or(0.0) > 300.0,
        "the PX4 swarm hardly flew: {m}"
    );
    for i in 1..=3 {
        let log = std::fs::read_to_string(dir.path().join(format!("agent_{i}.log"))).expect("log");
        assert!(log.contains("vehicle link up"), "agent {i}: {log}");
    }
}

/// Runs `reforest sitl` (lockstep, one agent process per drone) and returns metrics.json.
/// One at a time: the ports are probed free before the run binds them, and another run's
/// sockets (its simulator binds ephemeral ports) could take them in between.
fn sitl_metrics(dir: &Path, args: &[&str]) -> serde_json::Value {
    static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let agents = free_base(10).to_string();
    let radio = free_udp_port().to_string();
    let mut run = Command::new(env!("CARGO_BIN_EXE_reforest"))
        .args(["sitl", "--lockstep", "--json", "--agent-port", &agents])
        .args(["--radio-port", &radio])
        .args(args)
        .arg("--out")
        .arg(dir)
        .spawn_piped("sitl starts");
    succeeds_within(&mut run, Duration::from_secs(180), "sitl");
    serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).expect("read"))
        .expect("json")
}

/// Flies `policy` on seed 7 in-process and as lockstep SITL and asserts identical per-drone
/// metrics and radio deliveries; returns (drops, radio messages delivered). `sampled` flies
/// the model's sampled actions (`--stochastic`), drawn from the seed.
fn one_path(policy: &str, steps: u64, drones: usize, per_drone: bool, sampled: bool) -> (u64, u64) {
    let dir = tempfile::tempdir().expect("tempdir");
    let (drones_s, steps_s) = (drones.to_string(), steps.to_string());
    let mut args = vec![
        "--drones", &drones_s, "--steps", &steps_s, "--seed", "7", "--model", policy,
    ];
    if sampled {
        args.push("--stochastic");
    }
    let m = sitl_metrics(dir.path(), &args);
    let actions = if sampled {
        reforest_agent::onnx_policy::Actions::Sampled { seed: 7 }
    } else {
        reforest_agent::onnx_policy::Actions::Deterministic
    };
    let mut cfg = reforest_sim::ScenarioConfig::default();
    cfg.world.seed = 7;
    cfg.drones.count = drones;
    let load = || {
        reforest_agent::policy::from_spec(
            policy,
            reforest_agent::onnx_policy::Backend::Tract,
            actions,
            7,
        )
        .expect("policy loads")
    };
    let mut swarm = if per_drone {
        reforest::inprocess::Swarm::per_drone(cfg, (0..drones).map(|_| load()).collect())
    } else {
        reforest::inprocess::Swarm::new(cfg, load())
    }
    .expect("valid");
    swarm.run(steps);
    let sitl = m["per_drone"].as_array().expect("per_drone");
    assert_eq!(sitl.len(), drones);
    let mut drops = 0;
    for (i, (c, s)) in swarm.env().counters().iter().zip(sitl).enumerate() {
        let mut expected = serde_json::to_value(c).expect("counters serialise");
        let expected = expected.as_object_mut().expect("object");
        expected.remove("drop_tree_distances_m");
        for (k, v) in expected.iter() {
            assert_eq!(
                &s[k], v,
                "{policy}, drone {i}: {k} in-process {v} vs SITL {}",
                s[k]
            );
        }
        drops += c.drops;
    }
    let delivered = swarm.env().radio_stats().0;
    assert_eq!(
        m["radio_relayed"].as_u64(),
        Some(delivered),
        "{policy}: the same radio messages reached the agents"
    );
    (drops, delivered)
}

/// One path: the same seed flown in-process (agent and vehicle cores over an in-memory link)
/// and as lockstep SITL (separate agent processes over UDP, the radio through the simulator's
/// medium) gives the same per-drone metrics, bit for bit: here with the scripted baseline,
/// batched over the drones in-process.
#[test]
fn in_process_and_lockstep_sitl_agree_bit_for_bit() {
    let (drops, delivered) = one_path("scripted", 2000, 4, false, false);
    // The comparison is only worth something if the swarm did things.
    assert!(drops >= 4, "the swarm planted {drops} seeds");
    assert!(
        delivered >= 1,
        "and shared locations: {delivered} radio messages"
    );
}

/// The same with an ONNX policy whose observation includes the radio inbox (the reference
/// model, random weights): one policy per drone in-process, like one process per drone.
#[test]
fn an_onnx_policy_flies_the_same_in_process_and_in_sitl() {
    let dir = tempfile::tempdir().expect("tempdir");
    let model = dir.path().join("reference.onnx");
    std::fs::write(
        &model,
        reforest_agent::mlagents::build_model(&reforest_agent::mlagents::ModelSpec::default()),
    )
    .expect("write model");
    let (drops, _) = one_path(model.to_str().expect("utf-8 path"), 600, 3, true, false);
    assert!(drops >= 1, "the policy flew and dropped: {drops}");
}

/// Sampled actions draw from the scenario seed, one stream per drone: an ML-Agents export
/// (its own exporter's file, Multinomial and all) flown with `--stochastic` as agent
/// processes draws exactly what one policy per drone draws in-process.
#[test]
fn a_sampled_ml_agents_export_draws_the_same_in_process_and_in_sitl() {
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("agent/tests/fixtures/mlagents/match3_hybrid.onnx");
    let (drops, _) = one_path(model.to_str().expect("utf-8 path"), 600, 3, true, true);
    assert!(drops >= 1, "the policy flew and dropped: {drops}");
}

#[test]
fn signed_commands_work_and_unsigned_wrong_and_replayed_ones_do_nothing() {
    let py = python();
    let dir = tempfile::tempdir().expect("tempdir");
    let key = dir.path().join("key.txt");
    std::fs::write(&key, "correct horse battery staple\n").expect("key file");
    let (mut s, gcs, _tlog) = recorded_sim_with(
        dir.path(),
        "sim.tlog",
        1,
        "2",
        "2000",
        &["--signing-key", key.to_str().expect("utf-8")],
    );
    let mut client = Command::new(py)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/python/signing_client.py"
        ))
        .arg(format!("--connect=udpin:{gcs}"))
        .args(["--passphrase", "correct horse battery staple"])
        .spawn_piped("signing client starts");
    let out = succeeds_within(&mut client, Duration::from_secs(90), "signing_client.py");
    for line in [
        "ok: the vehicle's frames are signed",
        "ok: signed PARAM_SET takes effect",
        "ok: unsigned PARAM_SET has no effect",
        "ok: a wrongly signed PARAM_SET has no effect",
        "ok: a replayed PARAM_SET has no effect",
    ] {
        assert!(out.contains(line), "{out}");
    }
    let _ = s.0.kill();
}

#[test]
fn a_signed_sitl_swarm_flies() {
    let dir = tempfile::tempdir().expect("tempdir");
    let key = dir.path().join("key.hex");
    std::fs::write(&key, format!("{}\n", "a5".repeat(32))).expect("key file");
    let run = dir.path().join("run");
    std::fs::create_dir(&run).expect("run dir");
    let m = sitl_metrics(
        &run,
        &[
            "--drones",
            "2",
            "--steps",
            "400",
            "--model",
            "scripted",
            "--signing-key",
            key.to_str().expect("utf-8"),
        ],
    );
    for d in m["per_drone"].as_array().expect("per drone") {
        assert!(
            d["distance_flown_m"].as_f64().unwrap_or(0.0) > 20.0,
            "every signed agent flew its drone: {m}"
        );
    }
}
