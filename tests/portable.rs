//! The same binary on a CPU without AVX: the baseline clones of the
//! per-row kernels (lib/src/kernels.rs) give the bits of the wide clones
//! this machine runs. The binary runs under `qemu-x86_64 -cpu Nehalem`
//! (SSE4.2, no AVX, no FMA). Without qemu-x86_64 (Debian's `qemu-user`)
//! the test says so and skips; `SSSFACTOR_REQUIRE_QEMU=1`, which CI sets
//! where it installed it, makes that a failure.
//!
//! No run here takes a `--mem-budget` under 512M: the binary then re-executes
//! itself (src/main.rs), which would leave the emulator.

mod common;

use std::path::Path;
use std::process::Command;

use common::cli::{BIN, json_of, ok, run, s};
use serde_json::Value;

/// The emulated CPU: x86-64 with SSE up to 4.2 and nothing wider.
const OLD_CPU: &str = "Nehalem";

/// `sssfactor ARGS` on the emulated CPU.
fn emulated(qemu: &Path, args: &[&str]) -> std::process::Output {
    common::cli::output(Command::new(qemu).args(["-cpu", OLD_CPU, BIN]).args(args))
}

/// `value` without its timings (keys named `seconds`, anywhere).
fn untimed(mut value: Value) -> Value {
    match &mut value {
        Value::Object(map) => {
            map.remove("seconds");
            for v in map.values_mut() {
                *v = untimed(v.take());
            }
        }
        Value::Array(items) => {
            for v in items.iter_mut() {
                *v = untimed(v.take());
            }
        }
        _ => {}
    }
    value
}

fn kernels(version: &std::process::Output) -> String {
    let text = String::from_utf8_lossy(&version.stdout).into_owned();
    text.split("kernels: ")
        .nth(1)
        .and_then(|rest| rest.split(')').next())
        .unwrap_or_else(|| panic!("--version names no kernels: {text}"))
        .to_string()
}

#[test]
fn the_baseline_kernels_give_the_bits_of_the_wide_ones() {
    let Some(qemu) = common::on_path("qemu-x86_64") else {
        common::skips::skipped(
            "qemu",
            "the baseline kernels' bits (qemu-x86_64, Debian's qemu-user, is not installed)",
        );
        return;
    };
    let native = kernels(&run(&["--version"]));
    let old = kernels(&emulated(&qemu, &["--version"]));
    assert_eq!(old, "baseline", "the emulated CPU has no AVX");
    if native == "baseline" {
        eprintln!("SKIPPED: this CPU runs the baseline kernels itself: nothing to compare");
        return;
    }

    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("d.npy");
    ok(&run(&[
        "generate",
        "-o",
        &s(&data),
        "--grid",
        "24x24",
        "--kernel",
        "9",
        "--layout",
        "veins",
        "-q",
    ]));
    let path = |name: &str| s(&dir.path().join(name));
    let both = |args: &[&str], out: &str| -> (Vec<u8>, Vec<u8>) {
        let (here, there) = (path(&format!("native-{out}")), path(&format!("old-{out}")));
        ok(&run(&[args, &["-o", &here, "-q"]].concat()));
        ok(&emulated(&qemu, &[args, &["-o", &there, "-q"]].concat()));
        (
            std::fs::read(&here).unwrap(),
            std::fs::read(&there).unwrap(),
        )
    };

    let input = s(&data);
    let compress = |solver| ["compress", &input, "-T", "6", "-P", "3", "--solver", solver];

    // compression with the solver that uses only sssfactor's own kernels
    // (the alignment, the colour fit's QR, the error sums; no exit terms,
    // whose basis comes from faer's SVD): the same file
    let paper = [&compress("rank1")[..], &["--exit-terms", "0"]].concat();
    let (a, b) = both(&paper, "rank1.sssf");
    assert!(a == b, "rank1: the file differs on a CPU without AVX");

    // one model with exit terms, decoded, evaluated and rendered on either
    // CPU: the same values, bit for bit (reconstruction, colour evaluation,
    // exit terms, error sums). A 9-wide window on a 24-wide grid takes
    // every width of block the exit terms' kernel has.
    let model = path("native-exit.sssf");
    ok(&run(&[
        &compress("rank1")[..],
        &["--exit-terms", "4", "-o", &model, "-q"],
    ]
    .concat()));
    let (a, b) = both(&["decode", &model], "decoded.npy");
    assert!(a == b, "decode differs on a CPU without AVX");
    let eval = ["eval", &model, "--against", &s(&data), "--json"];
    let here = untimed(json_of(&run(&eval)));
    let there = untimed(json_of(&emulated(&qemu, &eval)));
    assert_eq!(here, there, "eval differs on a CPU without AVX");
    let scene = dir.path().join("scene.toml");
    common::cli::example_scene(&scene);
    let (a, b) = both(&["render", &s(&scene), "--material", &model], "render.exr");
    assert!(a == b, "the render differs on a CPU without AVX");

    // the solvers built on faer's dense kernels (which fuse multiply-adds
    // where the CPU has FMA): equal but for the last bits, as documented
    both(&compress("gram"), "gram.sssf");
    let rmse = |file: &str| {
        let e = json_of(&run(&[
            "eval",
            &path(file),
            "--against",
            &s(&data),
            "--json",
        ]));
        e["rmse"].as_f64().unwrap()
    };
    let (here, there) = (rmse("native-gram.sssf"), rmse("old-gram.sssf"));
    assert!(
        (here - there).abs() <= 1e-9 * here,
        "gram: RMSE {here:e} here, {there:e} on a CPU without AVX"
    );
}
