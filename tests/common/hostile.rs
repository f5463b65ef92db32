//! What the hostile-input tests share: a run measured for its exit status,
//! message and peak memory, a folder's snapshot, and a fixture of inputs.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use super::cli::{BIN, PATIENCE, ok, run, s};

/// What a run of the binary did: exit status, stdout and stderr, and its
/// peak resident memory (the kernel's high-water mark, from wait4).
pub struct Measured {
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
    pub peak_bytes: u64,
}

/// Runs `sssfactor ARGS`, waiting at most PATIENCE.
pub fn measured(args: &[&str]) -> Measured {
    measured_command(Command::new(BIN).args(args))
}

/// Runs `cmd` (stdout and stderr captured), waiting at most PATIENCE.
// reaped by wait4 below (which also gives its peak memory), not Child::wait
#[allow(clippy::zombie_processes)]
pub fn measured_command(cmd: &mut Command) -> Measured {
    let child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id() as libc::pid_t;
    let drain = |mut pipe: Box<dyn std::io::Read + Send>| {
        std::thread::spawn(move || {
            let mut text = Vec::new();
            pipe.read_to_end(&mut text).unwrap();
            String::from_utf8_lossy(&text).into_owned()
        })
    };
    let stdout = drain(Box::new(child.stdout.unwrap()));
    let stderr = drain(Box::new(child.stderr.unwrap()));
    let start = Instant::now();
    let (status, usage) = loop {
        let mut status = 0;
        #[allow(unsafe_code)]
        // SAFETY: rusage is plain data, written by the kernel
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        #[allow(unsafe_code)]
        // SAFETY: pid is our child, not yet reaped; the pointers are valid
        let got = unsafe { libc::wait4(pid, &mut status, libc::WNOHANG, &mut usage) };
        assert!(got >= 0, "wait4 failed");
        if got == pid {
            break (status, usage);
        }
        if start.elapsed() > PATIENCE {
            #[allow(unsafe_code)]
            // SAFETY: signalling our own child
            unsafe {
                libc::kill(pid, libc::SIGKILL)
            };
            panic!("{cmd:?} ran past {PATIENCE:?}");
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    Measured {
        code: libc::WIFEXITED(status).then(|| libc::WEXITSTATUS(status)),
        stdout: stdout.join().unwrap(),
        stderr: stderr.join().unwrap(),
        peak_bytes: usage.ru_maxrss as u64 * 1024,
    }
}

pub const MOST: u64 = 300 << 20;

/// Asserts a refusal: `code`, every needle in the message, no panic, and
/// peak memory under 300 MiB.
pub fn refused_within(m: &Measured, code: i32, needles: &[&str]) {
    assert_eq!(m.code, Some(code), "{}", m.stderr);
    for n in needles {
        assert!(m.stderr.contains(n), "{n:?} not in: {}", m.stderr);
    }
    assert!(!m.stderr.contains("panicked"), "{}", m.stderr);
    assert!(
        m.peak_bytes < MOST,
        "{} MiB peak: {}",
        m.peak_bytes >> 20,
        m.stderr
    );
}

/// Every file under `dir` with its bytes, to compare before and after.
pub fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            let meta = std::fs::symlink_metadata(&p).unwrap();
            if meta.is_dir() {
                stack.push(p);
            } else if meta.is_file() {
                out.push((p.clone(), std::fs::read(&p).unwrap()));
            } else {
                out.push((p, Vec::new()));
            }
        }
    }
    out.sort();
    out
}

pub struct Fixture {
    pub dir: tempfile::TempDir,
}

impl Fixture {
    pub fn new() -> Self {
        let f = Fixture {
            dir: tempfile::tempdir().unwrap(),
        };
        ok(&run(&[
            "generate",
            "-o",
            &f.p("d.npy"),
            "--grid",
            "8",
            "--kernel",
            "5",
            "-q",
        ]));
        ok(&run(&[
            "compress",
            &f.p("d.npy"),
            "-o",
            &f.p("m.sssf"),
            "-T",
            "2",
            "-P",
            "1",
            "-q",
        ]));
        super::cli::example_scene(&f.path("spot.toml"));
        std::os::unix::fs::symlink("d.npy", f.path("link.npy")).unwrap();
        // the inputs again under names an output of another kind may have
        for (input, alias) in [
            ("d.npy", "d-as.sssf"),
            ("d.npy", "d-as.png"),
            ("m.sssf", "m-as.npy"),
            ("m.sssf", "m-as.exr"),
            ("spot.toml", "spot-as.exr"),
        ] {
            std::fs::hard_link(f.path(input), f.path(alias)).unwrap();
        }
        std::os::unix::fs::symlink("d.npy", f.path("d-link-as.sssf")).unwrap();
        f
    }
    /// A 4 x 4-light chessboard capture folder, `cap`, in the fixture.
    pub fn capture(&self) -> PathBuf {
        let cap = self.path("cap");
        super::cli::simulate("chessboard4", &s(&cap), 4, 5);
        cap
    }
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }
    pub fn p(&self, name: &str) -> String {
        s(&self.path(name))
    }
}
