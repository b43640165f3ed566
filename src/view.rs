//! `--view [ADDR]` on `reforest sim` and `reforest sitl`: a live web page of the running world,
//! served by the binary itself (the page and its script are compiled in; no CDN, no build
//! step).
//!
//! | path | what |
//! |---|---|
//! | `/` | the page (`view/index.html`, `view/view.js`) |
//! | `/static.json` | the world's static description ([`ViewStatic`]), sent once |
//! | `/layer/terrain.png`, `/layer/value.png`, `/layer/height.png` | the map layers, bare |
//! | `/ws` | a WebSocket: `hello` (static + controls), then a `frame` at most every 100 ms, `end` when the run ends |
//! | `/control` | POST JSON `{"speedup": 4}`, `{"paused": true}` or, replaying, `{"seek": 1200}`: the time scale, pause and playhead |
//! | `/world` | POST JSON `{"seed": 3, "difficulty": 7}`: a new world (`reforest view` only) |
//!
//! `reforest view --seed S --difficulty D` serves the page for a generated world alone, with a
//! seed box and a difficulty slider that generate it again, as the paper's app does.
//! `reforest view RUN_DIR` plays a finished `reforest sitl` run back from its run folder
//! ([`replay`]): `/control` also takes `{"seek": STEP}` there.
//!
//! The simulation publishes its latest frame into a `watch` channel (at most 10 Hz of wall
//! time) and never waits on a viewer: each WebSocket task sends the newest frame when its
//! socket is ready, so a slow or stalled browser misses frames and the clock is untouched.
//! axum (the tokio project's HTTP server, on hyper) is used because it already sits on the
//! runtime the simulator runs on, serves WebSockets with its `ws` feature and is well kept.

use std::net::SocketAddr;
use std::sync::Arc;

use anyhow::{Context, Result};
use axum::Router;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path, State};
use axum::http::{StatusCode, header};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use reforest_sim::render;
use reforest_sim::server::{ViewControl, ViewTap};
use reforest_sim::view::{ViewFrame, ViewStatic};
use reforest_sim::world::env::Env;
use serde::Deserialize;
use tokio::net::TcpListener;
use tokio::sync::watch;

mod replay;

const INDEX: &str = include_str!("view/index.html");
const SCRIPT: &str = include_str!("view/view.js");

/// How long a run with a view waits after its last step, so the page hears that it ended.
pub const END_GRACE: std::time::Duration = std::time::Duration::from_millis(500);

/// Side of the map layers, pixels.
const LAYER_PX: usize = 800;

/// The default address of `--view` given without one: loopback only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8080";

/// The `--view [ADDR]` flag shared by `sim` and `sitl`.
#[derive(Debug, Clone, clap::Args)]
pub struct ViewArg {
    /// Serve a live web page of the run at ADDR (default 127.0.0.1:8080; loopback unless
    /// told otherwise): the map with the forest, the reforestation heat map, the height map,
    /// the radio links, info tags, trails and drops, a time-scale slider, plots
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = DEFAULT_ADDR)]
    pub view: Option<SocketAddr>,
}

/// A view listening, before the run starts: its address and the simulator's side of it.
pub struct Listening {
    listener: TcpListener,
    /// The address bound.
    pub addr: SocketAddr,
    frames: watch::Receiver<Arc<ViewFrame>>,
    control: Arc<watch::Sender<ViewControl>>,
    /// What the server config takes.
    pub tap: ViewTap,
    lockstep: bool,
}

/// Binds `addr` (so a taken address is named before anything starts) and makes the channels
/// between the simulation and its viewers.
pub async fn listen(addr: SocketAddr, speedup: f64, lockstep: bool) -> Result<Listening> {
    let listener = TcpListener::bind(addr)
        .await
        .with_context(|| format!("--view {addr}: cannot listen there (address in use?)"))?;
    let addr = listener.local_addr()?;
    if !addr.ip().is_loopback() {
        tracing::warn!(
            "--view {addr}: the page (and its pause and speed controls) is reachable beyond this machine"
        );
    }
    let (frames_tx, frames) = watch::channel(Arc::new(ViewFrame::empty()));
    let (control_tx, control_rx) = watch::channel(ViewControl {
        speedup,
        paused: false,
    });
    Ok(Listening {
        listener,
        addr,
        frames,
        control: Arc::new(control_tx),
        tap: ViewTap {
            frames: Arc::new(frames_tx),
            control: control_rx,
        },
        lockstep,
    })
}

/// The world being shown: its static description and map layers (PNG), and a version that
/// changes with the world (the page's layer URLs carry it).
struct Shown {
    static_json: String,
    layers: [axum::body::Bytes; 3],
    version: u64,
}

impl Shown {
    fn of(env: &Env, version: u64) -> Result<Shown> {
        Ok(Shown {
            static_json: serde_json::to_string(&ViewStatic::of(env))?,
            layers: render::view_layers(env.world(), LAYER_PX).map(|i| i.encode_png().into()),
            version,
        })
    }
}

/// `--view`'s listener for a run, if the flag was given: bound now (a taken address fails
/// here, before anything starts), its tap put into `cfg`.
pub async fn listen_for(
    arg: &ViewArg,
    cfg: &mut reforest_sim::server::ServerConfig,
    speedup: f64,
    lockstep: bool,
) -> Result<Option<Listening>> {
    let Some(addr) = arg.view else {
        return Ok(None);
    };
    let l = listen(addr, speedup, lockstep).await?;
    cfg.view = Some(l.tap.clone());
    Ok(Some(l))
}

struct Shared {
    shown: std::sync::RwLock<Arc<Shown>>,
    frames: watch::Receiver<Arc<ViewFrame>>,
    control: Arc<watch::Sender<ViewControl>>,
    lockstep: bool,
    /// A world alone (`reforest view`): no run, and `/world` makes another.
    standalone: bool,
    /// A recorded run played back (`reforest view RUN_DIR`).
    replay: Option<Replaying>,
}

/// The page's side of a replay.
struct Replaying {
    /// The run, for `hello`.
    about: serde_json::Value,
    /// Decision steps recorded.
    steps: std::ops::RangeInclusive<u64>,
    /// Where `/control` sends a seek.
    seek: watch::Sender<Option<u64>>,
    /// The playhead's jumps so far (see [`replay::play`]).
    seeks: watch::Receiver<u64>,
}

impl Shared {
    fn shown(&self) -> Arc<Shown> {
        Arc::clone(&self.shown.read().unwrap_or_else(|e| e.into_inner()))
    }
}

impl Listening {
    /// Renders the map layers of `env`'s world and serves the page until the process ends.
    pub fn serve(self, env: &Env) -> Result<SocketAddr> {
        self.serve_as(env, false, None)
    }

    /// Serves the recorded run `rec`, playing it from its first step.
    fn serve_replay(self, rec: replay::Recorded) -> Result<SocketAddr> {
        let (seek_tx, seek_rx) = watch::channel(None);
        let (seeks_tx, seeks_rx) = watch::channel(0);
        let first = rec.frames.first().map_or(0, |f| f.step);
        let last = rec.frames.last().map_or(0, |f| f.step);
        let replaying = Replaying {
            about: rec.about,
            steps: first..=last,
            seek: seek_tx,
            seeks: seeks_rx,
        };
        tokio::spawn(replay::play(
            rec.frames,
            Arc::clone(&self.tap.frames),
            Arc::clone(&self.control),
            seek_rx,
            seeks_tx,
            rec.env.config().drones.decision_dt_s,
        ));
        self.serve_as(&rec.env, false, Some(replaying))
    }

    fn serve_as(
        self,
        env: &Env,
        standalone: bool,
        replay: Option<Replaying>,
    ) -> Result<SocketAddr> {
        let shared = Arc::new(Shared {
            shown: std::sync::RwLock::new(Arc::new(Shown::of(env, 0)?)),
            frames: self.frames,
            control: self.control,
            lockstep: self.lockstep,
            standalone,
            replay,
        });
        let app = Router::new()
            .route("/", get(|| async { Html(INDEX) }))
            .route("/view.js", get(script))
            .route("/static.json", get(static_json))
            .route("/layer/{name}", get(layer))
            .route("/ws", get(ws))
            .route("/control", post(control))
            .route("/world", post(world))
            .with_state(shared);
        let listener = self.listener;
        tokio::spawn(async move {
            if let Err(e) = axum::serve(listener, app).await {
                tracing::warn!("--view: the page server stopped: {e}");
            }
        });
        Ok(self.addr)
    }
}

async fn script() -> Response {
    (
        [(header::CONTENT_TYPE, "text/javascript; charset=utf-8")],
        SCRIPT,
    )
        .into_response()
}

async fn static_json(State(s): State<Arc<Shared>>) -> Response {
    (
        [(header::CONTENT_TYPE, "application/json")],
        s.shown().static_json.clone(),
    )
        .into_response()
}

async fn layer(State(s): State<Arc<Shared>>, Path(name): Path<String>) -> Response {
    let i = match name.as_str() {
        "terrain.png" => 0,
        "value.png" => 1,
        "height.png" => 2,
        _ => return (StatusCode::NOT_FOUND, "no such layer").into_response(),
    };
    (
        [
            (header::CONTENT_TYPE, "image/png"),
            (header::CACHE_CONTROL, "max-age=3600"),
        ],
        s.shown().layers[i].clone(),
    )
        .into_response()
}

/// A POST to `/world`.
#[derive(Debug, Deserialize)]
struct WorldBody {
    seed: u64,
    difficulty: u8,
}

/// A new world for `reforest view`: generated and drawn off the runtime's thread, then shown.
async fn world(State(s): State<Arc<Shared>>, body: axum::Json<WorldBody>) -> Response {
    if !s.standalone {
        return (
            StatusCode::CONFLICT,
            "this page shows a running simulation: its world cannot change",
        )
            .into_response();
    }
    if !(1..=10).contains(&body.difficulty) {
        return (
            StatusCode::BAD_REQUEST,
            format!("difficulty {}: expected 1 to 10", body.difficulty),
        )
            .into_response();
    }
    let version = s.shown().version + 1;
    let (seed, difficulty) = (body.seed, body.difficulty);
    let made =
        tokio::task::spawn_blocking(move || Shown::of(&standalone_env(seed, difficulty)?, version))
            .await;
    match made {
        Ok(Ok(shown)) => {
            let text = hello_json(&s, &shown);
            *s.shown.write().unwrap_or_else(|e| e.into_inner()) = Arc::new(shown);
            ([(header::CONTENT_TYPE, "application/json")], text).into_response()
        }
        Ok(Err(e)) => (StatusCode::BAD_REQUEST, format!("{e:#}")).into_response(),
        Err(e) => (StatusCode::INTERNAL_SERVER_ERROR, e.to_string()).into_response(),
    }
}

/// The env of a world shown alone: the default scenario (10 drones, the radio on) at `seed`
/// and `difficulty`.
fn standalone_env(seed: u64, difficulty: u8) -> Result<Env> {
    let mut cfg = reforest_sim::ScenarioConfig::default();
    cfg.world.seed = seed;
    cfg.world.difficulty = difficulty;
    cfg.validate()?;
    Ok(Env::new(cfg)?)
}

/// Arguments of `reforest view`.
#[derive(Debug, clap::Args)]
pub struct ViewCmdArgs {
    /// A run folder of `reforest sitl` (its run.tlog and metrics.json) to play back, with
    /// play / pause, seek and speed; without one, a generated world is shown alone
    #[arg(value_name = "RUN_DIR", conflicts_with_all = ["seed", "difficulty"])]
    run: Option<std::path::PathBuf>,
    /// Scenario seed of the world shown (no RUN_DIR).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Terrain difficulty, 1 to 10 (no RUN_DIR).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u8).range(1..=10))]
    difficulty: u8,
    /// Address to serve the page at (loopback unless told otherwise).
    #[arg(long, default_value = DEFAULT_ADDR)]
    addr: SocketAddr,
}

/// Runs `reforest view`: a recorded run played back, or a generated world on the page, its
/// seed and difficulty changeable there, until Ctrl-C.
pub fn run(args: &ViewCmdArgs) -> Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    if let Some(dir) = &args.run {
        // The folder is read whole (what is missing named) before the address is bound.
        let rec = replay::read(dir)?;
        return rt.block_on(async {
            let listening = listen(args.addr, replay::START_SPEEDUP, false).await?;
            let (steps, lasts) = (
                rec.frames.last().map_or(0, |f| f.step),
                replay::duration_at(&rec.frames, replay::START_SPEEDUP),
            );
            let addr = listening.serve_replay(rec)?;
            say!(
                "reforest view: replaying {} ({steps} steps, {:.0} s at x{}) at http://{addr}/ (play, pause, seek and speed on the page); Ctrl-C stops.",
                dir.display(),
                lasts.as_secs_f64(),
                replay::START_SPEEDUP
            );
            crate::sim_cmd::shutdown_signal().await;
            Ok(())
        });
    }
    rt.block_on(async {
        let listening = listen(args.addr, 1.0, false).await?;
        let env = standalone_env(args.seed, args.difficulty)?;
        let addr = listening.serve_as(&env, true, None)?;
        say!(
            "reforest view: seed {}, difficulty {} at http://{addr}/ (the page changes both); Ctrl-C stops.",
            args.seed,
            args.difficulty
        );
        crate::sim_cmd::shutdown_signal().await;
        Ok(())
    })
}

/// A POST to `/control`: either field may be left out.
#[derive(Debug, Deserialize)]
struct ControlBody {
    speedup: Option<f64>,
    paused: Option<bool>,
    /// A replay's playhead, a decision step.
    seek: Option<u64>,
}

async fn control(State(s): State<Arc<Shared>>, body: axum::Json<ControlBody>) -> Response {
    if let Some(x) = body.speedup {
        if !(x > 0.0 && x <= 1000.0) {
            return (
                StatusCode::BAD_REQUEST,
                format!("speedup {x}: expected more than 0 and at most 1000"),
            )
                .into_response();
        }
        if s.lockstep {
            return (
                StatusCode::CONFLICT,
                "a lockstep run has no time scale: its agents set the pace (pause works)",
            )
                .into_response();
        }
    }
    if let Some(step) = body.seek {
        let Some(r) = &s.replay else {
            return (
                StatusCode::CONFLICT,
                "only a replay (`reforest view RUN_DIR`) seeks",
            )
                .into_response();
        };
        if !r.steps.contains(&step) {
            return (
                StatusCode::BAD_REQUEST,
                format!(
                    "seek {step}: the run holds steps {} to {}",
                    r.steps.start(),
                    r.steps.end()
                ),
            )
                .into_response();
        }
        r.seek.send_replace(Some(step));
    }
    s.control.send_modify(|c| {
        if let Some(x) = body.speedup {
            c.speedup = x;
        }
        if let Some(p) = body.paused {
            c.paused = p;
        }
    });
    axum::Json(control_json(&s)).into_response()
}

fn control_json(s: &Shared) -> serde_json::Value {
    let c = *s.control.borrow();
    let seeks = s.replay.as_ref().map(|r| *r.seeks.borrow());
    serde_json::json!({"speedup": c.speedup, "paused": c.paused, "lockstep": s.lockstep, "seeks": seeks})
}

/// The `hello` message: the world shown, its version, the controls and the mode.
fn hello_json(s: &Shared, shown: &Shown) -> String {
    format!(
        r#"{{"type":"hello","static":{},"version":{},"standalone":{},"replay":{},"control":{}}}"#,
        shown.static_json,
        shown.version,
        s.standalone,
        s.replay
            .as_ref()
            .map_or(serde_json::Value::Null, |r| r.about.clone()),
        control_json(s)
    )
}

async fn ws(State(s): State<Arc<Shared>>, up: WebSocketUpgrade) -> Response {
    up.on_upgrade(move |socket| viewer(socket, s))
}

/// One viewer: `hello`, then the newest frame whenever there is one newer than the last
/// sent (a viewer slower than the frames simply skips some), `end` when the run is over.
async fn viewer(mut socket: WebSocket, s: Arc<Shared>) {
    let hello = hello_json(&s, &s.shown());
    if socket.send(Message::Text(hello.into())).await.is_err() {
        return;
    }
    let mut frames = s.frames.clone();
    frames.mark_changed();
    let mut drops_sent = 0usize;
    loop {
        if frames.changed().await.is_err() {
            let _ = socket.send(Message::Text(r#"{"type":"end"}"#.into())).await;
            return;
        }
        let frame = Arc::clone(&frames.borrow_and_update());
        if frame.drops.len() < drops_sent {
            drops_sent = 0; // A new run's frames (not expected): start the list again.
        }
        let text = serde_json::json!({
            "type": "frame",
            "frame": &*frame,
            "drops_from": drops_sent,
            "drops": &frame.drops[drops_sent..],
            "control": control_json(&s),
        })
        .to_string();
        drops_sent = frame.drops.len();
        if socket.send(Message::Text(text.into())).await.is_err() {
            return;
        }
    }
}
