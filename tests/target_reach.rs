//! An error target past twice what the paper's model reaches is searched
//! for with exit terms where their forecast says they may reach it
//! (lib/src/pipeline/target/exit.rs, `choice`), and refused at once,
//! naming the forecast, where it says they cannot (with `--no-correction`:
//! a correction layer meets both, tests/max_abs_error.rs).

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
