//! The live view (`--view`) in a real browser: `reforest sim --drones 3 --view` flown by three
//! `reforest agent`s, watched by headless Chromium (Debian's `chromium`, found on the PATH or
//! installed with apt-get where the test may; skipped with a message only where it cannot be
//! had) driven over the DevTools protocol. Checked from screenshots and the page's state: the
//! map draws, the drones move between two screenshots, every layer toggle changes what is
//! drawn, the time-scale slider changes the simulation's speed, pause holds it, the page says
//! when the run ends and picks up a new one on the same address, and a taken address is named
//! before anything starts. `reforest view RUN_DIR` replays a finished `reforest sitl` run with
//! play, pause, seek and speed, its drops as the run counted them. Loopback only; every wait
//! is bounded.

mod common;

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use base64::Engine;
use common::{fails, free_base, free_udp_port, reforest};
use serde_json::{Value, json};

/// A child process killed on drop.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn on_path(name: &str) -> Option<PathBuf> {
    std::env::var_os("PATH")?
        .to_str()?
        .split(':')
        .map(|d| Path::new(d).join(name))
        .find(|p| p.is_file())
}

/// Chromium: on the PATH, or Debian's package installed where this runs as root with apt.
fn chromium() -> Option<PathBuf> {
    const NAMES: [&str; 4] = [
        "chromium",
        "chromium-browser",
        "google-chrome",
        "google-chrome-stable",
    ];
    let find = || NAMES.iter().find_map(|n| on_path(n));
    if let Some(p) = find() {
        return Some(p);
    }
    let root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| o.stdout.starts_with(b"0\n"));
    if root && on_path("apt-get").is_some() && on_path("timeout").is_some() {
        // Bounded: at most ten minutes an apt-get (coreutils' `timeout`).
        let apt = |args: &[&str]| {
            Command::new("timeout")
                .args(["600", "apt-get"])
                .args(args)
                .env("DEBIAN_FRONTEND", "noninteractive")
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .is_ok_and(|s| s.success())
        };
        let install = ["install", "-y", "--no-install-recommends", "chromium"];
        if !apt(&install) {
            let _ = apt(&["update"]) && apt(&install);
        }
    }
    find()
}

/// Headless Chromium with one page, driven over the DevTools protocol.
struct Browser {
    _proc: Proc,
    _profile: tempfile::TempDir,
    ws: tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<TcpStream>>,
    next_id: u64,
}

/// A screenshot, RGB.
struct Shot {
    width: usize,
    height: usize,
    rgb: Vec<u8>,
}

/// The side panel is 300 CSS px wide (`index.html`): the map is everything left of it.
const PANEL_PX: usize = 300;

impl Shot {
    /// Pixels of the map area that differ by more than a little between two shots.
    fn diff(&self, other: &Shot) -> usize {
        let map_w = self.width - PANEL_PX;
        (0..self.height)
            .flat_map(|y| (0..map_w).map(move |x| (y * self.width + x) * 3))
            .filter(|&i| (0..3).any(|c| self.rgb[i + c].abs_diff(other.rgb[i + c]) > 24))
            .count()
    }

    /// The share of map pixels that are not the canvas background, and how many distinct
    /// colours (quantised to 4 bits a channel) the map area holds.
    fn drawn(&self) -> (f64, usize) {
        let map_w = self.width - PANEL_PX;
        let mut colours = std::collections::HashSet::new();
        let mut painted = 0usize;
        for y in 0..self.height {
            for x in 0..map_w {
                let i = (y * self.width + x) * 3;
                let p = [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]];
                if p != [0xb9, 0xb3, 0xa3] {
                    painted += 1;
                }
                colours.insert([p[0] >> 4, p[1] >> 4, p[2] >> 4]);
            }
        }
        (painted as f64 / (map_w * self.height) as f64, colours.len())
    }
}

/// An HTTP/1.1 GET on loopback, the body (read to its Content-Length: Chromium keeps the
/// connection open).
fn http_get(port: u16, path: &str) -> Option<String> {
    let mut s = TcpStream::connect(("127.0.0.1", port)).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    write!(s, "GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n").ok()?;
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        let n = s.read(&mut buf).ok()?;
        if n == 0 {
            return None;
        }
        got.extend_from_slice(&buf[..n]);
        let text = String::from_utf8_lossy(&got);
        let Some((head, body)) = text.split_once("\r\n\r\n") else {
            continue;
        };
        let length: usize = head.lines().find_map(|l| {
            let (k, v) = l.split_once(':')?;
            k.eq_ignore_ascii_case("content-length")
                .then(|| v.trim().parse().ok())?
        })?;
        if body.len() >= length {
            return Some(body[..length].to_string());
        }
    }
}

impl Browser {
    fn start(exe: &Path) -> Browser {
        let profile = tempfile::tempdir().expect("profile dir");
        let child = Command::new(exe)
            .args([
                "--headless=new",
                "--no-sandbox",
                "--disable-gpu",
                "--hide-scrollbars",
                "--no-first-run",
                "--remote-debugging-address=127.0.0.1",
                "--remote-debugging-port=0",
                "--window-size=1280,800",
            ])
            .arg(format!("--user-data-dir={}", profile.path().display()))
            .arg("about:blank")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromium starts");
        let proc = Proc(child);
        // Chromium writes the port it chose into the profile.
        let port_file = profile.path().join("DevToolsActivePort");
        let end = Instant::now() + Duration::from_secs(30);
        let port: u16 = loop {
            if let Some(p) = std::fs::read_to_string(&port_file)
                .ok()
                .and_then(|t| t.lines().next().and_then(|l| l.trim().parse().ok()))
            {
                break p;
            }
            assert!(Instant::now() < end, "chromium wrote no DevToolsActivePort");
            std::thread::sleep(Duration::from_millis(100));
        };
        let url = loop {
            let page = http_get(port, "/json/list")
                .and_then(|b| serde_json::from_str::<Value>(&b).ok())
                .and_then(|l| {
                    l.as_array()?
                        .iter()
                        .find(|t| t["type"] == "page")
                        .and_then(|t| t["webSocketDebuggerUrl"].as_str().map(String::from))
                });
            if let Some(u) = page {
                break u;
            }
            assert!(Instant::now() < end, "chromium lists no page");
            std::thread::sleep(Duration::from_millis(100));
        };
        let (ws, _) = tungstenite::connect(url.as_str()).expect("DevTools socket");
        if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_ref() {
            s.set_read_timeout(Some(Duration::from_secs(30)))
                .expect("timeout");
        }
        Browser {
            _proc: proc,
            _profile: profile,
            ws,
            next_id: 1,
        }
    }

    /// Opens the page served on loopback `port` once it answers (the server may still be
    /// drawing its layers), and waits up to a minute for `ready` to hold in it.
    fn open(&mut self, port: u16, ready: &str) {
        let end = Instant::now() + Duration::from_secs(60);
        while http_get(port, "/static.json").is_none() {
            assert!(Instant::now() < end, "nothing answers on port {port}");
            std::thread::sleep(Duration::from_millis(200));
        }
        self.call(
            "Page.navigate",
            json!({"url": format!("http://127.0.0.1:{port}/")}),
        );
        self.wait_for(
            &format!("typeof view === 'object' && {ready}"),
            Duration::from_secs(60),
        );
    }

    /// A DevTools command's result (events on the way are skipped).
    fn call(&mut self, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        let msg = json!({"id": id, "method": method, "params": params}).to_string();
        self.ws.send(msg.into()).expect("send to chromium");
        loop {
            let m = self.ws.read().expect("chromium answers");
            let Ok(text) = m.to_text() else { continue };
            let v: Value = serde_json::from_str(text).expect("json from chromium");
            if v["id"] == id {
                assert!(v.get("error").is_none(), "{method}: {v}");
                return v["result"].clone();
            }
        }
    }

    /// A JavaScript expression's value in the page.
    fn eval(&mut self, expr: &str) -> Value {
        let r = self.call(
            "Runtime.evaluate",
            json!({"expression": expr, "returnByValue": true, "awaitPromise": true}),
        );
        assert!(r.get("exceptionDetails").is_none(), "{expr}: {r}");
        r["result"]["value"].clone()
    }

    /// Waits up to `limit` for `expr` to be true in the page.
    fn wait_for(&mut self, expr: &str, limit: Duration) {
        let end = Instant::now() + limit;
        while Instant::now() < end {
            if self.eval(expr) == json!(true) {
                return;
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        panic!("not within {limit:?}: {expr}; page state: {}", self.state());
    }

    fn state(&mut self) -> Value {
        self.eval("JSON.stringify({frames: view.frames, step: view.frame && view.frame.step, drops: view.drops.length, edges: view.frame && view.frame.edges.length, control: view.control, banner: document.getElementById('banner').textContent, ended: view.ended, connected: view.connected})")
    }

    /// The page as PNG bytes, after two animation frames (so what was just changed is on the
    /// canvas).
    fn png(&mut self) -> Vec<u8> {
        self.eval("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))");
        let r = self.call("Page.captureScreenshot", json!({"format": "png"}));
        base64::engine::general_purpose::STANDARD
            .decode(r["data"].as_str().expect("png data"))
            .expect("base64")
    }

    /// Writes a JPEG screenshot to `path` (to look at; the README's picture comes from here).
    fn save_screenshot(&mut self, path: &Path) {
        let r = self.call(
            "Page.captureScreenshot",
            json!({"format": "jpeg", "quality": 85}),
        );
        let jpeg = base64::engine::general_purpose::STANDARD
            .decode(r["data"].as_str().expect("jpeg data"))
            .expect("base64");
        std::fs::write(path, jpeg).expect("screenshot written");
    }

    fn screenshot(&mut self) -> Shot {
        let bytes = self.png();
        let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
            .read_info()
            .expect("png");
        let mut buf = vec![0; reader.output_buffer_size().expect("size")];
        let info = reader.next_frame(&mut buf).expect("png frame");
        let channels = info.color_type.samples();
        let rgb = buf[..info.buffer_size()]
            .chunks(channels)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect();
        Shot {
            width: info.width as usize,
            height: info.height as usize,
            rgb,
        }
    }

    /// The simulated seconds per wall second over `span`, as the page sees them.
    fn sim_rate(&mut self, span: Duration) -> f64 {
        let t0 = self.eval("view.frame.t").as_f64().expect("t");
        let w0 = Instant::now();
        std::thread::sleep(span);
        let t1 = self.eval("view.frame.t").as_f64().expect("t");
        (t1 - t0) / w0.elapsed().as_secs_f64()
    }

    /// Sets the slider to `x`, waits for the simulator to take it, and measures the simulated
    /// seconds per wall second over 3 s.
    fn rate_at_speed(&mut self, x: f64) -> f64 {
        self.set_speed(x);
        self.wait_for(
            &format!("Math.abs(view.control.speedup / {x} - 1) < 0.1"),
            Duration::from_secs(5),
        );
        std::thread::sleep(Duration::from_millis(500));
        self.sim_rate(Duration::from_secs(3))
    }

    fn set_speed(&mut self, x: f64) {
        // The slider is logarithmic: x0.25 at 0, x100 at 100 (view.js).
        let v = (100.0 * (x / 0.25).ln() / 400f64.ln()).round();
        self.eval(&format!(
            "(() => {{ const s = document.getElementById('speed'); s.value = {v}; s.dispatchEvent(new Event('input')); }})()"
        ));
    }
}

fn free_tcp_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// `reforest sim --drones 3 --view 127.0.0.1:VIEW` on free ports, its output in `log`.
fn sim_with_view(view: u16, agents: u16, radio: u16, log: &Path) -> Proc {
    let log = std::fs::File::create(log).expect("log");
    let child = reforest()
        .args(["sim", "--drones", "3", "--speedup", "1", "--tcp-port", "0"])
        .args(["--gcs", "none"])
        .arg(format!("--agent-port={agents}"))
        .arg(format!("--radio-port={radio}"))
        .arg(format!("--view=127.0.0.1:{view}"))
        .stdout(log.try_clone().expect("log"))
        .stderr(log)
        .spawn()
        .expect("reforest sim starts");
    Proc(child)
}

#[test]
fn the_live_view_draws_moves_toggles_and_sets_the_pace_in_a_real_browser() {
    let Some(chrome) = chromium() else {
        eprintln!(
            "SKIPPED: no Chromium here (looked for chromium, chromium-browser, google-chrome on \
             the PATH; `apt-get install chromium` needs root and Debian's mirror)"
        );
        return;
    };
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("view");
    std::fs::create_dir_all(&dir).expect("dir");
    let (view, agents, radio) = (free_tcp_port(), free_base(3), free_udp_port());
    let mut sim = sim_with_view(view, agents, radio, &dir.join("sim.log"));
    let _pilots: Vec<Proc> = (0..3u16)
        .map(|i| {
            let child = reforest()
                .args(["agent", "--model", "scripted"])
                .arg(format!("--connect=udpin:127.0.0.1:{}", agents + i))
                .arg(format!("--sysid={}", i + 1))
                .arg(format!("--radio=sim:127.0.0.1:{radio}"))
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("reforest agent starts");
            Proc(child)
        })
        .collect();

    let mut b = Browser::start(&chrome);
    b.open(view, "view.frames > 2 && view.layersLoaded === 3");

    // The map draws: terrain and forest fill the map area in many colours.
    let first = b.screenshot();
    let (painted, colours) = first.drawn();
    assert!(
        painted > 0.4 && colours > 100,
        "map area: {painted:.2} painted, {colours} colours"
    );

    // The drones move, on the page's data and between two screenshots.
    b.wait_for(
        "view.frame.drones.some(d => d.speed > 2)",
        Duration::from_secs(90),
    );
    let where_ = "JSON.stringify(view.frame.drones.map(d => [d.x, d.y, d.z]))";
    let p0: Vec<[f64; 3]> = serde_json::from_str(b.eval(where_).as_str().expect("s")).expect("p");
    let a = b.screenshot();
    std::thread::sleep(Duration::from_secs(3));
    let p1: Vec<[f64; 3]> = serde_json::from_str(b.eval(where_).as_str().expect("s")).expect("p");
    let c = b.screenshot();
    let moved = p0
        .iter()
        .zip(&p1)
        .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]).hypot(p[2] - q[2]))
        .fold(0.0, f64::max);
    assert!(
        moved > 5.0,
        "the drones moved at most {moved:.1} m in 3 s: {p0:?} then {p1:?}; {}",
        b.state()
    );
    assert!(
        a.diff(&c) > 100,
        "two screenshots 3 s apart differ in {} px",
        a.diff(&c)
    );
    b.save_screenshot(&dir.join("moving.jpg"));

    // The time-scale slider sets the simulation's speed.
    let slow = b.rate_at_speed(1.0);
    let fast = b.rate_at_speed(8.0);
    assert!(
        fast > 3.0 * slow && slow > 0.3,
        "simulated s per wall s: x1 {slow:.2}, x8 {fast:.2}"
    );

    // Wait for a drop and a radio link, then pause: every toggle changes the still picture.
    b.wait_for(
        "view.drops.length > 0 && view.frame.edges.length > 0",
        Duration::from_secs(120),
    );
    b.eval("document.getElementById('pause').click()");
    b.wait_for("view.control.paused === true", Duration::from_secs(5));
    let step = b.eval("view.frame.step");
    std::thread::sleep(Duration::from_secs(1));
    assert_eq!(b.eval("view.frame.step"), step, "paused, the clock held");
    for toggle in [
        "t-value", "t-height", "t-comms", "t-tags", "t-trails", "t-drops",
    ] {
        let before = b.screenshot();
        let click = format!("document.getElementById('{toggle}').click()");
        b.eval(&click);
        let toggled = b.screenshot();
        b.eval(&click);
        let back = b.screenshot();
        let (changed, noise) = (before.diff(&toggled), before.diff(&back));
        assert!(
            changed > 2 * noise + 50,
            "{toggle}: {changed} px changed by the toggle, {noise} px between two same states"
        );
    }
    b.save_screenshot(&dir.join("paused.jpg"));
    b.eval("document.getElementById('pause').click()");
    b.wait_for("view.control.paused === false", Duration::from_secs(5));

    // The end of the run is announced; a new run on the same address is picked up.
    let pid = sim.0.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-INT", &pid])
            .status()
            .is_ok_and(|s| s.success())
    );
    b.wait_for(
        "document.getElementById('banner').textContent.includes('ended')",
        Duration::from_secs(15),
    );
    let _ = sim.0.wait();
    let (agents2, radio2) = (free_base(3), free_udp_port());
    let _again = sim_with_view(view, agents2, radio2, &dir.join("sim2.log"));
    b.wait_for(
        "view.connected && !view.ended && document.getElementById('banner').style.display === 'none' && view.frame.step < 200",
        Duration::from_secs(30),
    );

    // A taken address is named, and nothing else starts.
    let out = dir.join("sitl");
    for cmd in ["sim", "sitl"] {
        let mut c = reforest();
        c.args([cmd, "--drones", "1"])
            .arg(format!("--view=127.0.0.1:{view}"));
        if cmd == "sitl" {
            c.arg("--out").arg(&out);
        }
        let err = fails(&mut c);
        assert!(
            err.contains(&format!("--view 127.0.0.1:{view}")) && err.contains("in use"),
            "{cmd}: {err}"
        );
    }
}

/// A measurement, not a check (run by hand): the page's frames per second and the bytes per
/// second on its WebSocket, watching a view that is already running at `REFOREST_VIEW_URL`
/// (for example `reforest sitl --drones 100 --model scripted --view 127.0.0.1:8095`), over
/// `REFOREST_VIEW_SECONDS` (20). `cargo test --test view -- --ignored --nocapture`.
#[test]
#[ignore = "a measurement against a running view: set REFOREST_VIEW_URL"]
fn measure_a_running_view() {
    let Ok(url) = std::env::var("REFOREST_VIEW_URL") else {
        eprintln!("REFOREST_VIEW_URL is not set: nothing to measure");
        return;
    };
    let secs: u64 = std::env::var("REFOREST_VIEW_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    let chrome = chromium().expect("chromium");
    let mut b = Browser::start(&chrome);
    b.call("Page.navigate", json!({"url": url}));
    b.wait_for(
        "typeof view === 'object' && view.frames > 2",
        Duration::from_secs(60),
    );
    b.eval("view.totalDraws = 0; view.totalBytes = 0; true");
    let (f0, t0) = (b.eval("view.frames"), Instant::now());
    let mut fps = Vec::new();
    let mut kbs = Vec::new();
    for _ in 0..secs {
        std::thread::sleep(Duration::from_secs(1));
        fps.push(b.eval("view.fps").as_f64().unwrap_or(0.0));
        kbs.push(b.eval("view.bytesPerS").as_f64().unwrap_or(0.0) / 1024.0);
    }
    let frames = b.eval("view.frames").as_f64().unwrap_or(0.0) - f0.as_f64().unwrap_or(0.0);
    fps.sort_by(f64::total_cmp);
    kbs.sort_by(f64::total_cmp);
    let drones = b.eval("view.frame.drones.length");
    println!(
        "{drones} drones: page {:.0} fps median (min {:.0}), {:.1} frames/s received, {:.1} kB/s median on the socket",
        fps[fps.len() / 2],
        fps[0],
        frames / t0.elapsed().as_secs_f64(),
        kbs[kbs.len() / 2]
    );
}

#[test]
fn reforest_view_shows_a_world_and_its_seed_box_and_difficulty_slider_make_another() {
    let Some(chrome) = chromium() else {
        eprintln!("SKIPPED: no Chromium here (see the test above)");
        return;
    };
    let (_view, port) = reforest_view(&["--seed", "3", "--difficulty", "2"]);
    let mut b = Browser::start(&chrome);
    // The server may still be drawing the layers: load the page once it answers.
    b.open(
        port,
        "view.static && view.layersLoaded === 3 && !document.getElementById('world').hidden",
    );
    let gentle = b.screenshot();
    let (painted, _) = gentle.drawn();
    assert!(painted > 0.4, "map area {painted:.2} painted");

    // The difficulty slider makes the world again, harder.
    b.eval("(() => { const d = document.getElementById('difficulty'); d.value = 9; d.dispatchEvent(new Event('input')); })()");
    b.wait_for(
        "view.static.difficulty === 9 && view.layersLoaded === 3",
        Duration::from_secs(60),
    );
    let steep = b.screenshot();
    let map_px = (steep.width - PANEL_PX) * steep.height;
    assert!(
        gentle.diff(&steep) > map_px / 5,
        "difficulty 2 -> 9 changed {} of {map_px} px",
        gentle.diff(&steep)
    );
    // The seed box makes another world.
    b.eval("(() => { const s = document.getElementById('seed'); s.value = 4; s.dispatchEvent(new Event('change')); })()");
    b.wait_for(
        "view.static.seed === 4 && view.layersLoaded === 3",
        Duration::from_secs(60),
    );
    let other = b.screenshot();
    assert!(
        steep.diff(&other) > map_px / 5,
        "seed 3 -> 4 changed {} of {map_px} px",
        steep.diff(&other)
    );
    // Bad input is refused and the world stays.
    let status = b.eval("fetch('/world', {method: 'POST', headers: {'content-type': 'application/json'}, body: JSON.stringify({seed: 1, difficulty: 11})}).then(r => r.status)");
    assert_eq!(status, json!(400));
    assert_eq!(b.eval("view.static.seed"), json!(4));
}

/// `reforest view ARGS` on a free loopback port.
fn reforest_view(args: &[impl AsRef<std::ffi::OsStr>]) -> (Proc, u16) {
    let port = free_tcp_port();
    let child = reforest()
        .arg("view")
        .args(args)
        .arg(format!("--addr=127.0.0.1:{port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("reforest view starts");
    (Proc(child), port)
}

/// A finished `reforest sitl` run (3 drones, scripted pilots, lockstep) and its run folder.
fn recorded_run(dir: &Path, steps: u32) -> Value {
    let out = common::output(
        reforest()
            .args(["sitl", "--drones", "3", "--model", "scripted", "--lockstep"])
            .args(["--steps", &steps.to_string(), "--gcs", "none"])
            .arg(format!("--agent-port={}", free_base(3)))
            .arg(format!("--radio-port={}", free_udp_port()))
            .arg("--out")
            .arg(dir),
    );
    assert!(
        out.status.success(),
        "sitl: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.join("metrics.json")).expect("metrics.json");
    serde_json::from_str(&text).expect("metrics JSON")
}

#[test]
fn reforest_view_replays_a_run_folder_with_play_pause_seek_and_speed() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("view-replay");
    let _ = std::fs::remove_dir_all(&dir);
    let run = dir.join("run");
    let metrics = recorded_run(&run, 1500);

    // A folder without its tlog (or metrics) says what is missing, and serves nothing.
    let bare = dir.join("bare");
    std::fs::create_dir_all(&bare).expect("dir");
    std::fs::copy(run.join("metrics.json"), bare.join("metrics.json")).expect("copy");
    let err = fails(reforest().arg("view").arg(&bare));
    assert!(err.contains("no run.tlog"), "{err}");
    std::fs::remove_file(bare.join("metrics.json")).expect("rm");
    let err = fails(reforest().arg("view").arg(&bare));
    assert!(err.contains("no run.tlog and no metrics.json"), "{err}");

    let Some(chrome) = chromium() else {
        eprintln!("SKIPPED: no Chromium here (see the first test)");
        return;
    };
    let (_view, port) = reforest_view(&[run.as_os_str()]);
    let mut b = Browser::start(&chrome);
    b.open(
        port,
        "view.replay && view.frames > 2 && view.layersLoaded === 3",
    );
    assert_eq!(b.eval("view.replay.last_step"), metrics["steps"]);
    let title = b.eval("document.getElementById('title').textContent");
    assert!(
        title.as_str().is_some_and(|t| t.contains("replay of run")),
        "{title}"
    );
    assert_eq!(
        b.eval("document.getElementById('seekbox').hidden"),
        json!(false)
    );

    // It plays: the drones move between two screenshots, at the speed the slider says.
    b.set_speed(2.0);
    b.wait_for(
        "view.frame.drones.some(d => d.speed > 2)",
        Duration::from_secs(60),
    );
    let a = b.screenshot();
    std::thread::sleep(Duration::from_secs(2));
    let c = b.screenshot();
    assert!(
        a.diff(&c) > 100,
        "two screenshots 2 s apart differ in {} px",
        a.diff(&c)
    );
    let slow = b.rate_at_speed(2.0);
    let fast = b.rate_at_speed(8.0);
    assert!(
        fast > 3.0 * slow && slow > 1.0,
        "replayed s per wall s: x2 {slow:.2}, x8 {fast:.2}"
    );

    // Pause holds the playhead.
    b.eval("document.getElementById('pause').click()");
    b.wait_for("view.control.paused === true", Duration::from_secs(5));
    std::thread::sleep(Duration::from_millis(300));
    let step = b.eval("view.frame.step");
    std::thread::sleep(Duration::from_secs(1));
    assert_eq!(b.eval("view.frame.step"), step, "paused, the playhead held");
    assert_eq!(
        b.eval("document.getElementById('pause').textContent"),
        json!("Play")
    );

    // Seek near the end (the slider), play: it stops at the last step and says so.
    let last = metrics["steps"].as_u64().expect("steps");
    b.eval(&format!(
        "(() => {{ const s = document.getElementById('seek'); s.value = {}; s.dispatchEvent(new Event('change')); }})()",
        last - 20
    ));
    b.wait_for(
        &format!("view.frame.step >= {}", last - 20),
        Duration::from_secs(10),
    );
    b.eval("document.getElementById('pause').click()");
    b.wait_for(
        &format!("view.frame.step === {last} && view.control.paused && document.getElementById('banner').textContent.includes('end')"),
        Duration::from_secs(20),
    );
    // What the tlog says of the drops is what the run counted and paid.
    let t = &metrics["totals"];
    assert_eq!(
        b.eval("view.frame.totals.drops"),
        t["drops"],
        "{}",
        b.state()
    );
    assert_eq!(b.eval("view.drops.length"), t["drops"]);
    let paid = t["drop_proximity_reward"].as_f64().expect("proximity")
        + t["distance_bonus_reward"].as_f64().expect("bonus");
    let replayed = b.eval("view.frame.totals.reward").as_f64().expect("reward");
    assert!(
        (replayed - paid).abs() < 0.05 * paid.max(1.0),
        "the drops paid {paid:.3} in the run, {replayed:.3} replayed"
    );
    assert_eq!(
        b.eval("view.frame.totals.recharges"),
        t["recharges"],
        "station services"
    );
    b.save_screenshot(&dir.join("replay-end.jpg"));
    // The drops toggle changes the picture of the end.
    let before = b.screenshot();
    b.eval("document.getElementById('t-drops').click()");
    let toggled = b.screenshot();
    b.eval("document.getElementById('t-drops').click()");
    assert!(
        before.diff(&toggled) > 50,
        "drops toggle: {} px",
        before.diff(&toggled)
    );

    // Seeking back starts the trails again; Play at the end plays from the start.
    b.eval("document.getElementById('pause').click()");
    b.wait_for(
        "view.control.paused === false && view.frame.step < 200 && view.trails.every(t => t.length < 400)",
        Duration::from_secs(10),
    );
    let bad = b.eval(&format!("fetch('/control', {{method: 'POST', headers: {{'content-type': 'application/json'}}, body: JSON.stringify({{seek: {}}})}}).then(r => r.status)", last + 1));
    assert_eq!(bad, json!(400));
}
