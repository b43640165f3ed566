//! `reforest model`: look inside a policy file, or write a reference one; and the policy
//! arguments (`--model`, `--backend`, `--stochastic`, `--deterministic`, `--comms`) that
//! `agent`, `sitl` and `eval` share.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use reforest_agent::mlagents::{ModelSpec, build_model};
use reforest_agent::observation::{Layout, Observation};
use reforest_agent::onnx_policy::{Actions, Backend, OnnxPolicy};
use reforest_agent::onnx_rewrite::{Declared, describe};
use reforest_agent::policy::{self, Policy, PolicyError};

/// `--backend` for clap.
pub(crate) fn parse_backend(s: &str) -> Result<Backend, String> {
    s.parse()
}

/// The bundled policy every command flies unless told otherwise.
pub const DEFAULT_MODEL: &str = "mac_0-99";

/// The policies bundled in `models/`: the paper's four experiments.
pub const BUNDLED_MODELS: [&str; 4] = ["ma_0", "ma_0-99", "mac_0", "mac_0-99"];

/// Where the bundled policies live: `models/` of this repository.
pub fn models_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models")
}

/// The policy a command flies, and how an ONNX one runs.
#[derive(Debug, Clone, Args)]
pub struct PolicyArgs {
    /// The policy: a bundled one by name (`mac_0-99`, `mac_0`, `ma_0-99`, `ma_0`: the
    /// paper's four experiments, in models/), `scripted` (the hand-written baseline),
    /// `random`, or an ONNX file in the ML-Agents interface (see `reforest model inspect
    /// FILE`).
    #[arg(long, default_value = DEFAULT_MODEL)]
    pub model: String,
    /// ONNX backend: `tract` (pure Rust, built in) or `onnxruntime` (loads
    /// libonnxruntime.so; install it with scripts/vendor-onnxruntime).
    #[arg(long, default_value = "tract", value_parser = parse_backend)]
    pub backend: Backend,
    /// Take the model's sampled outputs (`continuous_actions`, `discrete_actions`) instead of
    /// the deterministic ones (ONNX only). Every draw comes from the scenario seed, one stream
    /// per drone, on either backend: a sampled run repeats bit for bit. The default of a model
    /// whose card `STEM.card.json` says `"actions": "sampled"`, as every bundled one's does:
    /// PPO learns a stochastic policy, and its rare actions (a drop) are never the mode.
    #[arg(long, conflicts_with = "deterministic")]
    pub stochastic: bool,
    /// Take the model's deterministic outputs (the mean and the mode) even where its card
    /// asks for sampling; the default of any other model.
    #[arg(long)]
    pub deterministic: bool,
    /// Whether the policy's radio inbox is fed: `auto` follows the model (off for an MA
    /// policy, trained without communication: the bundled `ma_*`, or a file whose card
    /// `STEM.card.json` beside it says `"communication": false`; on otherwise), `on`, `off`.
    /// Off is the paper's MA setup: every inbox stays empty.
    #[arg(long, value_enum, default_value_t = Comms::Auto)]
    pub comms: Comms,
}

/// `--comms`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Comms {
    /// As the model was trained (its card), on when unknown.
    Auto,
    /// Neighbours' memories reach the policy (MAC).
    On,
    /// The inbox stays empty (MA).
    Off,
}

impl std::fmt::Display for Comms {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Comms::Auto => "auto",
            Comms::On => "on",
            Comms::Off => "off",
        })
    }
}

/// One field of a model's card (`STEM.card.json` beside `STEM.onnx`, as `train/train.py`
/// writes it), with the card's path for messages; `None` without a card or without the field.
fn card_field(
    model_file: &std::path::Path,
    key: &str,
) -> Result<Option<(serde_json::Value, PathBuf)>> {
    let card = model_file.with_extension("card.json");
    let text = match std::fs::read_to_string(&card) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("reading {}", card.display())),
    };
    let mut v: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a JSON model card", card.display()))?;
    Ok(v.get_mut(key).map(|f| (f.take(), card)))
}

/// What a model's card says of communication; `None` without a card or without the field.
pub fn card_communication(model_file: &std::path::Path) -> Result<Option<bool>> {
    match card_field(model_file, "communication")? {
        None => Ok(None),
        Some((serde_json::Value::Bool(b), _)) => Ok(Some(b)),
        Some((other, card)) => anyhow::bail!(
            "{}: \"communication\" is {other}, expected true or false",
            card.display()
        ),
    }
}

/// Whether a model's card asks for its sampled outputs (`"actions": "sampled"`) or its
/// deterministic ones (`"deterministic"`); `None` without a card or without the field.
pub fn card_samples(model_file: &std::path::Path) -> Result<Option<bool>> {
    match card_field(model_file, "actions")? {
        None => Ok(None),
        Some((serde_json::Value::String(s), card)) => match s.as_str() {
            "sampled" => Ok(Some(true)),
            "deterministic" => Ok(Some(false)),
            _ => anyhow::bail!(
                "{}: \"actions\" is \"{s}\", expected \"sampled\" or \"deterministic\"",
                card.display()
            ),
        },
        Some((other, card)) => anyhow::bail!(
            "{}: \"actions\" is {other}, expected \"sampled\" or \"deterministic\"",
            card.display()
        ),
    }
}

impl PolicyArgs {
    /// `--model` as `from_spec` takes it: a bundled name becomes its file in models/.
    pub fn resolved_model(&self) -> String {
        if BUNDLED_MODELS.contains(&self.model.as_str()) {
            models_dir()
                .join(format!("{}.onnx", self.model))
                .to_string_lossy()
                .into_owned()
        } else {
            self.model.clone()
        }
    }

    /// Loads the policy; `seed` seeds the random one, `scenario_seed` an ONNX policy's
    /// sampling (`--stochastic`).
    pub fn load(&self, seed: u64, scenario_seed: u64) -> Result<Box<dyn Policy>> {
        let m = self.model.as_str();
        let builtin = matches!(m, "scripted" | "random") || BUNDLED_MODELS.contains(&m);
        if !builtin && !m.contains(['/', '.']) {
            anyhow::bail!(
                "--model: unknown policy `{m}`: expected a bundled one ({}), `scripted`, `random`, or an .onnx file",
                BUNDLED_MODELS.join(", ")
            );
        }
        let actions = if self.samples()? {
            Actions::Sampled {
                seed: scenario_seed,
            }
        } else {
            Actions::Deterministic
        };
        policy::from_spec(&self.resolved_model(), self.backend, actions, seed)
            .map_err(|e| anyhow::anyhow!("--model: {e}"))
    }

    /// Whether the policy hears its neighbours (`--comms`, resolved): the scripted and random
    /// policies ignore the inbox, so they keep the radio on.
    pub fn communicates(&self) -> Result<bool> {
        Ok(match self.comms {
            Comms::On => true,
            Comms::Off => false,
            Comms::Auto if matches!(self.model.as_str(), "scripted" | "random") => true,
            Comms::Auto => {
                card_communication(std::path::Path::new(&self.resolved_model()))?.unwrap_or(true)
            }
        })
    }

    /// Whether an ONNX policy flies its sampled outputs: `--stochastic`, `--deterministic`,
    /// or else what its card asks (deterministic without a card). The scripted and random
    /// policies have no outputs to sample.
    pub fn samples(&self) -> Result<bool> {
        if self.stochastic || self.deterministic {
            return Ok(self.stochastic);
        }
        if matches!(self.model.as_str(), "scripted" | "random") {
            return Ok(false);
        }
        Ok(card_samples(std::path::Path::new(&self.resolved_model()))?.unwrap_or(false))
    }

    /// Whether every run of this policy is the same (no random draws).
    pub fn deterministic(&self) -> Result<bool> {
        Ok(self.model != "random" && !self.samples()?)
    }

    /// The same flags for a child process, resolved (it need not read the card again).
    pub fn to_args(&self) -> Result<Vec<String>> {
        let mut out = vec![
            format!("--model={}", self.resolved_model()),
            format!("--backend={}", self.backend),
            format!("--comms={}", self.comms),
        ];
        if !matches!(self.model.as_str(), "scripted" | "random") {
            out.push(
                if self.samples()? {
                    "--stochastic"
                } else {
                    "--deterministic"
                }
                .into(),
            );
        }
        Ok(out)
    }
}

/// Arguments of `reforest model`.
#[derive(Debug, Args)]
pub struct ModelArgs {
    #[command(subcommand)]
    command: ModelCommand,
}

#[derive(Debug, Subcommand)]
enum ModelCommand {
    /// Print a policy file's interface, the observation layout it fits, and a test inference.
    ///
    /// Prints the inputs and outputs the file declares (any ONNX model), then checks every
    /// input and output of the ML-Agents interface (names, ranks, shapes, dtypes, constants):
    /// exits 1 with one sentence naming expected and actual when the file does not fit
    /// `paper-v1`.
    Inspect(InspectArgs),
    /// Write a random-weight policy of the reference architecture (two stride-2 3x3 convs on
    /// the camera, two dense layers of 128) in the ML-Agents interface: a file to try the
    /// runtime with before a trained policy exists, and the shape `bench policy` times.
    Reference(ReferenceArgs),
}

#[derive(Debug, Args)]
struct InspectArgs {
    /// The .onnx file.
    file: PathBuf,
    /// Backend to load it with.
    #[arg(long, default_value = "tract", value_parser = parse_backend)]
    backend: Backend,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
struct ReferenceArgs {
    /// Where to write the model.
    #[arg(long, default_value = "out/reference.onnx")]
    out: PathBuf,
    /// Seed of the random weights.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Recurrent memory width (0 = a feed-forward model).
    #[arg(long, default_value_t = 0)]
    memory: usize,
    /// Give the model an `action_masks` input.
    #[arg(long)]
    action_masks: bool,
}

/// Runs `reforest model`.
pub fn run(args: &ModelArgs) -> Result<()> {
    match &args.command {
        ModelCommand::Inspect(a) => inspect(a),
        ModelCommand::Reference(a) => {
            let spec = ModelSpec {
                seed: a.seed,
                memory_size: a.memory,
                action_masks: a.action_masks,
                ..ModelSpec::default()
            };
            if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
            }
            let bytes = build_model(&spec);
            std::fs::write(&a.out, &bytes)
                .with_context(|| format!("writing {}", a.out.display()))?;
            say!("wrote {} ({} bytes)", a.out.display(), bytes.len());
            Ok(())
        }
    }
}

/// The test input `inspect` feeds a model of `layout`: the zero observation and a mid-grey one
/// whose vector is a ramp from -0.5 to 0.5 over the layout's width (the trainer's parity test
/// feeds the JAX network the same).
pub fn test_observations(layout: Layout) -> [Observation; 2] {
    let zero = Observation::default();
    let len = layout.vector_len();
    let ramp: Vec<f32> = (0..len)
        .map(|i| i as f32 / (len - 1) as f32 - 0.5)
        .collect();
    let mut camera = zero.camera;
    camera.fill(0.5);
    let grey = Observation::from_vector(layout, &ramp, &camera);
    [zero, grey]
}

/// The layouts a model can have, by name and vector width, for error messages.
fn layouts() -> String {
    Layout::ALL
        .iter()
        .map(|l| format!("{l} [B,{}]", l.vector_len()))
        .collect::<Vec<_>>()
        .join(", ")
}

fn inspect(a: &InspectArgs) -> Result<()> {
    let bytes = std::fs::read(&a.file).with_context(|| format!("reading {}", a.file.display()))?;
    let declared = describe(&bytes)
        .map_err(|e| anyhow::anyhow!("{}: not an ONNX model ({e})", a.file.display()))?;
    // What the file declares comes first, whatever it is: inspecting is how a user finds out
    // what they have, and why it does or does not fly.
    let loaded = OnnxPolicy::load(&a.file, a.backend, Actions::Deterministic).and_then(|mut p| {
        let (c, d) = p.test_inference(&test_observations(p.interface().layout))?;
        Ok((p.interface().clone(), c, d))
    });
    if a.json {
        let io = |v: &[Declared]| -> Vec<serde_json::Value> {
            v.iter()
                .map(
                    |d| serde_json::json!({ "name": d.name, "shape": d.shape(), "dtype": d.dtype }),
                )
                .collect()
        };
        let mut v = serde_json::json!({
            "file": a.file.display().to_string(),
            "backend": a.backend.name(),
            "declared": {
                "producer": declared.producer,
                "opset": declared.opset,
                "inputs": io(&declared.inputs),
                "outputs": io(&declared.outputs),
                "random_ops": declared.random_ops,
            },
        });
        match &loaded {
            Ok((iface, continuous, discrete)) => {
                let port = |p: &reforest_agent::onnx_policy::Port| serde_json::json!({ "name": p.name, "shape": p.shape });
                v["layout"] = serde_json::json!(iface.layout.name());
                v["fits"] = serde_json::json!(true);
                v["inputs"] = serde_json::json!({
                    "camera": port(&iface.camera),
                    "vector": port(&iface.vector),
                    "action_masks": iface.action_masks.as_ref().map(port),
                    "recurrent_in": iface.recurrent_in.as_ref().map(port),
                });
                v["outputs"] = serde_json::json!({
                    "deterministic_continuous": port(&iface.det_continuous),
                    "continuous": iface.continuous.as_ref().map(port),
                    "deterministic_discrete": port(&iface.det_discrete),
                    "discrete": iface.discrete.as_ref().map(port),
                    "extra": iface.extra_outputs,
                });
                v["version_number"] = serde_json::json!(iface.version);
                v["memory_size"] = serde_json::json!(iface.memory_size);
                v["test_inference"] = serde_json::json!({
                    "inputs": ["zeros", "grey camera 0.5, vector ramp -0.5..0.5"],
                    "continuous": continuous,
                    "discrete": discrete,
                });
            }
            Err(e) => {
                v["fits"] = serde_json::json!(false);
                v["error"] = serde_json::json!(e.to_string());
            }
        }
        say!("{}", serde_json::to_string_pretty(&v)?);
        return loaded.map(|_| ()).map_err(|e| anyhow::anyhow!("{e}"));
    }
    say!("{} (backend {})", a.file.display(), a.backend);
    say!(
        "declared: ONNX opset {}{}",
        declared.opset,
        if declared.producer.is_empty() {
            String::new()
        } else {
            format!(", written by {}", declared.producer)
        }
    );
    for (what, list) in [("input", &declared.inputs), ("output", &declared.outputs)] {
        for d in list {
            say!("  {what:<7} {:<36} {:<16} {}", d.name, d.shape(), d.dtype);
        }
    }
    if !declared.random_ops.is_empty() {
        say!(
            "  random nodes: {} (rewritten before loading: the mean and the mode, or draws from the scenario seed when a policy flies them sampled: --stochastic, or its card's \"actions\": \"sampled\")",
            declared.random_ops.join(", ")
        );
    }
    let (iface, continuous, discrete) = match loaded {
        Ok(l) => l,
        // A file a backend cannot load is said to be that, not a layout mismatch.
        Err(e @ PolicyError::Backend(_)) => anyhow::bail!("{e}"),
        Err(e) if e.to_string().contains("not a loadable ONNX model") => anyhow::bail!("{e}"),
        Err(e) => anyhow::bail!("does not fit an observation layout ({}): {e}", layouts()),
    };
    let layout = iface.layout;
    say!(
        "fits observation layout {layout}: camera [B,1,16,16] + vector [B,{}] (two stacked frames of {}{})",
        layout.vector_len(),
        layout.vector_len() / 2,
        match layout {
            Layout::PaperV1 => "",
            Layout::PaperV2 => ": own features and 3 neighbour messages apart",
        }
    );
    for line in iface.to_string().lines() {
        say!("{line}");
    }
    say!("test inference (deterministic):");
    for (i, name) in ["zeros", "grey camera, vector ramp"].iter().enumerate() {
        let c = &continuous[3 * i..3 * i + 3];
        let d = &discrete[2 * i..2 * i + 2];
        say!(
            "  {name:<26} forward {:+.4}  yaw {:+.4}  climb {:+.4}  drop {}  save {}",
            c[0],
            c[1],
            c[2],
            d[0],
            d[1]
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What the trainer's parity test (train/tests/test_export.py) feeds the JAX network.
    #[test]
    fn the_test_observations_ramp_over_each_layouts_vector() {
        for layout in Layout::ALL {
            let [zero, grey] = test_observations(layout);
            let n = layout.vector_len();
            assert!(zero.vector_in(layout).iter().all(|&v| v == 0.0), "{layout}");
            let ramp = grey.vector_in(layout);
            assert_eq!(ramp.len(), n);
            for (i, v) in ramp.iter().enumerate() {
                assert_eq!(*v, i as f32 / (n - 1) as f32 - 0.5, "{layout} [{i}]");
            }
            assert!(grey.camera.iter().all(|&c| c == 0.5));
        }
    }

    fn policy(model: &str, comms: Comms) -> PolicyArgs {
        PolicyArgs {
            model: model.into(),
            backend: Backend::Tract,
            stochastic: false,
            deterministic: false,
            comms,
        }
    }

    #[test]
    fn the_bundled_ma_policies_fly_without_the_radio() {
        for m in BUNDLED_MODELS {
            let hears = policy(m, Comms::Auto)
                .communicates()
                .expect("the card reads");
            assert_eq!(hears, m.starts_with("mac_"), "{m}");
        }
        for m in ["scripted", "random"] {
            assert!(
                policy(m, Comms::Auto)
                    .communicates()
                    .expect("no card needed")
            );
        }
        assert!(policy("ma_0", Comms::On).communicates().expect("explicit"));
        assert!(
            !policy("mac_0", Comms::Off)
                .communicates()
                .expect("explicit")
        );
    }

    #[test]
    fn a_files_card_decides_and_a_bad_card_is_an_error() {
        let dir = tempfile::tempdir().expect("tempdir");
        let file = dir.path().join("mine.onnx");
        let file_s = file.to_string_lossy().into_owned();
        let card = dir.path().join("mine.card.json");
        assert_eq!(card_communication(&file).expect("no card is fine"), None);
        assert!(
            policy(&file_s, Comms::Auto)
                .communicates()
                .expect("no card")
        );
        std::fs::write(&card, r#"{"experiment": "ma_x", "communication": false}"#).expect("w");
        assert_eq!(card_communication(&file).expect("reads"), Some(false));
        assert!(!policy(&file_s, Comms::Auto).communicates().expect("card"));
        assert!(
            policy(&file_s, Comms::On)
                .communicates()
                .expect("flag wins")
        );
        std::fs::write(&card, r#"{"experiment": "x"}"#).expect("w");
        assert_eq!(card_communication(&file).expect("reads"), None);
        std::fs::write(&card, r#"{"communication": "no"}"#).expect("w");
        let e = card_communication(&file).expect_err("a string is not a bool");
        assert!(e.to_string().contains("expected true or false"), "{e}");
        std::fs::write(&card, "not json").expect("w");
        let e = card_communication(&file).expect_err("not json");
        assert!(e.to_string().contains("not a JSON model card"), "{e}");
    }

    #[test]
    fn a_card_that_asks_for_sampling_is_flown_sampled_unless_a_flag_says_otherwise() {
        let dir = tempfile::tempdir().expect("tempdir");
        let file = dir.path().join("mine.onnx");
        let card = dir.path().join("mine.card.json");
        let with = |stochastic, deterministic| PolicyArgs {
            stochastic,
            deterministic,
            ..policy(&file.to_string_lossy(), Comms::Auto)
        };
        // No card: deterministic, and a child process is told so.
        assert!(!with(false, false).samples().expect("no card"));
        assert!(with(true, false).samples().expect("flag"));
        std::fs::write(&card, r#"{"actions": "sampled"}"#).expect("w");
        assert!(with(false, false).samples().expect("card"));
        assert!(!with(false, false).deterministic().expect("card"));
        assert!(!with(false, true).samples().expect("flag wins"));
        let args = with(false, false).to_args().expect("resolved");
        assert!(args.contains(&"--stochastic".to_string()), "{args:?}");
        std::fs::write(&card, r#"{"actions": "deterministic"}"#).expect("w");
        assert!(!with(false, false).samples().expect("card"));
        assert!(
            with(false, false)
                .to_args()
                .expect("ok")
                .contains(&"--deterministic".into())
        );
        std::fs::write(&card, r#"{"actions": "mode"}"#).expect("w");
        let e = with(false, false).samples().expect_err("an unknown value");
        assert!(
            e.to_string()
                .contains("expected \"sampled\" or \"deterministic\""),
            "{e}"
        );
        // The scripted and random policies have no outputs to sample and no card to read.
        assert!(!policy("scripted", Comms::Auto).samples().expect("builtin"));
        let args = policy("random", Comms::Auto).to_args().expect("builtin");
        assert!(
            !args
                .iter()
                .any(|a| a == "--stochastic" || a == "--deterministic")
        );
    }
}
