//! What the end-to-end tests share: the `reforest` binary (or any command) run to completion
//! and judged by its exit status and output, with failure messages that say which command
//! it was and what it printed. Each test file takes what it needs (`mod common;`).
#![allow(dead_code)]

use std::net::UdpSocket;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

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

/// A free loopback UDP port (free when probed).
pub fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// A base port with `n` consecutive free UDP ports after it.
pub fn free_base(n: u16) -> u16 {
    reforest::free_udp_base(n).expect("free ports")
}

/// Starting a command with its stdout and stderr captured, for [`wait`].
pub trait SpawnPiped {
    /// Spawns with stdout and stderr piped; panics with `what` if it cannot start.
    fn spawn_piped(&mut self, what: &str) -> Child;
}

impl SpawnPiped for Command {
    fn spawn_piped(&mut self, what: &str) -> Child {
        self.stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("{what}: {e}"))
    }
}

/// Waits up to `limit` for `child` and asserts it succeeded (else the failure names `what`
/// and shows what it printed); returns what it printed.
pub fn succeeds_within(child: &mut Child, limit: Duration, what: &str) -> String {
    let (ok, out) = wait(child, limit);
    assert!(ok, "{what} failed:\n{out}");
    out
}

/// Waits for `child` with a deadline; kills it past the deadline.
pub fn wait(child: &mut Child, limit: Duration) -> (bool, String) {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        if let Ok(Some(status)) = child.try_wait() {
            let mut out = String::new();
            if let Some(mut s) = child.stdout.take() {
                let _ = std::io::Read::read_to_string(&mut s, &mut out);
            }
            if let Some(mut s) = child.stderr.take() {
                let _ = std::io::Read::read_to_string(&mut s, &mut out);
            }
            return (status.success(), out);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    let _ = child.wait();
    (false, format!("timed out after {limit:?}"))
}
