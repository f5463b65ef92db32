//! An error target builds a correction layer only where it can win
//! (docs/guarantees.md, "The target modes"): a layer that a sample of its
//! blocks shows larger than the model search's file costs the small model
//! and the sample, not up to four passes of layers; the file is the one the
//! search without layers chooses, and a layer built here at the bound the
//! search would start from is indeed larger. Where the search's own file
//! is no larger than the layer's small model could be, not even that model
//! is built.

mod common;

use std::path::Path;

use common::cli::{generate, ok, run, s};

fn bytes(path: &str) -> Vec<u8> {
    std::fs::read(path).unwrap()
}

#[test]
fn a_layer_a_sample_shows_too_large_is_not_built() {
    let tmp = tempfile::tempdir().unwrap();
    // 64 x 64 lights of a 31 x 31 window: 32 blocks of a layer, so the
    // sample (16 of them) is not the whole layer
    let data = s(&tmp.path().join("g.npy"));
    generate(Path::new(&data), "64", "31");
    let out = |name: &str| s(&tmp.path().join(name));
    let target = 3e-4f64;
    let t = target.to_string();
    let with = out("with.sssf");
    let json = ok(&run(&[
        "compress",
        &data,
        "-o",
        &with,
        "-q",
        "--json",
        "--method",
        "tucker",
        "--target-rmse",
        &t,
    ]));
    let without = out("without.sssf");
    ok(&run(&[
        "compress",
        &data,
        "-o",
        &without,
        "-q",
        "--json",
        "--method",
        "tucker",
        "--target-rmse",
        &t,
        "--no-correction",
    ]));
    assert!(json["correction"].is_null(), "a layer was chosen: {json}");
    // the same model (the header's pass count aside): the same decoded
    // values, in as many bytes
    let decoded = |file: &str, name: &str| {
        let npy = out(name);
        ok(&run(&["decode", file, "-o", &npy, "-q"]));
        bytes(&npy)
    };
    assert!(
        decoded(&with, "with.npy") == decoded(&without, "without.npy"),
        "the layer's attempt changed the file"
    );
    let chosen = bytes(&with).len();
    assert_eq!(chosen, bytes(&without).len());

    // the small model alone: the only passes the layer's attempt made
    let small = ok(&run(&[
        "compress",
        &data,
        "-o",
        &out("small.sssf"),
        "-q",
        "--json",
        "-T",
        "2",
        "-P",
        "1",
        "--exit-terms",
        "0",
    ]));
    assert!(
        (small["factored_bytes"].as_u64().unwrap() as usize) < chosen,
        "the small model alone is larger than the choice: the sample was not needed"
    );
    assert_eq!(
        json["correction_passes"], small["passes"],
        "layers were built: {json}"
    );

    // what the sample judged: the layer at the first bound (√3 × the
    // target) and at the looser one its RMSE leads to, each larger than the
    // choice
    let first = target * 3f64.sqrt();
    let mut eps = first;
    for _ in 0..2 {
        let layered = out("layer.sssf");
        let e = eps.to_string();
        let layer = ok(&run(&[
            "compress",
            &data,
            "-o",
            &layered,
            "-q",
            "--json",
            "--force",
            "-T",
            "2",
            "-P",
            "1",
            "--exit-terms",
            "0",
            "--max-abs-error",
            &e,
        ]));
        let size = bytes(&layered).len();
        assert!(
            size > chosen,
            "the layer at EPS {eps:e} takes {size} bytes, the choice {chosen}"
        );
        let rmse = layer["rmse"].as_f64().unwrap();
        eps = first * 0.99 * target / rmse;
    }
}

#[test]
fn no_small_model_is_built_where_the_search_s_file_is_as_small() {
    let tmp = tempfile::tempdir().unwrap();
    let data = s(&tmp.path().join("g.npy"));
    generate(Path::new(&data), "64", "31");
    // a loose target: tucker's file has no more terms and colour
    // coefficients than the layer's small model (T 2, P 1) and no exit
    // terms, so no layer over that model can be smaller
    let json = ok(&run(&[
        "compress",
        &data,
        "-o",
        &s(&tmp.path().join("t.sssf")),
        "-q",
        "--json",
        "--method",
        "tucker",
        "--target-rmse",
        "1e-3",
    ]));
    let (t, p, e) = (
        json["T"].as_u64().unwrap(),
        json["P"].as_u64().unwrap(),
        json["exit_terms"].as_u64().unwrap(),
    );
    assert!(t <= 2 && p <= 1 && e == 0, "not a small file: {json}");
    assert_eq!(json["correction_passes"], 0, "{json}");
    // and the small model's file is indeed at least as large
    let small = ok(&run(&[
        "compress",
        &data,
        "-o",
        &s(&tmp.path().join("small.sssf")),
        "-q",
        "--json",
        "-T",
        "2",
        "-P",
        "1",
        "--exit-terms",
        "0",
    ]));
    assert!(small["factored_bytes"].as_u64() >= json["factored_bytes"].as_u64());
}
