//! `--mem-budget` holds: a run's resident memory stays within it, and a
//! budget too small is refused with the size that is enough.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use common::cli::{BIN, Deadline, ok, run, s};

/// A field of /proc/PID/status in KiB (Linux), if the process is alive.
fn status_kib(pid: u32, key: &str) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = text.lines().find(|l| l.starts_with(key))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Runs `sssfactor ARGS`, sampling its anonymous resident memory every
/// 2 ms; returns the largest sample in bytes (a lower bound of the true
/// peak: the sampling may miss a brief one).
fn peak_anon_bytes(args: &[&str]) -> u64 {
    let mut child = Command::new(BIN)
        .args(args)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Deadline::new("a compression sampled for memory");
    let mut peak = 0;
    while child.try_wait().unwrap().is_none() {
        deadline.check(&mut child);
        peak = peak.max(status_kib(child.id(), "RssAnon:").unwrap_or(0));
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(child.wait().unwrap().success());
    peak * 1024
}

/// Under budgets below 512 MiB the binary makes mimalloc return freed
/// memory at once (src/main.rs): without that, gram reached 66 MiB of
/// anonymous memory under a 32 MiB budget (measured 2026-12-15,
/// docs/architecture.md), the allocator keeping freed block buffers the
/// budget does not count.
#[test]
fn a_compression_stays_within_its_budget() {
    if !Path::new("/proc/self/status").exists() {
        eprintln!("SKIPPED: no /proc to read resident memory from");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let data = s(&dir.path().join("d.npy"));
    // 42 MiB of input, more than the budget below
    ok(&run(&[
        "generate", "-o", &data, "--grid", "128x128", "--kernel", "15", "--layout", "veins", "-q",
    ]));
    // krylov needs 37 MiB here (it keeps the aligned means)
    let budget = 40u64 << 20;
    for (flag, value) in [
        ("--solver", "gram"),
        ("--solver", "krylov"),
        ("--solver", "subspace"),
        ("--solver", "rank1"),
        ("--method", "nmf"),
    ] {
        let out = s(&dir.path().join(format!("{value}.sssf")));
        let peak = peak_anon_bytes(&[
            "compress",
            &data,
            "-o",
            &out,
            "-T",
            "4",
            flag,
            value,
            "--max-iterations",
            "10",
            "--mem-budget",
            "40M",
            // the paper's model: the solvers' memory (the exit terms'
            // sample is refused below its size, see below)
            "--exit-terms",
            "0",
            "-q",
        ]);
        eprintln!(
            "{value}: peak RssAnon {:.1} MiB under a 40 MiB budget",
            peak as f64 / 1048576.0
        );
        assert!(
            peak <= budget,
            "{value}: {peak} bytes resident under a {budget}-byte budget"
        );
    }
}

#[test]
fn a_budget_too_small_is_refused_with_the_size_that_is_enough() {
    let dir = tempfile::tempdir().unwrap();
    let data = s(&dir.path().join("d.npy"));
    ok(&run(&[
        "generate", "-o", &data, "--grid", "24", "--kernel", "9", "-q",
    ]));
    let out = s(&dir.path().join("m.sssf"));
    let compress = |budget: &str| {
        run(&[
            "compress",
            &data,
            "-o",
            &out,
            "--solver",
            "gram",
            "--mem-budget",
            budget,
            "-q",
        ])
    };
    let r = compress("1M");
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(1), "{err}");
    assert!(
        err.contains("--mem-budget") && err.contains("too small"),
        "{err}"
    );
    assert!(!Path::new(&out).exists());
    // the size it names is enough
    let needed: u64 = (err.split("at least ").nth(1))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no size in: {err}"));
    ok(&compress(&needed.to_string()));
}
