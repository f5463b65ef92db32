//! Running the binary from a test: its output, its JSON, its refusals.

use std::path::Path;
use std::process::{Child, Command, Output};
use std::time::{Duration, Instant};

use serde_json::Value;

pub const BIN: &str = env!("CARGO_BIN_EXE_sssfactor");

/// Runs `sssfactor ARGS`.
pub fn run(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .output()
        .expect("the binary runs")
}

/// Asserts success (showing stderr if not); the JSON printed, or null.
pub fn ok(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or(Value::Null)
}

/// Asserts success (showing stderr if not); the JSON printed, which must
/// be JSON.
pub fn json_of(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is JSON")
}

/// `sssfactor generate -o PATH --grid GRID --kernel KERNEL -q`, asserted
/// to succeed.
pub fn generate(path: &Path, grid: &str, kernel: &str) {
    let p = path.to_str().unwrap();
    ok(&run(&[
        "generate", "-o", p, "--grid", grid, "--kernel", kernel, "-q",
    ]));
}

/// Asserts exit status 1 with `needle` in the message.
pub fn refused(out: &Output, needle: &str) {
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(needle), "{needle:?} not in: {err}");
}

/// Asserts exit status 2 (a usage error, refused by the parser) with
/// `needle` in the message.
pub fn usage_error(out: &Output, needle: &str) {
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(needle), "{needle:?} not in: {err}");
}

/// A path as a command-line argument.
pub fn s(p: &Path) -> String {
    p.display().to_string()
}

/// `sssfactor eval MODEL --against DATA --json -q`, asserted to succeed: its
/// JSON.
pub fn eval_json(model: &Path, data: &str) -> Value {
    ok(&run(&[
        "eval",
        &s(model),
        "--against",
        data,
        "--json",
        "-q",
    ]))
}

/// `sssfactor simulate PRESET -o OUT --grid GRID --kernel KERNEL -q`,
/// asserted to succeed.
pub fn simulate(preset: &str, out: &str, grid: usize, kernel: usize) {
    let (g, k) = (grid.to_string(), kernel.to_string());
    ok(&run(&[
        "simulate", preset, "-o", out, "--grid", &g, "--kernel", &k, "-q",
    ]));
}

/// `render --example`'s scene, written to `path`.
pub fn example_scene(path: &Path) {
    let out = run(&["render", "--example"]);
    assert!(out.status.success(), "render --example failed");
    std::fs::write(path, &out.stdout).unwrap();
}

/// How long a test waits on a child process before it gives up.
pub const PATIENCE: Duration = Duration::from_secs(180);

/// A bound on a test's wait for a child: `check` kills the child and fails
/// the test once [`PATIENCE`] has passed, so no wait can hang the suite.
pub struct Deadline {
    start: Instant,
    what: &'static str,
}

impl Deadline {
    pub fn new(what: &'static str) -> Self {
        Deadline {
            start: Instant::now(),
            what,
        }
    }

    pub fn check(&self, child: &mut Child) {
        if self.start.elapsed() > PATIENCE {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{}: nothing happened in {PATIENCE:?}", self.what);
        }
    }
}
