//! Signals to commands that write without a checkpoint, and to commands
//! that write several files: nothing half-written, nothing left behind
//! (docs/robustness.md; the checkpointed compressions: tests/interrupt.rs).

mod common;

use std::path::Path;

use common::cli::{finish, held, run, send};

/// SIGINT or SIGTERM to a command that writes without a checkpoint
/// (generate, convert, simulate, a compression still converting its capture
/// folder, a sweep) ends it with no output and no temporary file or folder
/// left, not even the output folders it made; a
/// compression exits 75 naming the command to run again. A later write
/// removes what a killed one left (an unlocked `.NAME.XXXXXX.tmp`).
#[test]
fn a_signal_leaves_no_temporary_file_behind() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let s = |n: &str| p(n).display().to_string();
    common::cli::simulate("chessboard4", &s("cap"), 4, 5);
    common::cli::simulate("chessboard4", &s("d.npy"), 8, 5);
    let (cap, g, c, sim, x) = (s("cap"), s("g.npy"), s("c.npy"), s("sim"), s("x.sssf"));
    let (d, sweep) = (s("d.npy"), s("sw/deep"));
    let cases: [(Vec<&str>, &str, &str, &str, i32); 4] = [
        (
            vec!["generate", "-o", &g, "--grid", "24", "--kernel", "9", "-q"],
            "g.npy",
            "write:g.npy",
            "-TERM",
            143,
        ),
        (
            vec!["convert", &cap, "-o", &c, "--kernel", "5", "-q"],
            "c.npy",
            "write:c.npy",
            "-INT",
            130,
        ),
        (
            vec![
                "simulate",
                "chessboard4",
                "-o",
                &sim,
                "--grid",
                "12",
                "--kernel",
                "5",
                "-q",
            ],
            "sim",
            "write:sim",
            "-TERM",
            143,
        ),
        (
            vec!["compress", &cap, "-o", &x, "--kernel", "5", "-q"],
            "x.sssf",
            "write:x.sssf.dataset.npy",
            "-TERM",
            75,
        ),
    ];
    for (args, output, point, signal, code) in &cases {
        let mark = p(&format!("{output}.pause"));
        let mut child = held(args, point, &mark);
        send(&mut child, signal);
        let done = finish(child, "a signalled write");
        let _ = std::fs::remove_file(&mark);
        let stderr = String::from_utf8_lossy(&done.stderr);
        assert_eq!(done.status.code(), Some(*code), "{args:?}: {stderr}");
        assert!(!p(output).exists(), "{args:?}: no output");
        let hidden: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with('.') || n.ends_with(".dataset.npy"))
            .collect();
        assert!(hidden.is_empty(), "{args:?}: left {hidden:?}");
        if *code == 75 {
            assert!(stderr.contains("run it again"), "{stderr}");
        }
    }
    // a sweep holds the signals (it is checkpointed): stopped in its pass,
    // it exits 75 and the folders it made hold its checkpoint alone
    let args = ["sweep", &d, "-o", &sweep, "-T", "1,2", "-P", "1", "-q"];
    let mark = p("sw.pause");
    let mut child = held(&args, "sweep:chunk#1", &mark);
    send(&mut child, "-TERM");
    std::fs::remove_file(&mark).unwrap();
    let done = finish(child, "a signalled sweep");
    assert_eq!(done.status.code(), Some(75), "{done:?}");
    let held_files: Vec<String> = std::fs::read_dir(p("sw/deep"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(held_files, ["sweep.ckpt"]);
    // and signalled while it writes its files, it finishes them
    let mut resume = args.to_vec();
    resume.push("--resume");
    let mut child = held(&resume, "write:sweep.csv", &mark);
    send(&mut child, "-TERM");
    std::fs::remove_file(&mark).unwrap();
    let done = finish(child, "a sweep signalled while writing");
    assert_eq!(done.status.code(), Some(0), "{done:?}");
    assert!(p("sw/deep/report.html").exists() && !p("sw/deep/sweep.ckpt").exists());
    let hidden: Vec<String> = std::fs::read_dir(p("sw/deep"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(hidden.is_empty(), "left {hidden:?}");
    // what a killed write left is removed by the next write of that file
    let stale = p(".g.npy.abcdef.tmp");
    std::fs::write(&stale, "a killed write's").unwrap();
    let out = run(&[
        "generate",
        "-o",
        &s("g.npy"),
        "--grid",
        "8",
        "--kernel",
        "5",
        "-q",
    ]);
    assert!(out.status.success());
    assert!(!stale.exists(), "the stale temporary file is removed");
}

/// A command's several files appear all or none: `export --force` over an
/// earlier export, stopped by SIGTERM while writing its files (after its
/// maps, before its last scene), leaves the earlier export byte for byte
/// and no temporary file.
#[test]
fn an_interrupted_export_leaves_the_earlier_one_whole() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("d.npy");
    let out = dir.path().join("exp");
    let (d, o) = (data.display().to_string(), out.display().to_string());
    let generated = run(&["generate", "-o", &d, "--grid", "12", "--kernel", "7", "-q"]);
    assert!(generated.status.success());
    let first = run(&["export", &d, "-o", &o, "--pixel-size", "0.5", "-q"]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let files = |dir: &Path| -> Vec<(String, Vec<u8>)> {
        let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .map(|p| {
                (
                    p.file_name().unwrap().to_string_lossy().into_owned(),
                    std::fs::read(&p).unwrap(),
                )
            })
            .collect();
        v.sort();
        v
    };
    let before = files(&out);
    let mark = dir.path().join("export.pause");
    let args = [
        "export",
        &d,
        "-o",
        &o,
        "--pixel-size",
        "0.25",
        "--force",
        "-q",
    ];
    let mut child = held(&args, "write:scene.py", &mark);
    send(&mut child, "-TERM");
    let done = finish(child, "a signalled export");
    let _ = std::fs::remove_file(&mark);
    assert_eq!(done.status.code(), Some(143));
    assert_eq!(files(&out), before, "the earlier export, whole");
}
