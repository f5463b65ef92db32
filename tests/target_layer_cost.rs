//! An error target builds a correction layer only where it can win
//! (docs/guarantees.md, "The target modes"): a layer that a sample of its
//! blocks shows larger than the model search's file costs a small model
//! fitted to the sample's rows and its layer coded there, not the small
//! model over every row and up to four passes of layers; the file is the
//! one the search without layers chooses, and a layer built here at the
//! bound the search would start from is indeed larger. Where the sample
//! says a layer can win, it is built and chosen. Where the search's own
//! file is no larger than the layer's small model could be, not even the
//! sample's model is built.

mod common;

use std::path::Path;

use common::cli::{decoded, generate, npy, ok, run, s};
use serde_json::Value;

/// 64 x 64 lights of a 31 x 31 window: 32 blocks of a layer, so the
/// sample (16 of them) is not the whole layer.
fn dataset(dir: &Path) -> String {
    let data = s(&dir.join("g.npy"));
    generate(Path::new(&data), "64", "31");
    data
}

/// `compress data -o dir/name --json -q --force args…`: its JSON, and the
/// file's size on disk.
fn compressed(dir: &Path, data: &str, name: &str, args: &[&str]) -> (Value, u64) {
    let file = s(&dir.join(name));
    let mut all = vec!["compress", data, "-o", &file, "-q", "--json", "--force"];
    all.extend_from_slice(args);
    let json = ok(&run(&all));
    (json, std::fs::metadata(&file).unwrap().len())
}

/// The T 2, P 1 model without exit terms a layer goes over.
const SMALL: [&str; 6] = ["-T", "2", "-P", "1", "--exit-terms", "0"];

#[test]
fn a_layer_a_sample_shows_too_large_is_not_built() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let data = dataset(dir);
    let target = 3e-4f64;
    let t = target.to_string();
    let search = ["--method", "tucker", "--target-rmse", &t];
    let (json, chosen) = compressed(dir, &data, "with.sssf", &search);
    let mut alone = search.to_vec();
    alone.push("--no-correction");
    let (alone_json, without) = compressed(dir, &data, "without.sssf", &alone);
    assert!(json["correction"].is_null(), "a layer was chosen: {json}");
    // the same model (the header's pass count aside): the same decoded
    // values, in as many bytes
    let decoded_file = |name: &str| {
        let npy = s(&dir.join(format!("{name}.npy")));
        let file = s(&dir.join(format!("{name}.sssf")));
        ok(&run(&["decode", &file, "-o", &npy, "-q"]));
        std::fs::read(&npy).unwrap()
    };
    assert!(
        decoded_file("with") == decoded_file("without"),
        "the layer's attempt changed the file"
    );
    // (the pass counts' digits aside: the header holds them as text)
    let digits = |j: &Value| j["passes"].as_u64().unwrap().to_string().len() as u64;
    assert_eq!(chosen + digits(&alone_json), without + digits(&json));

    // the small model alone is smaller than the choice (so the layer was
    // the question), yet neither it nor a layer was built: the sample,
    // (16 of the layer's 32 blocks here), judged
    let (_, small_bytes) = compressed(dir, &data, "small.sssf", &SMALL);
    assert!(
        small_bytes < chosen,
        "the small model alone is larger than the choice: the sample was not needed"
    );
    assert_eq!(
        json["correction_passes"], 0,
        "a model or layers were built: {json}"
    );
    // 16 of the layer's 32 blocks of 128 rows
    assert_eq!(json["correction_sample_rows"], 2048, "{json}");
    // and so for the same target as a PSNR (the goal from the data's peak),
    // on one thread within 64 MiB (the sample's judgement, and where its
    // estimates stop, are the same for any)
    let peak = json["rmse"].as_f64().unwrap() * 10f64.powf(json["psnr"].as_f64().unwrap() / 20.0);
    let db = (20.0 * (peak / target).log10()).to_string();
    let (psnr_json, _) = compressed(
        dir,
        &data,
        "psnr.sssf",
        &[
            "--method",
            "tucker",
            "--target-psnr",
            &db,
            "--threads",
            "1",
            "--mem-budget",
            "64M",
        ],
    );
    assert!(psnr_json["correction"].is_null(), "{psnr_json}");
    assert_eq!(psnr_json["correction_passes"], 0, "{psnr_json}");
    assert_eq!(psnr_json["correction_sample_rows"], 2048, "{psnr_json}");

    // what the sample judged: the layer at the first bound (√3 × the
    // target) and at the looser one its RMSE leads to, each larger than the
    // choice
    let first = target * 3f64.sqrt();
    let mut eps = first;
    for _ in 0..2 {
        let e = eps.to_string();
        let mut args = SMALL.to_vec();
        args.extend_from_slice(&["--max-abs-error", &e]);
        let (layer, size) = compressed(dir, &data, "layer.sssf", &args);
        assert!(
            size > chosen,
            "the layer at EPS {eps:e} takes {size} bytes, the choice {chosen}"
        );
        let rmse = layer["rmse"].as_f64().unwrap();
        eps = first * 0.99 * target / rmse;
    }
}

/// Where the sample says a layer can win, the layer is built over the
/// small model (and the tiny one) and chosen: its decoded values (measured
/// here) meet the target, in fewer bytes than the search's file without
/// layers.
#[test]
fn a_layer_the_sample_says_can_win_is_built_and_chosen() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let data = dataset(dir);
    let target = 5e-5f64;
    let t = target.to_string();
    let search = ["--method", "tucker", "--target-rmse", &t];
    let (json, chosen) = compressed(dir, &data, "with.sssf", &search);
    assert!(!json["correction"].is_null(), "no layer: {json}");
    assert!(json["correction_sample_rows"].as_u64().is_some(), "{json}");
    assert!(json["correction_passes"].as_u64().unwrap() > 0, "{json}");
    let d = decoded(&s(&dir.join("with.sssf")), &s(&dir.join("with.npy")));
    let rmse = common::rmse(&d, &npy(&data));
    assert!(rmse <= target, "{rmse} against {target}");
    let mut alone = search.to_vec();
    alone.push("--no-correction");
    let (_, without) = compressed(dir, &data, "without.sssf", &alone);
    assert!(
        chosen < without,
        "{chosen} bytes with the layer, {without} without"
    );
}

#[test]
fn no_small_model_is_built_where_the_search_s_file_is_as_small() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let data = dataset(dir);
    // a loose target: tucker's file has no more terms and colour
    // coefficients than the layer's small model (T 2, P 1) and no exit
    // terms, so no layer over that model can be smaller
    let search = ["--method", "tucker", "--target-rmse", "1e-3"];
    let (json, chosen) = compressed(dir, &data, "t.sssf", &search);
    let count = |key: &str| json[key].as_u64().unwrap();
    let (t, p, e) = (count("T"), count("P"), count("exit_terms"));
    assert!(t <= 2 && p <= 1 && e == 0, "not a small file: {json}");
    assert_eq!(json["correction_passes"], 0, "{json}");
    assert!(json["correction_sample_rows"].is_null(), "{json}");
    // and the small model's file is indeed at least as large
    let (_, small) = compressed(dir, &data, "small.sssf", &SMALL);
    assert!(
        small >= chosen,
        "{small} bytes against the choice's {chosen}"
    );
}

/// Where a layer over the tiny model (T 1, P 0) is smaller than one over
/// the small model (T 2, P 1), an error target writes it: its file meets
/// the target (measured here from the decoded values) in fewer bytes than
/// every layer over the small model at the bounds the search walks (√3 ×
/// the target, then scaled by the target over each layer's RMSE).
#[test]
fn a_layer_over_the_tiny_model_is_chosen_where_it_is_smaller() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let data = s(&dir.join("c.npy"));
    common::cli::simulate("chessboard8", &data, 32, 7);
    let target = 1e-4f64;
    let t = target.to_string();
    let (json, chosen) = compressed(dir, &data, "t.sssf", &["--target-rmse", &t]);
    assert!(!json["correction"].is_null(), "no layer: {json}");
    assert_eq!((json["T"].as_u64(), json["P"].as_u64()), (Some(1), Some(0)));
    let d = decoded(&s(&dir.join("t.sssf")), &s(&dir.join("t.npy")));
    let rmse = common::rmse(&d, &npy(&data));
    assert!(rmse <= target, "{rmse} against {target}");
    let mut eps = target * 3f64.sqrt();
    for _ in 0..4 {
        let e = eps.to_string();
        let mut args = SMALL.to_vec();
        args.extend_from_slice(&["--max-abs-error", &e]);
        let (layer, size) = compressed(dir, &data, "small.sssf", &args);
        let rmse = layer["rmse"].as_f64().unwrap();
        if rmse <= target {
            assert!(
                size > chosen,
                "over T 2, P 1 at EPS {eps:e}: {size} bytes, chosen {chosen}"
            );
        }
        eps *= 0.99 * target / rmse;
    }
}

/// A size target's layer goes over the tiny model too where that is more
/// accurate within the size: its file, within the size, has a lower RMSE
/// (measured here from the decoded values) than every layer over the
/// small model that fits it, on a grid of bounds.
#[test]
fn a_size_target_s_layer_over_the_tiny_model_is_more_accurate() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let data = s(&dir.join("c.npy"));
    common::cli::simulate("chessboard8", &data, 32, 7);
    let size = 6000u64;
    let b = size.to_string();
    let (json, chosen) = compressed(dir, &data, "t.sssf", &["--max-bytes", &b]);
    assert!(chosen <= size, "{chosen} bytes");
    assert!(!json["correction"].is_null(), "no layer: {json}");
    assert_eq!((json["T"].as_u64(), json["P"].as_u64()), (Some(1), Some(0)));
    let d = decoded(&s(&dir.join("t.sssf")), &s(&dir.join("t.npy")));
    let rmse = common::rmse(&d, &npy(&data));
    let got = json["rmse"].as_f64().unwrap();
    assert!((got - rmse).abs() <= 1e-6 * rmse, "{got} against {rmse}");
    let (mut eps, mut fitting) = (1e-6f64, 0);
    while eps < 1e-2 {
        let e = eps.to_string();
        let mut args = SMALL.to_vec();
        args.extend_from_slice(&["--max-abs-error", &e]);
        let (layer, bytes) = compressed(dir, &data, "small.sssf", &args);
        if bytes <= size {
            fitting += 1;
            let theirs = layer["rmse"].as_f64().unwrap();
            assert!(
                rmse < theirs,
                "over T 2, P 1 at EPS {eps:e}: RMSE {theirs:e}, chosen {rmse:e}"
            );
        }
        eps *= 2.0;
    }
    assert!(
        fitting > 0,
        "no layer over T 2, P 1 fits {size} bytes on the grid"
    );
}
