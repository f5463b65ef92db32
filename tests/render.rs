//! `render`, `compare`, `albedo` against what they must be: a dataset and a
//! near-lossless model of it render alike; rendering is linear in the
//! light and additive over lights; a spot visits about the rows it lights;
//! `compare` equals an independent RMSE of the two images.

mod common;

use common::cli::{ok, run, s, simulate};
use std::path::Path;

use exr::prelude::*;
use serde_json::Value;
use sssfactor::pipeline::{self, CompressOptions};

/// Every value of an EXR's first layer, read with the exr crate directly.
fn pixels(path: &str) -> Vec<f32> {
    let image = read_first_flat_layer_from_file(path).unwrap();
    let mut out = Vec::new();
    for ch in &image.layer_data.channel_data.list {
        out.extend(ch.sample_data.values_as_f32());
    }
    out
}

fn spot(intensity: f64, x: f64, cone: f64) -> String {
    format!(
        "[[light]]\ntype = \"spot\"\nposition = [{x}, 0.5, 1.0]\ncone_angle_deg = {cone}\n\
         falloff_deg = 1.0\nintensity = [{intensity}, {intensity}, {intensity}]\n"
    )
}

fn scene(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    s(&p)
}

fn render(scene: &str, material: &str, out: &str) -> Value {
    ok(&run(&[
        "render",
        scene,
        "--material",
        material,
        "-o",
        out,
        "--json",
        "--force",
    ]))
}

#[test]
fn a_dataset_and_its_near_lossless_model_render_alike() {
    let tmp = tempfile::tempdir().unwrap();
    // exactly rank 3 with quadratic colour: T = 3, P = 2 represents it
    let data = common::low_rank_dataset(40, 40, 9, 3);
    let npy = tmp.path().join("data.npy");
    data.save(&npy, false).unwrap();
    let opts = CompressOptions {
        terms: 3,
        degree: 2,
        ..Default::default()
    };
    let (model, _) = pipeline::compress(&data, &opts, &common::hidden()).unwrap();
    let sssf = tmp.path().join("m.sssf");
    model.save(&sssf, false).unwrap();
    let example = String::from_utf8(run(&["render", "--example"]).stdout).unwrap();
    let sc = scene(tmp.path(), "spot.toml", &example);
    let (a, b) = (s(&tmp.path().join("a.exr")), s(&tmp.path().join("b.exr")));
    let ra = render(&sc, &s(&npy), &a);
    let rb = render(&sc, &s(&sssf), &b);
    assert_eq!(ra["rows_evaluated"], rb["rows_evaluated"]);
    let c = ok(&run(&["compare", &a, &b, "--json"]));
    let peak = c["peak"].as_f64().unwrap();
    assert!(peak > 0.0);
    assert!(c["rmse"].as_f64().unwrap() < 1e-5 * peak, "{c}");
}

#[test]
fn rendering_is_linear_in_the_light_and_additive_over_lights() {
    let tmp = tempfile::tempdir().unwrap();
    let npy = s(&tmp.path().join("vm.npy"));
    simulate("veined-marble", &npy, 32, 11);
    let one = scene(tmp.path(), "one.toml", &spot(1.0, 0.4, 15.0));
    let two = scene(tmp.path(), "two.toml", &spot(2.0, 0.4, 15.0));
    let other = scene(tmp.path(), "other.toml", &spot(1.0, 0.65, 15.0));
    let both = scene(
        tmp.path(),
        "both.toml",
        &format!("{}{}", spot(1.0, 0.4, 15.0), spot(1.0, 0.65, 15.0)),
    );
    let out = |n: &str| s(&tmp.path().join(n));
    for (sc, o) in [
        (&one, "1.exr"),
        (&two, "2.exr"),
        (&other, "o.exr"),
        (&both, "b.exr"),
    ] {
        render(sc, &npy, &out(o));
    }
    let (p1, p2, po, pb) = (
        pixels(&out("1.exr")),
        pixels(&out("2.exr")),
        pixels(&out("o.exr")),
        pixels(&out("b.exr")),
    );
    assert!(p1.iter().any(|&v| v > 0.0));
    // doubling is exact in floating point
    assert!(p1.iter().zip(&p2).all(|(a, b)| 2.0 * a == *b));
    let peak = pb.iter().cloned().fold(0.0f32, f32::max);
    for ((a, b), ab) in p1.iter().zip(&po).zip(&pb) {
        assert!((a + b - ab).abs() <= 1e-5 * peak, "{a} + {b} != {ab}");
    }
}

#[test]
fn a_spot_visits_about_the_rows_it_lights() {
    let tmp = tempfile::tempdir().unwrap();
    let npy = s(&tmp.path().join("c.npy"));
    simulate("chessboard4", &npy, 96, 9);
    for cone in [6.0f64, 11.0, 20.0] {
        let sc = scene(tmp.path(), "s.toml", &spot(1.0, 0.5, cone));
        let r = render(&sc, &npy, &s(&tmp.path().join("s.exr")));
        // the lit disc: radius tan(cone) sample widths at height 1
        let expected = std::f64::consts::PI * (cone.to_radians().tan() * 96.0).powi(2);
        let rows = r["rows_evaluated"].as_f64().unwrap();
        assert!(
            (rows - expected).abs() <= 0.1 * expected + 8.0,
            "cone {cone}: {rows} rows evaluated, about {expected} lit"
        );
        assert_eq!(r["rows_total"], 96 * 96);
    }
    // the example's spot lights less than a quarter of the sample
    let example = String::from_utf8(run(&["render", "--example"]).stdout).unwrap();
    let sc = scene(tmp.path(), "e.toml", &example);
    let r = render(&sc, &npy, &s(&tmp.path().join("e.exr")));
    assert!(r["rows_evaluated"].as_u64().unwrap() * 4 < 96 * 96);
}

#[test]
fn compare_equals_an_independent_rmse_and_writes_its_difference() {
    let tmp = tempfile::tempdir().unwrap();
    let npy = s(&tmp.path().join("c.npy"));
    simulate("chessboard4", &npy, 32, 9);
    let m = s(&tmp.path().join("m.sssf"));
    ok(&run(&[
        "compress", &npy, "-o", &m, "-T", "2", "-P", "1", "-q",
    ]));
    let sc = scene(tmp.path(), "s.toml", &spot(1.0, 0.5, 20.0));
    let (a, b) = (s(&tmp.path().join("a.exr")), s(&tmp.path().join("b.exr")));
    render(&sc, &npy, &a);
    render(&sc, &m, &b);
    let (pa, pb) = (pixels(&a), pixels(&b));
    let sse: f64 = pa
        .iter()
        .zip(&pb)
        .map(|(x, y)| (*x as f64 - *y as f64).powi(2))
        .sum();
    let independent = (sse / pa.len() as f64).sqrt();
    let diff = s(&tmp.path().join("diff.png"));
    let c = ok(&run(&[
        "compare", &a, &b, "--json", "--diff", &diff, "--scale", "5",
    ]));
    let rmse = c["rmse"].as_f64().unwrap();
    assert!(rmse > 0.0 && (rmse - independent).abs() <= 1e-9 * independent);
    let max: f64 = pa
        .iter()
        .zip(&pb)
        .map(|(x, y)| (*x as f64 - *y as f64).abs())
        .fold(0.0, f64::max);
    assert_eq!(c["max_abs_err"].as_f64().unwrap(), max);
    assert!(c["psnr"].as_f64().unwrap() > 0.0);
    // written under exactly the name given
    let written = tmp.path().join("diff.png");
    assert_eq!(c["diff"].as_str().unwrap(), s(&written));
    let png = std::fs::read(&written).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    // --fail-above: exit 1 past the limit, 0 within it
    let limit = format!("{:e}", rmse / 2.0);
    let out = run(&["compare", &a, &b, "--fail-above", &limit]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--fail-above"));
    let limit = format!("{:e}", rmse * 2.0);
    assert!(
        run(&["compare", &a, &b, "--fail-above", &limit])
            .status
            .success()
    );
    // albedo of the dataset and of the model: EXR, seconds reported
    for (mat, name) in [(&npy, "ad.exr"), (&m, "am.exr")] {
        let out = s(&tmp.path().join(name));
        let r = ok(&run(&["albedo", mat, "-o", &out, "--json"]));
        assert!(r["seconds"].as_f64().unwrap() >= 0.0);
        assert_eq!(pixels(&out).len(), 32 * 32 * 3);
    }
}

#[test]
fn bad_scenes_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let npy = s(&tmp.path().join("c.npy"));
    simulate("chessboard4", &npy, 16, 5);
    let cases = [
        (
            "[[light]]\ntype = \"spot\"\nposition = [0.5, 0.5, 1]\ncone_angle = 10\n",
            "cone_angle",
        ),
        (
            "[[light]]\ntype = \"spot\"\nposition = [0.5, 0.5, 1]\ncone_angle_deg = 95\n",
            "cone_angle_deg",
        ),
        ("[image]\nsupersample = 2\n", "no [[light]]"),
        ("[[light]]\ntype = \"laser\"\n", "laser"),
        (
            "[[light]]\ntype = \"directional\"\nintensity = [1, -1, 1]\n",
            "intensity",
        ),
        (
            "[[light]]\ntype = \"pattern\"\nimage = \"missing.png\"\n",
            "missing.png",
        ),
    ];
    for (text, needle) in cases {
        let sc = scene(tmp.path(), "bad.toml", text);
        let out_path = tmp.path().join("never.exr");
        let out = run(&["render", &sc, "--material", &npy, "-o", &s(&out_path)]);
        assert_eq!(out.status.code(), Some(1), "{text}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(needle) && err.contains("bad.toml") || err.contains("missing.png"),
            "{needle}: {err}"
        );
        assert!(!out_path.exists());
    }
}

#[test]
fn the_albedo_of_every_method_is_the_sum_of_its_decoded_window() {
    use sssfactor::model::{AnyModel, Representation};
    let tmp = tempfile::tempdir().unwrap();
    let npy = s(&tmp.path().join("a.npy"));
    common::cli::simulate("chessboard4", &npy, 12, 7);
    for (name, args) in [
        ("tucker", &["-T", "6", "-P", "3"][..]),
        ("peers", &["--method", "peers", "-T", "3"]),
        ("nmf", &["--method", "nmf", "-T", "3"]),
    ] {
        let path = tmp.path().join(format!("{name}.sssf"));
        let mut all = vec!["compress", npy.as_str(), "-o", path.to_str().unwrap(), "-q"];
        all.extend_from_slice(args);
        ok(&run(&all));
        let model = AnyModel::open(&path).unwrap();
        let shape = model.shape();
        let (k, c) = (shape.offsets(), shape.channels());
        let decoded = common::read_all(&sssfactor::pipeline::ModelRows(&model));
        let albedo = model.albedo();
        for (r, row) in decoded.chunks(k * c).enumerate() {
            let (iy, ix) = (r / shape.w as usize, r % shape.w as usize);
            for ch in 0..c {
                // an independent sum in f64 of what the file decodes to
                let sum: f64 = row.iter().skip(ch).step_by(c).map(|&x| x as f64).sum();
                let got = albedo[[iy, ix, ch]] as f64;
                assert!(
                    (got - sum).abs() <= 1e-5 * sum.abs().max(1e-30),
                    "{name}: row {r} channel {ch}: albedo {got}, sum {sum}"
                );
            }
        }
    }
}

/// Each exit point's total over the entries whose window reaches it: the
/// render under uniform unit irradiance, summed here in f64 from the
/// values themselves (no renderer involved).
fn exit_totals(values: &[f32], shape: sssfactor::dataset::Shape) -> Vec<f64> {
    let (h, w, kh, kw, c) = (
        shape.h as i64,
        shape.w as i64,
        shape.kh as i64,
        shape.kw as i64,
        shape.channels(),
    );
    let mut out = vec![0.0f64; (h * w) as usize * c];
    for (r, row) in values.chunks(shape.row_len()).enumerate() {
        let (iy, ix) = (r as i64 / w, r as i64 % w);
        for dy in 0..kh {
            for dx in 0..kw {
                let (oy, ox) = (iy + dy - kh / 2, ix + dx - kw / 2);
                if (0..h).contains(&oy) && (0..w).contains(&ox) {
                    for ch in 0..c {
                        out[(oy * w + ox) as usize * c + ch] +=
                            row[((dy * kw + dx) as usize) * c + ch] as f64;
                    }
                }
            }
        }
    }
    out
}

#[test]
fn eval_reports_the_render_error_that_render_and_compare_give() {
    use sssfactor::model::{AnyModel, Representation};
    let tmp = tempfile::tempdir().unwrap();
    let npy = s(&tmp.path().join("v.npy"));
    simulate("veined-marble", &npy, 24, 9);
    let sssf = tmp.path().join("m.sssf");
    ok(&run(&[
        "compress",
        &npy,
        "-o",
        &s(&sssf),
        "-T",
        "3",
        "-P",
        "2",
        "-q",
    ]));
    let report = common::cli::eval_json(&sssf, &npy);
    let renders = report["renders"].as_array().unwrap();
    let names: Vec<&str> = renders
        .iter()
        .map(|r| r["scene"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["spot", "uniform"], "the built-in scenes by default");

    // spot: `render` of the data and of the model, then an RMSE of the two
    // images computed here
    let example = String::from_utf8(run(&["render", "--example"]).stdout).unwrap();
    let sc = scene(tmp.path(), "spot.toml", &example);
    let (a, b) = (s(&tmp.path().join("a.exr")), s(&tmp.path().join("b.exr")));
    let lit = render(&sc, &npy, &a)["rows_evaluated"].as_u64().unwrap();
    render(&sc, &s(&sssf), &b);
    let (pa, pb) = (pixels(&a), pixels(&b));
    let sse: f64 = pa
        .iter()
        .zip(&pb)
        .map(|(x, y)| (*x as f64 - *y as f64).powi(2))
        .sum();
    let rmse = (sse / pa.len() as f64).sqrt();
    let peak = pa.iter().fold(0.0f64, |m, &v| m.max(v as f64));
    let spot = &renders[0];
    assert!(rmse > 0.0);
    assert!(
        (spot["rmse"].as_f64().unwrap() - rmse).abs() <= 1e-12 * rmse,
        "spot: eval's {} against {rmse}",
        spot["rmse"]
    );
    assert_eq!(spot["peak"].as_f64().unwrap(), peak);
    let psnr = 20.0 * (peak / rmse).log10();
    assert!(
        (spot["psnr"].as_f64().unwrap() - psnr).abs() < 1e-9,
        "{spot}"
    );
    assert_eq!(spot["lit_points"].as_u64().unwrap(), lit);

    // uniform: the exit totals of the data and of the decoded model
    let data = sssfactor::dataset::NpyDataset::open(Path::new(&npy)).unwrap();
    let model = AnyModel::open(&sssf).unwrap();
    let shape = model.shape();
    let reference = exit_totals(&common::read_all(&data), shape);
    let test = exit_totals(
        &common::read_all(&sssfactor::pipeline::ModelRows(&model)),
        shape,
    );
    let sse: f64 = reference
        .iter()
        .zip(&test)
        .map(|(x, y)| (x - y).powi(2))
        .sum();
    let rmse = (sse / reference.len() as f64).sqrt();
    let peak = reference.iter().fold(0.0f64, |m, &v| m.max(v));
    let uniform = &renders[1];
    // the renders hold f32 pixels: agreement to their rounding
    assert!(
        (uniform["rmse"].as_f64().unwrap() - rmse).abs() <= 1e-6 * peak,
        "uniform: eval's {} against {rmse}",
        uniform["rmse"]
    );
    assert!((uniform["peak"].as_f64().unwrap() - peak).abs() <= 1e-6 * peak);
    assert_eq!(uniform["lit_points"].as_u64().unwrap(), shape.rows() as u64);
}

#[test]
fn eval_renders_the_scenes_it_is_given_and_names_a_bad_one() {
    let tmp = tempfile::tempdir().unwrap();
    let npy = s(&tmp.path().join("c.npy"));
    simulate("chessboard4", &npy, 12, 7);
    let sssf = s(&tmp.path().join("m.sssf"));
    ok(&run(&[
        "compress", &npy, "-o", &sssf, "-T", "2", "-P", "1", "-q",
    ]));
    let eval = |extra: &[&str]| {
        let mut args = vec!["eval", &sssf, "--against", &npy, "--json", "-q"];
        args.extend_from_slice(extra);
        run(&args)
    };
    let none = ok(&eval(&["--no-render"]));
    assert_eq!(none["renders"].as_array().unwrap().len(), 0);
    let wide = scene(tmp.path(), "wide.toml", &spot(2.0, 0.5, 15.0));
    let two = ok(&eval(&["--render", "uniform", "--render", &wide]));
    let renders = two["renders"].as_array().unwrap();
    assert_eq!(renders.len(), 2);
    assert_eq!(renders[0]["scene"], "uniform");
    assert_eq!(renders[1]["scene"].as_str().unwrap(), wide);
    assert!(
        renders[1]["lit_points"].as_u64().unwrap() < 144,
        "a spot lights part"
    );
    let missing = s(&tmp.path().join("missing.toml"));
    common::cli::refused(&eval(&["--render", &missing]), "missing.toml");
}
