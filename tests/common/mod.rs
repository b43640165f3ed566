//! What the end-to-end tests share: the `reforest` binary (or any command) run to completion
//! and judged by its exit status and output, with failure messages that say which command
//! it was and what it printed. Each test file takes what it needs (`mod common;`).
#![allow(dead_code)]

use std::process::{Command, Output};

/// The `reforest` binary this package builds, ready for arguments.
pub fn reforest() -> Command {
    Command::new(env!("CARGO_BIN_EXE_reforest"))
}

/// Bytes a command printed, as text.
pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Runs `cmd` to completion without judging its exit status.
pub fn output(cmd: &mut Command) -> Output {
    cmd.output()
        .unwrap_or_else(|e| panic!("{cmd:?} does not run: {e}"))
}

/// Runs `cmd` and asserts it succeeded (else the failure names the command and shows its
/// stdout and stderr); returns what it printed.
pub fn succeeds(cmd: &mut Command) -> Output {
    let out = output(cmd);
    assert!(
        out.status.success(),
        "{cmd:?} failed ({}):\nstdout: {}\nstderr: {}",
        out.status,
        text(&out.stdout),
        text(&out.stderr)
    );
    out
}

/// Runs `cmd`, asserts it succeeded, and returns its stdout as text.
pub fn stdout_of(cmd: &mut Command) -> String {
    text(&succeeds(cmd).stdout)
}

/// The JSON document `out` printed on stdout.
pub fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("stdout is not JSON ({e}): {}", text(&out.stdout)))
}

/// Runs `cmd`, asserts it succeeded, and returns the JSON document it printed.
pub fn json_of(cmd: &mut Command) -> serde_json::Value {
    json(&succeeds(cmd))
}

/// Runs `cmd`, asserts it failed, and returns its stderr as text.
pub fn fails(cmd: &mut Command) -> String {
    let out = output(cmd);
    assert!(
        !out.status.success(),
        "{cmd:?} succeeded, expected a failure:\nstdout: {}\nstderr: {}",
        text(&out.stdout),
        text(&out.stderr)
    );
    text(&out.stderr)
}

/// Runs `reforest ARGS`, asserts it fails, and that its stderr contains `needle`.
pub fn fails_saying(args: &[&str], needle: &str) {
    let err = fails(reforest().args(args));
    assert!(err.contains(needle), "{args:?}: {err}");
}
