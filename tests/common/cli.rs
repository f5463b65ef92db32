//! Running the binary from a test: its output, its JSON, its refusals.

use std::io::Read;
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

pub const BIN: &str = env!("CARGO_BIN_EXE_sssfactor");

/// Runs `sssfactor ARGS`, waiting at most [`PATIENCE`].
pub fn run(args: &[&str]) -> Output {
    output(Command::new(BIN).args(args))
}

/// Runs `cmd` to its end as [`Command::output`] does (stdout and stderr
/// captured), but failing the test if it takes longer than [`PATIENCE`].
pub fn output(cmd: &mut Command) -> Output {
    let child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the program starts");
    finish(child, "a child process")
}

/// Waits for `child` to end, reading whatever of its stdout and stderr is
/// piped, for at most [`PATIENCE`] (then kills it and fails the test,
/// naming `what`).
pub fn finish(mut child: Child, what: &'static str) -> Output {
    fn drain(pipe: Option<impl Read + Send + 'static>) -> std::thread::JoinHandle<Vec<u8>> {
        std::thread::spawn(move || {
            let mut bytes = Vec::new();
            if let Some(mut p) = pipe {
                let _ = p.read_to_end(&mut bytes);
            }
            bytes
        })
    }
    let (stdout, stderr) = (drain(child.stdout.take()), drain(child.stderr.take()));
    let deadline = Deadline::new(what);
    let status = loop {
        if let Some(status) = child.try_wait().expect("the child can be waited on") {
            break status;
        }
        deadline.check(&mut child);
        std::thread::sleep(Duration::from_millis(2));
    };
    Output {
        status,
        stdout: stdout.join().expect("stdout is read"),
        stderr: stderr.join().expect("stderr is read"),
    }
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

/// The values of the `.npy` file at `path`.
pub fn npy(path: &str) -> Vec<f32> {
    super::read_all(&sssfactor::dataset::NpyDataset::open(Path::new(path)).unwrap())
}

/// `sssfactor decode FILE -o OUT -q --force`, asserted to succeed: the
/// decoded values.
pub fn decoded(file: &str, out: &str) -> Vec<f32> {
    ok(&run(&["decode", file, "-o", out, "-q", "--force"]));
    npy(out)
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

/// Starts `sssfactor ARGS` to be held at `point` (see lib/src/pause.rs);
/// returns once the run waits there. Removing `mark` lets it go on.
/// Fails the test, with the run's stderr, if the run ends first.
pub fn held(args: &[&str], point: &str, mark: &Path) -> Child {
    // a mark left by an earlier held run (killed while held) is not this one's
    match std::fs::remove_file(mark) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => panic!("{}: {e}", mark.display()),
        _ => {}
    }
    let mut child = Command::new(BIN)
        .args(args)
        .env("SSSFACTOR_PAUSE_AT", point)
        .env("SSSFACTOR_PAUSE_MARK", mark)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary starts");
    let deadline = Deadline::new("waiting for a run to reach its pause point");
    while !mark.exists() {
        if child
            .try_wait()
            .expect("the child can be waited on")
            .is_some()
        {
            let out = finish(child, "a run that ended");
            panic!(
                "the run ended ({}) before reaching {point}: {}",
                out.status,
                String::from_utf8_lossy(&out.stderr)
            );
        }
        deadline.check(&mut child);
        std::thread::sleep(Duration::from_millis(1));
    }
    child
}

/// Sends `signal` (`-INT`, `-TERM`, ...) to `child` and waits until the
/// process has taken it (it is no longer pending in /proc), so that a
/// second signal of the same kind is a second one, not merged with it.
pub fn send(child: &mut Child, signal: &str) {
    let number: u32 = match signal {
        "-INT" => 2,
        "-TERM" => 15,
        _ => panic!("no signal number for {signal}"),
    };
    let sent = output(Command::new("kill").args([signal, &child.id().to_string()]));
    assert!(sent.status.success(), "kill {signal} failed");
    let status = format!("/proc/{}/status", child.id());
    let pending = |text: &str, key: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|mask| u64::from_str_radix(mask.trim(), 16).ok())
            .is_some_and(|mask| mask & (1 << (number - 1)) != 0)
    };
    let deadline = Deadline::new("waiting for a signal to be taken");
    loop {
        let Ok(text) = std::fs::read_to_string(&status) else {
            return; // the process has ended
        };
        if !pending(&text, "SigPnd:") && !pending(&text, "ShdPnd:") {
            return;
        }
        deadline.check(child);
        std::thread::sleep(Duration::from_millis(1));
    }
}
