//! `compress --max-bytes B` (docs/guarantees.md, "The target modes"): the
//! most accurate file within B, judged here on the decoded arrays. Its
//! search (and an error target's) reaches files of fewer colour
//! coefficients with exit terms, and
//! a correction layer where that is more accurate than every model file;
//! the layer's bound holds on every decoded value.

mod common;

use std::path::Path;

use common::cli::{ok, run, s};
use common::*;
use serde_json::Value;
use sssfactor::dataset::NpyDataset;

fn npy(path: &Path) -> Vec<f32> {
    read_all(&NpyDataset::open(path).unwrap())
}

/// A file written with `args`, measured on its decoded values: its bytes
/// on disk, the RMSE and the largest |decoded − data| against `data`, and
/// the run's JSON.
struct Measured {
    bytes: u64,
    rmse: f64,
    worst: f64,
    json: Value,
}

fn measured(dir: &Path, data: &str, x: &[f32], name: &str, args: &[&str]) -> Measured {
    let file = s(&dir.join(format!("{name}.sssf")));
    let decoded = s(&dir.join(format!("{name}.npy")));
    let mut all = vec!["compress", data, "-o", &file, "-q", "--json", "--force"];
    all.extend_from_slice(args);
    let json = ok(&run(&all));
    ok(&run(&["decode", &file, "-o", &decoded, "-q", "--force"]));
    let d = npy(Path::new(&decoded));
    let worst = d
        .iter()
        .zip(x)
        .map(|(a, b)| (*a as f64 - *b as f64).abs())
        .fold(0.0, f64::max);
    Measured {
        bytes: std::fs::metadata(&file).unwrap().len(),
        rmse: rmse(&d, x),
        worst,
        json,
    }
}

#[test]
fn a_size_target_is_as_accurate_as_fewer_colour_coefficients_with_exit_terms() {
    let tmp = tempfile::tempdir().unwrap();
    let data = s(&tmp.path().join("v.npy"));
    common::cli::simulate("veined-marble", &data, 64, 21);
    let x = npy(Path::new(&data));
    // files of P = 1 and P = 2 with a few Tucker terms and exit terms:
    // the sizes where a size target weighs colour coefficients against
    // exit terms (within 40 000 bytes here, T = 2 with P = 2 leaves no room
    // for an exit term; with P = 1 for eight)
    let mut grid = Vec::new();
    for (t, p, e) in [
        ("2", "1", "8"),
        ("3", "1", "6"),
        ("2", "2", "0"),
        ("2", "2", "4"),
        ("1", "2", "8"),
    ] {
        let args = ["-T", t, "-P", p, "--exit-terms", e];
        let m = measured(tmp.path(), &data, &x, "g", &args);
        grid.push(((t, p, e), m.bytes, m.rmse));
    }
    let mut lower_p = 0;
    for (t, p, e) in [("2", "1", "8"), ("3", "1", "6")] {
        // a target's candidates come from one factorization at the sweep's
        // largest T, whose file of the same (T, P, S) is a few hundred bytes
        // either way of the grid's: the limit is 2% above the grid file's
        let size = grid.iter().find(|g| g.0 == (t, p, e)).unwrap().1;
        let limit = (size as f64 * 1.02) as u64;
        let best = grid
            .iter()
            .filter(|g| g.1 <= size)
            .map(|g| g.2)
            .fold(f64::INFINITY, f64::min);
        let max = limit.to_string();
        let args = ["--max-bytes", &max, "--method", "tucker", "--no-correction"];
        let got = measured(tmp.path(), &data, &x, "b", &args);
        assert!(got.bytes <= limit, "--max-bytes {max}: {} bytes", got.bytes);
        assert!(
            got.rmse <= 1.03 * best,
            "--max-bytes {max}: RMSE {:e} measured, the grid reaches {best:e} within it",
            got.rmse
        );
        lower_p += usize::from(got.json["P"].as_u64() == Some(1));
    }
    // the class of file the search once missed is among its choices
    assert!(lower_p >= 1, "no size target chose P = 1");
    // an error target searches the same lower P (before: 40 464 bytes of
    // T = 2, P = 2, S = 4 where T = 3, P = 1, S = 6 meets 6.5e-4 in 35 919)
    let goal = grid.iter().find(|g| g.0 == ("3", "1", "6")).unwrap().2 * 1.001;
    let smallest = grid
        .iter()
        .filter(|g| g.2 <= goal)
        .map(|g| g.1)
        .min()
        .unwrap();
    let rmse = format!("{goal:e}");
    let args = [
        "--target-rmse",
        &rmse,
        "--method",
        "tucker",
        "--no-correction",
    ];
    let got = measured(tmp.path(), &data, &x, "r", &args);
    assert!(
        got.rmse <= goal,
        "--target-rmse {rmse}: RMSE {:e} measured",
        got.rmse
    );
    assert!(
        got.bytes as f64 <= 1.02 * smallest as f64,
        "--target-rmse {rmse}: {} bytes, the grid meets it in {smallest}",
        got.bytes
    );
}

#[test]
fn a_size_target_fills_its_bytes_with_a_correction_layer_where_that_is_more_accurate() {
    let tmp = tempfile::tempdir().unwrap();
    let data = s(&tmp.path().join("c.npy"));
    // piecewise smooth: the layer codes what the model leaves in few bytes
    common::cli::simulate("chessboard8", &data, 32, 9);
    let x = npy(Path::new(&data));
    let max = "60000";
    let models = measured(
        tmp.path(),
        &data,
        &x,
        "m",
        &["--max-bytes", max, "--no-correction"],
    );
    let layered = measured(tmp.path(), &data, &x, "l", &["--max-bytes", max]);
    assert!(models.bytes <= 60000 && layered.bytes <= 60000);
    let c = &layered.json["correction"];
    assert!(c.is_object(), "no layer chosen: {}", layered.json);
    assert!(
        layered.rmse < models.rmse / 10.0,
        "the layer's RMSE {:e}, the models' {:e}",
        layered.rmse,
        models.rmse
    );
    // the layer's bound, from the file's own header, holds on every value
    let bound = c["max_abs_error"].as_f64().unwrap();
    assert!(layered.worst <= bound, "{:e} over {bound:e}", layered.worst);
    let why = layered.json["why_method"].as_str().unwrap();
    assert!(why.contains("within the size"), "{why}");
}

#[test]
fn a_budget_too_small_for_a_layer_keeps_the_model_search_s_file() {
    let tmp = tempfile::tempdir().unwrap();
    let data = s(&tmp.path().join("c.npy"));
    // blocks of 768 rows of 675 values: the layer's pass needs about 34 MB
    common::cli::simulate("chessboard8", &data, 48, 15);
    let x = npy(Path::new(&data));
    for target in [["--max-bytes", "60000"], ["--target-rmse", "2e-4"]] {
        let mut args = vec!["--mem-budget", "24M"];
        args.extend_from_slice(&target);
        let got = measured(tmp.path(), &data, &x, "b", &args);
        assert!(got.json["correction"].is_null(), "{}", got.json);
        let mut plain = args.clone();
        plain.push("--no-correction");
        let model = measured(tmp.path(), &data, &x, "m", &plain);
        // the file the search makes without a layer, bit for bit the same
        assert_eq!(
            (got.bytes, got.rmse),
            (model.bytes, model.rmse),
            "{target:?}"
        );
    }
}
