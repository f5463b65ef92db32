//! `compress --target-render-psnr DB [--scene SCENE]` against what it
//! claims: the written file's render, measured by `eval --render` from the
//! file, meets the target; no file of a grid of (T, P, S) built one by
//! one with `compress` meets it in fewer bytes (5% slack: the target's
//! candidates come from one factorization at the largest T); other scenes
//! are measured as named; an unreachable target is refused naming the
//! option, writing nothing.

mod common;

use common::cli::{ok, refused, run, s, usage_error};
use std::path::Path;

use serde_json::Value;

/// `eval FILE --against DATA --render SCENE --json`: the render's PSNR.
fn render_psnr(file: &Path, data: &str, scene: &str) -> f64 {
    let j = ok(&run(&[
        "eval",
        &s(file),
        "--against",
        data,
        "--render",
        scene,
        "--json",
        "-q",
    ]));
    let renders = j["renders"].as_array().expect("renders");
    assert_eq!(renders.len(), 1, "one scene named: {j}");
    renders[0]["psnr"].as_f64().unwrap()
}

/// `compress DATA -o FILE ARGS --json -q --force`: its summary.
fn compress(data: &str, file: &Path, args: &[&str]) -> Value {
    let mut all = vec!["compress", data, "-o", file.to_str().unwrap()];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--json", "-q", "--force"]);
    ok(&run(&all))
}

#[test]
fn render_targets_are_met_by_files_no_larger_than_a_grid_s() {
    let tmp = tempfile::tempdir().unwrap();
    let data = s(&tmp.path().join("v.npy"));
    common::cli::simulate("veined-marble", &data, 48, 15);
    let g = tmp.path().join("g.sssf");
    // (bytes, spot render PSNR) of each grid file
    let mut grid = Vec::new();
    for t in ["2", "4", "8", "15"] {
        for e in ["0", "8", "16"] {
            let j = compress(&data, &g, &["-T", t, "-P", "2", "--exit-terms", e]);
            let bytes = j["factored_bytes"].as_u64().unwrap();
            grid.push(((t, e), bytes, render_psnr(&g, &data, "spot")));
        }
    }
    let at = |t, e| grid.iter().find(|x| x.0 == (t, e)).unwrap();
    // exit terms are what make renders good: the premise of the target
    assert!(
        at("4", "8").2 > at("15", "0").2 + 3.0,
        "exit terms should raise the spot render: {grid:?}"
    );
    let file = tmp.path().join("t.sssf");
    for (t, e) in [("4", "8"), ("8", "16")] {
        let goal = at(t, e).2 - 0.01;
        let best = grid
            .iter()
            .filter(|x| x.2 >= goal)
            .map(|x| x.1)
            .min()
            .unwrap();
        let db = format!("{goal:.4}");
        let j = compress(
            &data,
            &file,
            &["--target-render-psnr", &db, "--method", "tucker"],
        );
        assert_eq!(j["target"]["option"], "--target-render-psnr");
        let measured = render_psnr(&file, &data, "spot");
        assert!(measured >= goal, "--target-render-psnr {db}: {measured} dB");
        let said = j["render"]["psnr"].as_f64().unwrap();
        assert!(
            (said - measured).abs() <= 1e-9 * measured.abs(),
            "the summary says {said} dB, eval measures {measured} dB"
        );
        let bytes = std::fs::metadata(&file).unwrap().len();
        assert_eq!(bytes, j["factored_bytes"].as_u64().unwrap());
        assert!(
            bytes as f64 <= 1.05 * best as f64,
            "--target-render-psnr {db}: {bytes} bytes, the grid meets it in {best}: {grid:?}"
        );
    }
}

#[test]
fn a_render_target_renders_the_scene_it_is_given() {
    let tmp = tempfile::tempdir().unwrap();
    let data = s(&tmp.path().join("v.npy"));
    common::cli::simulate("veined-marble", &data, 32, 11);
    let scene = tmp.path().join("spot.toml");
    common::cli::example_scene(&scene);
    let file = tmp.path().join("t.sssf");
    for (name, db) in [("uniform", 40.0), (scene.to_str().unwrap(), 38.0)] {
        let target = format!("{db}");
        let j = compress(
            &data,
            &file,
            &[
                "--target-render-psnr",
                &target,
                "--scene",
                name,
                "--method",
                "tucker",
                "-T",
                "8",
            ],
        );
        assert_eq!(j["render"]["scene"], name);
        let measured = render_psnr(&file, &data, name);
        assert!(measured >= db, "{name}: {measured} dB for a target of {db}");
    }
    // --scene only means something with a render target
    usage_error(
        &run(&["compress", &data, "-o", &s(&file), "--scene", "uniform"]),
        "--target-render-psnr",
    );
}

#[test]
fn an_unreachable_render_target_is_refused_naming_it() {
    let tmp = tempfile::tempdir().unwrap();
    let data = s(&tmp.path().join("v.npy"));
    common::cli::simulate("veined-marble", &data, 16, 7);
    let none = tmp.path().join("none.sssf");
    let out = run(&[
        "compress",
        &data,
        "-o",
        &s(&none),
        "--target-render-psnr",
        "300",
        "-T",
        "4",
        "-P",
        "2",
        "-q",
    ]);
    refused(&out, "--target-render-psnr");
    refused(&out, "render PSNR");
    assert!(!none.exists());
    let left: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
}
