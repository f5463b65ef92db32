//! An RMSE or PSNR target measures only the exit-term files it must
//! (docs/benchmarks.md, "Target runs: exit-term files measured only where
//! they decide"): a candidate whose projection puts it clearly on one side
//! of the target is judged by that prediction, and the file chosen is
//! measured once at the end: its header's RMSE and largest error are those
//! of its decoded values (computed here from the decoded array), it meets
//! the target, and the search made fewer measuring passes than fits.

mod common;

use std::path::Path;

use common::cli::{decoded, npy, ok, run, s};
use serde_json::Value;

/// `compress data -o file --json -q --force args…` and its JSON.
fn compress(data: &str, file: &str, args: &[&str]) -> Value {
    let mut all = vec!["compress", data, "-o", file, "-q", "--json", "--force"];
    all.extend_from_slice(args);
    ok(&run(&all))
}

#[test]
fn exit_term_files_are_measured_only_where_they_decide() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let data = s(&dir.join("v.npy"));
    common::cli::simulate("veined-marble", &data, 24, 9);
    let x = npy(&data);
    // a target that a small model with exit terms meets
    let probe = compress(&data, &s(&dir.join("p.sssf")), &["-T", "4", "-P", "2"]);
    let goal = 1.02 * probe["rmse"].as_f64().unwrap();
    for target in [
        vec!["--target-rmse".to_string(), goal.to_string()],
        vec![
            "--target-psnr".to_string(),
            (probe["psnr"].as_f64().unwrap() - 0.2).to_string(),
        ],
    ] {
        let chosen = s(&dir.join("t.sssf"));
        let mut args: Vec<&str> = vec!["--method", "tucker", "--no-correction", "-T", "12"];
        args.extend(target.iter().map(String::as_str));
        let out = compress(&data, &chosen, &args);
        let count = |key: &str| out[key].as_u64().unwrap();
        assert!(
            count("exit_terms") > 0,
            "{target:?}: no exit terms chosen: {out}"
        );
        let (fits, measured) = (count("exit_term_fits"), count("exit_fits_measured"));
        assert!(
            fits >= 2 && measured < fits,
            "{target:?}: {measured} of {fits} fits measured"
        );
        let d = decoded(&chosen, &s(&dir.join("t.npy")));
        // its figures measured, from the decoded values
        let rmse = common::rmse(&d, &x);
        let worst = d
            .iter()
            .zip(&x)
            .map(|(a, b)| (*a as f64 - *b as f64).abs())
            .fold(0.0, f64::max);
        let got = out["rmse"].as_f64().unwrap();
        assert!(
            (got - rmse).abs() <= 1e-6 * rmse,
            "{target:?}: {got} against {rmse}"
        );
        assert_eq!(out["max_abs_err"].as_f64().unwrap(), worst, "{target:?}");
        // its quantization record restated from the measured error: within
        // its budget, and its estimate of the unquantized error under it
        let model = sssfactor::model::Model::open(Path::new(&chosen)).unwrap();
        let q = model.header.quantization.as_ref().expect("quantized");
        assert!(q.added_mse_fraction <= q.budget, "{target:?}: {q:?}");
        let restated = (q.unquantized.rmse.powi(2) * (1.0 + q.added_mse_fraction)).sqrt();
        assert!((restated - rmse).abs() <= 1e-6 * rmse, "{target:?}: {q:?}");
        match target[0].as_str() {
            "--target-rmse" => assert!(rmse <= goal, "{rmse} against {goal}"),
            _ => {
                let peak = x.iter().fold(0.0f32, |a, b| a.max(*b)) as f64;
                let db: f64 = target[1].parse().unwrap();
                assert!(20.0 * (peak / rmse).log10() >= db - 1e-9, "{target:?}");
            }
        }
    }
}
