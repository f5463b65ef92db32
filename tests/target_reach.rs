//! An error target past twice what the paper's model reaches is searched
//! for with exit terms where their forecast says they may reach it
//! (lib/src/pipeline/target/exit.rs, `choice`), and refused at once,
//! naming the forecast, where it says they cannot (with `--no-correction`:
//! a correction layer meets both, tests/max_abs_error.rs); a target within
//! 2× of it is searched as far as the forecast says exit terms reach.

mod common;

use common::cli::{eval_json, ok, refused, run, s, simulate};

#[test]
fn a_target_past_twice_the_paper_s_reach_is_searched_by_its_forecast() {
    let tmp = tempfile::tempdir().unwrap();
    let data = s(&tmp.path().join("c8.npy"));
    simulate("chessboard8", &data, 32, 11);
    let compress = |out: &str, extra: &[&str]| {
        let mut args = vec![
            "compress", &data, "-o", out, "-T", "8", "-P", "2", "--json", "-q",
        ];
        args.extend_from_slice(extra);
        run(&args)
    };
    // the paper's most accurate file here, T = 8, P = 2, measured
    let paper = s(&tmp.path().join("paper.sssf"));
    let p = ok(&compress(&paper, &["--exit-terms", "0"]));
    let paper_rmse = eval_json(std::path::Path::new(&paper), &data)["rmse"]
        .as_f64()
        .unwrap();
    assert!(p["rmse"].as_f64().unwrap() > 0.0);
    // a target 2.05x under it: the paper's model does not meet it, and it
    // is past the 2x that exit terms close on the presets' usual targets
    let target = paper_rmse / 2.05;
    let file = s(&tmp.path().join("t.sssf"));
    let t = ok(&compress(
        &file,
        &[
            "--method",
            "tucker",
            "--no-correction",
            "--target-rmse",
            &format!("{target:e}"),
        ],
    ));
    let got = eval_json(std::path::Path::new(&file), &data)["rmse"]
        .as_f64()
        .unwrap();
    assert!(got <= target, "{got} over the target {target}");
    let terms = t["exit_terms"].as_u64().unwrap();
    assert!(terms > 0, "{t}");
    // the header says what eval measured
    let header = t["rmse"].as_f64().unwrap();
    assert!(
        (header - got).abs() <= 1e-6 * got,
        "header {header}, eval {got}"
    );
    // far past what 64 exit terms reach: refused at once, saying the
    // forecast, and nothing written
    let far = s(&tmp.path().join("far.sssf"));
    let r = compress(
        &far,
        &[
            "--method",
            "tucker",
            "--no-correction",
            "--target-rmse",
            &format!("{:e}", paper_rmse / 5.0),
        ],
    );
    refused(
        &r,
        "exit terms were not tried: with 64 of them the most accurate candidate is forecast at RMSE about",
    );
    assert!(!std::path::Path::new(&far).exists());
}

#[test]
fn a_target_within_twice_the_paper_s_reach_searches_as_far_as_exit_terms_reach() {
    let tmp = tempfile::tempdir().unwrap();
    let data = s(&tmp.path().join("c4.npy"));
    simulate("chessboard4", &data, 48, 15);
    let rmse_of = |file: &str| {
        eval_json(std::path::Path::new(file), &data)["rmse"]
            .as_f64()
            .unwrap()
    };
    let compress = |out: &str, extra: &[&str]| {
        let mut args = vec!["compress", &data, "-o", out, "--json", "-q", "--force"];
        args.extend_from_slice(extra);
        ok(&run(&args));
        std::fs::metadata(out).unwrap().len()
    };
    // the paper's most accurate candidate of a search, measured
    let most = s(&tmp.path().join("most.sssf"));
    compress(
        &most,
        &[
            "-T",
            "40",
            "-P",
            "7",
            "--exit-terms",
            "0",
            "--quantize",
            "off",
        ],
    );
    // within the 2x exit terms close on the presets' usual targets, so the
    // fixed gain alone would search only the candidates within 2x of it:
    // here the most accurate one alone (2026-12-24: a 443 KB file of
    // T = 40, P = 7 and 16 exit terms)
    let target = rmse_of(&most) / 1.95;
    // a file of fewer colour coefficients with more exit terms meets it
    let grid = s(&tmp.path().join("grid.sssf"));
    let grid_bytes = compress(&grid, &["-T", "40", "-P", "4", "--exit-terms", "24"]);
    assert!(rmse_of(&grid) <= target, "the grid file misses {target:e}");
    let file = s(&tmp.path().join("t.sssf"));
    let rmse = format!("{target:e}");
    let args = [
        "--method",
        "tucker",
        "--no-correction",
        "--target-rmse",
        &rmse,
    ];
    let bytes = compress(&file, &args);
    let got = rmse_of(&file);
    assert!(got <= target, "{got:e} over the target {target:e}");
    assert!(
        bytes as f64 <= 1.05 * grid_bytes as f64,
        "--target-rmse {rmse}: {bytes} bytes, T 40 P 4 S 24 meets it in {grid_bytes}"
    );
}
