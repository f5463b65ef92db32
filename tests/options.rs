//! Options and behaviours the documentation promises, driven end to end:
//! shifts, checkpoint paths, resume without a checkpoint, stopped solvers,
//! non-finite values, .npy header versions, stdout that cannot be written,
//! the demo, and help that leads with what a newcomer needs.

mod common;

use std::path::Path;

use common::cli::{generate, json_of, run as sssfactor};
use serde_json::Value;

#[test]
fn a_full_stdout_is_an_error_and_a_closed_pipe_ends_quietly() {
    use std::process::{Command, Stdio};
    let full = || Stdio::from(std::fs::File::create("/dev/full").unwrap());
    for args in [
        &["simulate", "--list"][..],
        &["render", "--example"],
        &["simulate", "--print", "marble"],
    ] {
        let child = Command::new(common::cli::BIN)
            .args(args)
            .stdout(full())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let out = common::cli::finish(child, "a run writing to /dev/full");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.contains("<stdout>") && !err.contains("panicked"),
            "{err}"
        );
    }
    // the reader closes its end at once: the write fails with EPIPE (or
    // lands in the pipe's buffer first); either way no panic, status 0
    let mut child = Command::new(common::cli::BIN)
        .args(["simulate", "--print", "veined-marble"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = common::cli::finish(child, "a run whose reader left");
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `sssfactor compress DATA -o OUT ARGS --json -q`, asserted to succeed.
fn compress_json(data: &Path, out: &Path, args: &[&str]) -> Value {
    let (d, o) = (data.to_str().unwrap(), out.to_str().unwrap());
    let mut all = vec!["compress", d, "-o", o, "--json", "-q"];
    all.extend_from_slice(args);
    json_of(&sssfactor(&all))
}

#[test]
fn documented_options_work_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name);
    let npy = p("d.npy");
    generate(&npy, "16x12", "7");
    // --shift linear: recorded, and as accurate as its alignment allows
    let lin = compress_json(&npy, &p("lin.sssf"), &["--shift", "linear", "-T", "4"]);
    let two = compress_json(&npy, &p("2d.sssf"), &["-T", "4"]);
    let i = json_of(&sssfactor(&[
        "inspect",
        p("lin.sssf").to_str().unwrap(),
        "--json",
    ]));
    assert_eq!(i["shift"], "linear");
    let (l, t) = (lin["rmse"].as_f64().unwrap(), two["rmse"].as_f64().unwrap());
    assert!(
        l.is_finite() && l > 0.0 && l < 10.0 * t,
        "linear {l}, 2d {t}"
    );
    // --checkpoint PATH: written there (every unit), removed on success
    let ck = p("my.ckpt");
    let c = compress_json(
        &npy,
        &p("ck.sssf"),
        &[
            "--checkpoint",
            ck.to_str().unwrap(),
            "--checkpoint-every",
            "0",
            "--mem-budget",
            "16M",
        ],
    );
    assert_eq!(c["checkpoint"].as_str(), ck.to_str());
    assert!(c["checkpoints_written"].as_u64().unwrap() >= 2, "{c}");
    assert!(!ck.exists() && !p("ck.sssf.ckpt").exists());
    // --no-checkpoint: none, whatever the interval
    let c = compress_json(
        &npy,
        &p("no.sssf"),
        &["--no-checkpoint", "--checkpoint-every", "0"],
    );
    assert_eq!(c["checkpoint"], Value::Null);
    assert_eq!(c["checkpoints_written"], 0);
    // all three give the file of a plain run
    let plain = std::fs::read(p("2d.sssf")).unwrap();
    let c4 = compress_json(&npy, &p("plain15.sssf"), &[]);
    assert_eq!(c4["T"], 15);
    assert_eq!(
        std::fs::read(p("ck.sssf")).unwrap(),
        std::fs::read(p("plain15.sssf")).unwrap()
    );
    assert_eq!(
        std::fs::read(p("no.sssf")).unwrap(),
        std::fs::read(p("plain15.sssf")).unwrap()
    );
    // --resume without a checkpoint: a note, and the plain run's file
    let r = sssfactor(&[
        "compress",
        npy.to_str().unwrap(),
        "-o",
        p("r.sssf").to_str().unwrap(),
        "-T",
        "4",
        "--resume",
        "-q",
    ]);
    assert!(r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("no checkpoint at"));
    assert_eq!(std::fs::read(p("r.sssf")).unwrap(), plain);
    // rank1 stopped by --max-iterations says so, in JSON and text
    let args = ["--solver", "rank1", "-T", "3", "--max-iterations", "1"];
    let c = compress_json(&npy, &p("r1.sssf"), &args);
    assert_eq!(c["all_terms_converged"], false, "{c}");
    assert!(
        c["terms"]
            .as_array()
            .unwrap()
            .iter()
            .all(|t| t["converged"] == false)
    );
    let r1t = p("r1t.sssf");
    let mut text_args = vec![
        "compress",
        npy.to_str().unwrap(),
        "-o",
        r1t.to_str().unwrap(),
    ];
    text_args.extend_from_slice(&args);
    let out = sssfactor(&text_args);
    assert!(String::from_utf8_lossy(&out.stdout).contains("stopped at --max-iterations 1"));
}

#[test]
fn nonfinite_zero_and_npy_versions_on_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name);
    let dims = [4, 3, 3, 3, 2];
    let n: usize = dims.iter().product();
    let values: Vec<f32> = (0..n).map(|i| 1.0 / (1.0 + (i % 17) as f32)).collect();
    let bytes = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    // the same data under .npy format versions 1.0, 2.0 and 3.0
    let mut files = Vec::new();
    for version in [1u8, 2, 3] {
        let path = p(&format!("v{version}.npy"));
        common::write_raw_npy_version(&path, version, "<f4", dims, &bytes(&values));
        let out = p(&format!("v{version}.sssf"));
        compress_json(&path, &out, &["-T", "2", "-P", "1"]);
        // the same model (the header's input fingerprint differs: its
        // headers do)
        let m = sssfactor::model::Model::open(&out).unwrap();
        files.push((m.f, m.g, m.h, m.beta, m.row_max, m.row_shift, m.header.fit));
    }
    assert!(files[0] == files[1], "a 2.0 header reads as 1.0's");
    assert!(files[0] == files[2], "a 3.0 header reads as 1.0's");
    // a NaN and an infinity: refused naming the row, or read as 0 and counted
    let mut bad = values.clone();
    bad[5] = f32::NAN;
    bad[40] = f32::INFINITY;
    let path = p("bad.npy");
    common::write_raw_npy(&path, "<f4", dims, &bytes(&bad));
    let r = sssfactor(&[
        "compress",
        path.to_str().unwrap(),
        "-o",
        p("x.sssf").to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(1));
    let said = String::from_utf8_lossy(&r.stderr);
    assert!(said.contains("NaN value at row (iy=0, ix=0)"), "{said}");
    // ... and says what to do about it
    assert!(said.contains("--nonfinite zero"), "{said}");
    let c = compress_json(
        &path,
        &p("z.sssf"),
        &["--nonfinite", "zero", "-T", "2", "-P", "1"],
    );
    assert_eq!(c["nonfinite_replaced"], 2, "{c}");
    // ... exactly as if those values were 0
    bad[5] = 0.0;
    bad[40] = 0.0;
    let zeroed = p("zeroed.npy");
    common::write_raw_npy(&zeroed, "<f4", dims, &bytes(&bad));
    compress_json(&zeroed, &p("zeroed.sssf"), &["-T", "2", "-P", "1"]);
    let model = |name: &str| {
        let m = sssfactor::model::Model::open(&p(name)).unwrap();
        (m.f, m.g, m.h, m.beta, m.row_max, m.row_shift)
    };
    assert!(
        model("z.sssf") == model("zeroed.sssf"),
        "zero is not what was read"
    );
}

#[test]
fn demo_writes_its_table_files_and_renders() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let r = sssfactor(&["demo", "-o", out.to_str().unwrap(), "-q"]);
    let text = String::from_utf8_lossy(&r.stdout);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    // one table row per (T, P), RMSE falling as the model grows
    // each row: T, P, S, bytes, ratio, RMSE, PSNR, spot dB, ...
    let rows: Vec<Vec<f64>> = [(1, 1, 0), (4, 2, 0), (15, 4, 0), (15, 2, 8)]
        .iter()
        .map(|(t, p, e)| {
            let row = (text.lines())
                .find(|l| {
                    l.split_whitespace()
                        .take(3)
                        .eq([t.to_string(), p.to_string(), e.to_string()])
                })
                .unwrap_or_else(|| panic!("no row for T = {t}, P = {p}, S = {e}: {text}"));
            row.split_whitespace().map(|x| x.parse().unwrap()).collect()
        })
        .collect();
    let rmse: Vec<f64> = rows.iter().map(|r| r[5]).collect();
    assert!(rmse.windows(2).all(|w| w[1] < w[0]), "{rmse:?}");
    // the default (last) renders sharper than the paper's T = 15, P = 4
    let (paper, default) = (rows[2][7], rows[3][7]);
    assert!(
        default > paper + 3.0,
        "spot dB: the default {default}, T = 15, P = 4 {paper}"
    );
    for f in [
        "demo.npy",
        "demo-T1-P1.sssf",
        "demo-T15-P4.sssf",
        "demo-T15-P2-S8.sssf",
        "spot.toml",
        "render-reference.exr",
        "render-reference.png",
        "render-T15-P2-S8.png",
        "render-diff.png",
        "report.html",
    ] {
        assert!(out.join(f).is_file(), "demo did not write {f}");
    }
    assert!(text.contains("PSNR") && text.contains("render-diff.png"));
}

#[test]
fn help_leads_with_the_essentials_and_says_only_what_applies() {
    let help = |cmd: &str| {
        let out = sssfactor(&[cmd, "--help"]);
        assert!(out.status.success(), "{cmd} --help");
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let compress = help("compress");
    let at = |flag: &str| {
        compress
            .find(flag)
            .unwrap_or_else(|| panic!("compress --help has no {flag}"))
    };
    // the output and the model come before the input's layout, the
    // solver, checkpoints and the baselines
    for essential in [
        "--output",
        "--terms",
        "--degree",
        "--exit-terms",
        "--quantize",
    ] {
        for detail in [
            "--layout",
            "--nonfinite",
            "--on-bad-image",
            "--solver",
            "--resume",
        ] {
            assert!(
                at(essential) < at(detail),
                "compress --help lists {detail} before {essential}"
            );
        }
    }
    // exit status 75 belongs to what keeps a checkpoint
    assert!(compress.contains("75"));
    for cmd in ["inspect", "decode", "compare", "eval", "albedo"] {
        let h = help(cmd);
        assert!(!h.contains("75"), "{cmd} --help mentions status 75:\n{h}");
        assert!(h.contains("Exit status"), "{cmd} --help has no exit status");
    }
    // every --json says what it prints
    for cmd in ["inspect", "decode"] {
        let h = help(cmd);
        let line = h.lines().position(|l| l.contains("--json")).unwrap();
        let lines: Vec<&str> = h.lines().collect();
        let text = format!("{} {}", lines[line], lines.get(line + 1).unwrap_or(&""));
        assert!(
            text.split("--json").nth(1).unwrap().trim().len() > 10,
            "{cmd}: --json has no description: {text}"
        );
    }
    // only compress builds a model beside its row blocks
    for cmd in ["simulate", "render", "convert"] {
        let h = help(cmd);
        assert!(!h.contains("plus the model being"), "{cmd}: {h}");
    }
}

#[test]
fn a_capture_folder_without_a_window_says_kernel_is_needed() {
    let dir = tempfile::tempdir().unwrap();
    let capture = dir.path().join("cap");
    common::cli::simulate("chessboard4", capture.to_str().unwrap(), 8, 5);
    let target = dir.path().join("c.sssf");
    let r = sssfactor(&[
        "compress",
        capture.to_str().unwrap(),
        "-o",
        target.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(1));
    let said = String::from_utf8_lossy(&r.stderr);
    assert!(
        said.contains("--kernel is needed") && said.contains("capture folder"),
        "{said}"
    );
    assert!(!said.contains("invalid"), "{said}");
    assert!(!target.exists());
    // convert reads only capture folders: clap asks for the option
    let r = sssfactor(&["convert", capture.to_str().unwrap(), "-o", "c.npy"]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("--kernel <K>"));
}
