//! End-to-end: the real `reforest` binary as a user runs it.

mod common;

use std::path::Path;
use std::process::Command;

use common::{fails, fails_saying, json, json_of, output, reforest, stdout_of, succeeds, text};

/// Runs `reforest ARGS --out DIR`, asserts success, returns stdout.
fn run_ok(args: &[&str], out: &Path) -> String {
    stdout_of(reforest().args(args).arg("--out").arg(out))
}

/// `reforest eval --model scripted --drones DRONES --steps STEPS MORE... --seed SEED --json`:
/// the scripted baseline's figures, arguments in that order.
fn scripted_eval(drones: &str, steps: &str, more: &[&str], seed: &str) -> Command {
    let mut cmd = reforest();
    cmd.args(["eval", "--model", "scripted", "--drones", drones])
        .args(["--steps", steps])
        .args(more)
        .args(["--seed", seed, "--json"]);
    cmd
}

/// Decodes a PNG file and returns (width, height, distinct colours seen on a coarse grid).
fn png_info(path: &Path) -> (u32, u32, usize) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .expect("a PNG");
    let mut buf = vec![0; reader.output_buffer_size().expect("size")];
    let info = reader.next_frame(&mut buf).expect("frame");
    let mut colours = std::collections::HashSet::new();
    let stride = info.line_size;
    let bpp = stride / info.width as usize;
    for y in (0..info.height as usize).step_by(7) {
        for x in (0..info.width as usize).step_by(7) {
            let i = y * stride + x * bpp;
            colours.insert(buf[i..i + bpp].to_vec());
        }
    }
    (info.width, info.height, colours.len())
}

#[test]
fn render_writes_the_five_pictures() {
    let dir = tempfile::tempdir().expect("tempdir");
    let stdout = run_ok(
        &["render", "--seed", "23", "--difficulty", "5", "--px", "256"],
        dir.path(),
    );
    assert!(
        stdout.contains("trees") && stdout.contains("station"),
        "{stdout}"
    );
    for name in [
        "terrain.png",
        "forest.png",
        "reforestation.png",
        "heightmap.png",
        "network.png",
    ] {
        let (w, h, colours) = png_info(&dir.path().join(name));
        assert_eq!((w, h), (256, 256), "{name}");
        assert!(
            colours > 20,
            "{name} is a picture, not a flat fill ({colours} colours)"
        );
    }
}

#[test]
fn render_matrix_writes_one_grid() {
    let dir = tempfile::tempdir().expect("tempdir");
    run_ok(
        &[
            "render",
            "--matrix",
            "--seeds",
            "1,2",
            "--difficulties",
            "1,10",
            "--px",
            "200",
        ],
        dir.path(),
    );
    let (w, h, colours) = png_info(&dir.path().join("matrix.png"));
    assert!(w >= 200 && h >= 200 && colours > 20);
    assert!(!dir.path().join("terrain.png").exists());
}

#[test]
fn bad_input_gets_one_clear_sentence() {
    let err = fails(reforest().args(["render", "--difficulty", "11"]));
    assert!(
        err.contains("--difficulty") && err.contains("11") && err.contains("1..=10"),
        "{err}"
    );

    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "[drones]\ncount = 0\n").expect("write");
    let err = fails(
        reforest()
            .args(["render", "--out"])
            .arg(dir.path())
            .arg("--config")
            .arg(&cfg),
    );
    assert!(
        err.contains("drones.count = 0 is out of range: expected from 1 to 1000 drones"),
        "{err}"
    );
    assert!(err.contains("bad.toml"), "names the file: {err}");
}

#[test]
fn help_explains_every_subcommand() {
    let text = text(&output(reforest().arg("--help")).stdout);
    for sub in ["render", "bench"] {
        assert!(text.contains(sub), "{text}");
    }
}

#[test]
fn eval_prints_the_paper_metrics_as_json() {
    let v = json_of(&mut scripted_eval(
        "2",
        "300",
        &["--episode-steps", "120", "--runs", "2"],
        "3",
    ));
    for metric in [
        "distance reward",
        "tree drop count",
        "cumulative reward",
        "tree drop reward",
        "paying drops",
        "out of energy",
        "recharges",
        "crashes",
        "explored area (km2)",
        "explored area (share of map)",
    ] {
        assert!(
            v["per_episode"][metric]["mean"].is_number(),
            "{metric} missing in {v}"
        );
    }
    let explored = v["per_episode"]["explored area (km2)"]["mean"]
        .as_f64()
        .unwrap_or(0.0);
    assert!(
        explored > 0.0 && explored < 1.44,
        "explored {explored} km2 of a 1.44 km2 map"
    );
    assert_eq!(v["episode_steps"], 120);
    assert_eq!(
        v["runs"], 1,
        "the scripted baseline is deterministic: one run stands for the two asked"
    );
    assert_eq!(v["runs_requested"], 2);
    fails_saying(
        &["eval", "--model", "nope.onnx"],
        "nope.onnx: no such file (expected `scripted`, `random`, or an .onnx file)",
    );
    let r = json_of(&mut scripted_eval("2", "300", &[], "3-5"));
    assert_eq!(r["seeds"], serde_json::json!([3, 4, 5]));
    assert!(
        r["per_episode"]["explored area (km2)"]["std"]
            .as_f64()
            .unwrap_or(0.0)
            > 0.0,
        "three worlds explore differently: the spread is over seeds"
    );
    fails_saying(
        &["eval", "--seed", "9-3"],
        "`9-3`: a range goes from low to high",
    );
    fails_saying(
        &["eval", "--seed", "3,1-4"],
        "`3,1-4`: seed 3 is named twice",
    );
    let l = json(&output(&mut scripted_eval("1", "50", &[], "7,3-4")));
    assert_eq!(
        l["seeds"],
        serde_json::json!([7, 3, 4]),
        "in the order written"
    );
    fails_saying(
        &["eval", "--model", "mac_7"],
        "unknown policy `mac_7`: expected a bundled one (ma_0, ma_0-99, mac_0, mac_0-99)",
    );
}

#[test]
fn eval_compare_pairs_each_policy_with_the_baseline_over_seeds_and_flies_ma_without_radio() {
    let args = |extra: &[&str]| {
        let mut a = vec![
            "eval",
            "--drones",
            "2",
            "--steps",
            "400",
            "--seed",
            "3-5",
            "--json",
            "--compare",
            "ma_0",
            "mac_0",
        ];
        a.extend_from_slice(extra);
        let v = json_of(reforest().args(&a));
        v["policies"].as_array().expect("policies").clone()
    };
    let p = args(&[]);
    let names: Vec<&str> = p
        .iter()
        .map(|e| e["model"].as_str().unwrap_or(""))
        .collect();
    assert_eq!(names, ["scripted", "random", "ma_0", "mac_0"]);
    let comms: Vec<bool> = p.iter().map(|e| e["communication"] == true).collect();
    assert_eq!(
        comms,
        [true, true, false, true],
        "ma_0's card says it was trained without communication"
    );
    let cum = |e: &serde_json::Value| -> Vec<f64> {
        e["per_seed"]
            .as_array()
            .expect("per_seed")
            .iter()
            .map(|r| r["cumulative reward"].as_f64().expect("a number"))
            .collect()
    };
    let seeds: Vec<u64> = p[2]["per_seed"]
        .as_array()
        .expect("per_seed")
        .iter()
        .map(|r| r["seed"].as_u64().expect("seed"))
        .collect();
    assert_eq!(seeds, [3, 4, 5]);
    let base = cum(&p[0]);
    assert!(
        p[0].get("vs_baseline").is_none(),
        "the baseline is not paired with itself"
    );
    for e in &p[1..] {
        let d: Vec<f64> = cum(e).iter().zip(&base).map(|(a, b)| a - b).collect();
        let mean = d.iter().sum::<f64>() / 3.0;
        let sd = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 2.0).sqrt();
        let v = &e["vs_baseline"]["paired_over_seeds"]["cumulative reward"];
        assert!(
            (v["mean"].as_f64().expect("mean") - mean).abs() < 1e-9,
            "{v}"
        );
        assert!(
            (v["se"].as_f64().expect("se") - sd / 3f64.sqrt()).abs() < 1e-9,
            "{v}"
        );
        assert_eq!(
            v["seeds_better"].as_u64(),
            Some(d.iter().filter(|&&x| x > 0.0).count() as u64)
        );
        assert_eq!(e["vs_baseline"]["baseline"], "scripted");
        let all = e["per_episode"]["cumulative reward"]["mean"]
            .as_f64()
            .expect("mean");
        assert!((all - cum(e).iter().sum::<f64>() / 3.0).abs() < 1e-9);
    }
    let on = args(&["--comms", "on"]);
    assert_eq!(
        on[2]["communication"], true,
        "--comms on overrides the card"
    );
}

#[test]
fn eval_paths_draws_the_first_episode_of_each_seed() {
    let dir = tempfile::tempdir().expect("tempdir");
    succeeds(
        scripted_eval("2", "300", &["--episode-steps", "150"], "3-4")
            .arg("--paths")
            .arg(dir.path().join("paths")),
    );
    let mut files: Vec<String> = std::fs::read_dir(dir.path().join("paths"))
        .expect("the folder was made")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    // One picture per seed, though each run has two episodes.
    assert_eq!(files, ["scripted-seed3.png", "scripted-seed4.png"]);
    let (w, h, colours) = png_info(&dir.path().join("paths/scripted-seed3.png"));
    assert_eq!((w, h), (900, 900));
    assert!(
        colours > 20,
        "a map with tracks, not a blank: {colours} colours"
    );
    assert_ne!(
        std::fs::read(dir.path().join("paths/scripted-seed3.png")).expect("png"),
        std::fs::read(dir.path().join("paths/scripted-seed4.png")).expect("png"),
        "two worlds, two pictures"
    );
}
