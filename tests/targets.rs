//! `compress --target-*` against what it claims: the cheapest candidate
//! meeting the target as the sweep ranks them, quantized files measured in
//! their header, exit terms and nmf where they make the better file, no
//! worse than a grid of files, and unreachable targets refused naming the
//! option.

mod common;

use common::cli::{eval_json, ok, refused, run, s};
use common::sweeps::{dataset, points, sweep_peak};
use std::path::Path;

use serde_json::Value;

/// `compress -T 8 -P 3` with a target, into `file` (replaced): its summary.
/// `compress --target-*` within the tucker model (the choice among methods
/// is tested on its own).
fn target_compress(data: &str, file: &Path, target: &[&str]) -> Value {
    let mut args = vec![
        "compress",
        data,
        "-o",
        file.to_str().unwrap(),
        "-T",
        "8",
        "-P",
        "3",
        "--method",
        "tucker",
        // the model search itself (a correction layer's candidate is
        // tests/max_abs_error.rs's)
        "--no-correction",
    ];
    args.extend_from_slice(target);
    args.extend_from_slice(&["--json", "-q", "--force"]);
    ok(&run(&args))
}

#[test]
fn targets_pick_the_cheapest_candidate_that_meets_them() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path());
    // f32 sections: the sweep's candidates are those files
    let target_compress = |data: &str, file: &Path, target: &[&str]| {
        let mut args = target.to_vec();
        args.extend_from_slice(&["--quantize", "off"]);
        target_compress(data, file, &args)
    };
    // the candidates of `compress -T 8 -P 3 --target-*`, swept exactly
    let sweep = ok(&run(&[
        "sweep",
        &data,
        "-T",
        "1,2,3,4,5,6,7,8",
        "-P",
        "0,1,2,3",
        "-o",
        &s(&tmp.path().join("sw")),
        "--json",
        "-q",
    ]));
    let pts = points(&sweep);
    let rmse = |p: &Value| p["rmse"].as_f64().unwrap();
    let bytes = |p: &Value| p["bytes"].as_u64().unwrap();
    let file_bytes = |f: &Path| std::fs::metadata(f).unwrap().len();
    let cheapest =
        |meets: &dyn Fn(&Value) -> bool| pts.iter().filter(|p| meets(p)).map(bytes).min();
    let mut errors: Vec<f64> = pts.iter().map(rmse).collect();
    errors.sort_by(f64::total_cmp);
    let file = tmp.path().join("t.sssf");
    for x in [errors[errors.len() / 2], errors[errors.len() / 5] * 1.0001] {
        let c = target_compress(&data, &file, &["--target-rmse", &format!("{x:e}")]);
        let e = eval_json(&file, &data);
        assert!(e["rmse"].as_f64().unwrap() <= x);
        let (got, want) = (file_bytes(&file), cheapest(&|p| rmse(p) <= x).unwrap());
        assert_eq!(
            got, want,
            "target {x}: chose {got} bytes, the sweep has {want}"
        );
        // one pass more than a plain compress (gram: 2)
        assert_eq!(c["passes"], 3);
        assert_eq!(c["rmse"], e["rmse"], "the header's fit is the file's");
    }
    // PSNR
    let db = pts[pts.len() / 2]["psnr"].as_f64().unwrap();
    target_compress(&data, &file, &["--target-psnr", &format!("{db}")]);
    assert!(eval_json(&file, &data)["psnr"].as_f64().unwrap() >= db);
    let want = cheapest(&|p| p["psnr"].as_f64().unwrap() >= db).unwrap();
    assert_eq!(file_bytes(&file), want);
    // a size: the most accurate candidate that fits
    let mut sizes: Vec<u64> = pts.iter().map(bytes).collect();
    sizes.sort();
    let limit = sizes[sizes.len() / 2];
    target_compress(&data, &file, &["--max-bytes", &limit.to_string()]);
    assert!(file_bytes(&file) <= limit);
    let best = (pts.iter().filter(|p| bytes(p) <= limit))
        .map(rmse)
        .fold(f64::INFINITY, f64::min);
    let got = eval_json(&file, &data)["rmse"].as_f64().unwrap();
    assert!((got - best).abs() <= 1e-9 * best);
}

#[test]
fn quantized_targets_are_met_by_smaller_files_measured_in_their_header() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path());
    let (f32_file, q_file) = (tmp.path().join("f.sssf"), tmp.path().join("q.sssf"));
    let file_bytes = |f: &Path| std::fs::metadata(f).unwrap().len();
    let rmse = |v: &Value| v["rmse"].as_f64().unwrap();
    // targets inside the candidates' range
    let sweep = ok(&run(&[
        "sweep",
        &data,
        "-T",
        "1,2,4,8",
        "-P",
        "1,3",
        "-o",
        &s(&tmp.path().join("sw")),
        "--json",
        "-q",
    ]));
    let mut errors: Vec<f64> = points(&sweep).iter().map(rmse).collect();
    errors.sort_by(f64::total_cmp);
    let (loose, tight) = (
        format!("{:e}", errors[errors.len() - 2]),
        format!("{:e}", errors[1] * 1.05),
    );
    let db = format!(
        "{}",
        20.0 * (sweep_peak(&data) / errors[errors.len() / 2]).log10()
    );
    for target in [
        ["--target-rmse", loose.as_str()],
        ["--target-rmse", tight.as_str()],
        ["--target-psnr", db.as_str()],
    ] {
        let off = [target[0], target[1], "--quantize", "off"];
        target_compress(&data, &f32_file, &off);
        let c = target_compress(&data, &q_file, &target);
        let e = eval_json(&q_file, &data);
        assert_eq!(
            c["rmse"], e["rmse"],
            "{target:?}: the header's fit is the file's"
        );
        let met = match target[0] {
            "--target-rmse" => rmse(&e) <= target[1].parse::<f64>().unwrap(),
            _ => e["psnr"].as_f64().unwrap() >= target[1].parse::<f64>().unwrap(),
        };
        assert!(met, "{target:?}: {e}");
        let (q, f) = (file_bytes(&q_file), file_bytes(&f32_file));
        assert!(q * 2 < f, "{target:?}: quantized {q} bytes, f32 {f}");
        let info = &sssfactor::model::Model::open(&q_file).unwrap().header;
        assert!(info.quantization.is_some(), "{target:?}: a quantized file");
    }
    // a size: within it, and at least as accurate as the f32 file within it
    let limit = file_bytes(&f32_file).to_string();
    target_compress(
        &data,
        &f32_file,
        &["--max-bytes", &limit, "--quantize", "off"],
    );
    target_compress(&data, &q_file, &["--max-bytes", &limit]);
    assert!(file_bytes(&q_file) <= limit.parse().unwrap());
    let (q, f) = (eval_json(&q_file, &data), eval_json(&f32_file, &data));
    assert!(
        rmse(&q) <= rmse(&f),
        "within {limit} bytes: {q} against {f}"
    );
}

#[test]
fn unreachable_targets_are_refused_naming_the_option_writing_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path());
    let none = tmp.path().join("none.sssf");
    let far = run(&[
        "compress",
        &data,
        "-o",
        &s(&none),
        "-T",
        "2",
        "-P",
        "1",
        "--target-psnr",
        "200",
        "-q",
    ]);
    refused(&far, "--target-psnr");
    // far past what exit terms can close: said at once, without their fits
    refused(&far, "exit terms were not tried");
    // and nmf's ranks beside tucker (up to -T) are not fitted: the data's
    // spectrum rules them out, and its floor is under a real rank-2 file's
    let said = String::from_utf8_lossy(&far.stderr);
    let needle = "nmf's K = 1, 2 not fitted: a file of rank 2 has PSNR at most ";
    assert!(
        said.contains(needle) && !said.contains("nmf reached"),
        "{said}"
    );
    let most = number_after(&said, needle);
    let fitted = nmf_rank_2(&data, &tmp.path().join("k2.sssf"));
    let psnr = fitted["psnr"].as_f64().unwrap();
    assert!(
        psnr <= most + 0.005,
        "a rank-2 file at {psnr} dB, above its ceiling {most}"
    );
    // the size named is the one asked for (the choice is made against
    // the candidates' f32 sizes, a few times the quantized ones)
    refused(
        &run(&[
            "compress",
            &data,
            "-o",
            &s(&none),
            "--max-bytes",
            "100",
            "-q",
        ]),
        "no candidate fits in 100 bytes",
    );
    assert!(!none.exists());
    let leftovers: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

#[test]
fn error_targets_use_exit_terms_where_the_paper_s_model_falls_short_or_is_larger() {
    let tmp = tempfile::tempdir().unwrap();
    let data = s(&tmp.path().join("v.npy"));
    common::cli::simulate("veined-marble", &data, 24, 9);
    // the model search alone (a layer wins here: tests/target_layer_cost.rs)
    let target = |extra: &[&str], out: &str| {
        let file = s(&tmp.path().join(out));
        let mut args = vec!["compress", &data, "-o", &file, "-T", "12", "-P", "4"];
        args.extend_from_slice(&["--json", "-q", "--no-correction"]);
        args.extend_from_slice(extra);
        (file.clone(), run(&args))
    };
    // the most accurate paper model this sweep holds
    let (_, best) = target(&["--target-rmse", "1e-9", "--exit-terms", "0"], "none.sssf");
    common::cli::refused(&best, "--target-rmse");
    let paper_best = {
        let (_, out) = target(&["--target-psnr", "0", "--exit-terms", "0"], "any.sssf");
        ok(&out);
        let sweep = ok(&run(&[
            "sweep",
            &data,
            "-o",
            &s(&tmp.path().join("sw")),
            "-T",
            "1,2,4,8,12",
            "-P",
            "0,1,2,3,4",
            "--json",
            "-q",
            "--quantize",
            "off",
        ]));
        sweep["points"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["rmse"].as_f64().unwrap())
            .fold(f64::INFINITY, f64::min)
    };
    // below it: met with exit terms
    let goal = 0.8 * paper_best;
    let (file, out) = target(&["--target-rmse", &goal.to_string()], "exit.sssf");
    let summary = ok(&out);
    assert!(summary["exit_terms"].as_u64().unwrap() > 0, "{summary}");
    assert!(summary["rmse"].as_f64().unwrap() <= goal);
    let e = common::cli::eval_json(std::path::Path::new(&file), &data);
    let measured = e["rmse"].as_f64().unwrap();
    assert!(
        measured <= goal * (1.0 + 1e-9),
        "eval {measured} against {goal}"
    );
    // the summary's render error is eval's
    let (ps, pe) = (
        summary["spot_psnr"].as_f64().unwrap(),
        e["renders"][0]["psnr"].as_f64().unwrap(),
    );
    assert!((ps - pe).abs() <= 1e-9 * pe.abs(), "target {ps}, eval {pe}");
    // with --exit-terms 0 the same target is refused, naming the option
    let (_, out) = target(
        &["--target-rmse", &goal.to_string(), "--exit-terms", "0"],
        "no.sssf",
    );
    common::cli::refused(&out, "--target-rmse");
    // a target the paper's model meets: the file is never larger than its
    let goal = 1.3 * paper_best;
    let (_, out) = target(&["--target-rmse", &goal.to_string()], "a.sssf");
    let with = ok(&out);
    let (_, out) = target(
        &["--target-rmse", &goal.to_string(), "--exit-terms", "0"],
        "b.sssf",
    );
    let without = ok(&out);
    // (the same choice may differ by the digits of its header's pass count)
    let (a, b) = (
        with["factored_bytes"].as_u64().unwrap(),
        without["factored_bytes"].as_u64().unwrap(),
    );
    assert!(a <= b + 8, "{a} bytes with exit terms tried, {b} without");
    assert!(with["rmse"].as_f64().unwrap() <= goal);
}

#[test]
fn targets_choose_between_tucker_and_nmf_by_the_file_they_make() {
    let tmp = tempfile::tempdir().unwrap();
    let data = s(&tmp.path().join("m.npy"));
    ok(&run(&[
        "simulate", "marble", "-o", &data, "--grid", "32", "--kernel", "15", "-q",
    ]));
    let file = |name: &str| tmp.path().join(name);
    let bytes = |f: &Path| std::fs::metadata(f).unwrap().len();
    // the two methods' files (a correction layer: tests/max_abs_error.rs)
    let target = |out: &Path, extra: &[&str]| -> Value {
        let mut args = vec!["compress", &data, "-o", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--json", "-q", "--force", "--no-correction"]);
        ok(&run(&args))
    };
    let rmse = |v: &Value| v["rmse"].as_f64().unwrap();
    let tried = |v: &Value, k: u64| {
        v["ranks_tried"]
            .as_array()
            .unwrap()
            .iter()
            .any(|r| r["K"] == k)
    };

    // a loose error target: nmf rank 1 meets it in fewer bytes than any
    // tucker file does
    let loose = ["--target-rmse", "3e-3"];
    let both = target(&file("both.sssf"), &loose);
    let tucker = target(
        &file("tucker.sssf"),
        &[&loose[..], &["--method", "tucker"]].concat(),
    );
    assert_eq!(both["methods_tried"], serde_json::json!(["tucker", "nmf"]));
    assert_eq!(tucker["methods_tried"], serde_json::json!(["tucker"]));
    assert_eq!(tucker["ranks_tried"], serde_json::json!([]));
    assert_eq!(both["method"], "nmf", "{both}");
    assert!(tried(&both, both["T"].as_u64().unwrap()));
    assert!(
        both["why_method"]
            .as_str()
            .unwrap()
            .contains("smaller file")
    );
    assert!(bytes(&file("both.sssf")) < bytes(&file("tucker.sssf")));
    let e = eval_json(&file("both.sssf"), &data);
    assert!(rmse(&e) <= 3e-3 && e["rmse"] == both["rmse"], "{e}");
    // the same rank compressed on its own: the same error and size
    let k = both["T"].as_u64().unwrap().to_string();
    let alone = file("nmf-alone.sssf");
    ok(&run(&[
        "compress",
        &data,
        "-o",
        alone.to_str().unwrap(),
        "--method",
        "nmf",
        "-T",
        &k,
        "-q",
    ]));
    assert_eq!(eval_json(&alone, &data)["rmse"], e["rmse"]);
    // (the files differ in their headers' pass counts only)
    let decoded = |f: &Path, out: &str| {
        ok(&run(&["decode", &s(f), "-o", &s(&file(out)), "-q"]));
        std::fs::read(file(out)).unwrap()
    };
    assert!(decoded(&alone, "alone.npy") == decoded(&file("both.sssf"), "both.npy"));
    // its passes: the tucker run's and every rank's fit
    assert!(both["passes"].as_u64().unwrap() > tucker["passes"].as_u64().unwrap());

    // a tight one: nmf's low ranks miss it, tucker is chosen
    let tight = target(&file("tight.sssf"), &["--target-rmse", "5e-4"]);
    assert_eq!(tight["method"], "tucker", "{tight}");
    assert!(!tight["ranks_tried"].as_array().unwrap().is_empty());
    assert!(tight["why_method"].as_str().unwrap().contains("tucker"));
    assert!(rmse(&tight) <= 5e-4);

    // a size no tucker file fits in: nmf's most accurate rank within it
    let small = file("small.sssf");
    let within = target(&small, &["--max-bytes", "3000"]);
    assert_eq!(within["method"], "nmf", "{within}");
    assert!(bytes(&small) <= 3000);
    assert!(
        within["why_method"]
            .as_str()
            .unwrap()
            .contains("no tucker file")
    );
    // and with tucker alone it is refused, naming the option
    let refused = run(&[
        "compress",
        &data,
        "-o",
        &s(&file("no.sssf")),
        "--max-bytes",
        "3000",
        "--method",
        "tucker",
    ]);
    common::cli::refused(&refused, "--max-bytes");

    // --method nmf: its ranks alone, up to -T
    let only = target(
        &file("only.sssf"),
        &["--target-rmse", "1e-3", "--method", "nmf", "-T", "8"],
    );
    assert_eq!(only["methods_tried"], serde_json::json!(["nmf"]));
    assert_eq!(only["method"], "nmf");
    assert!(rmse(&only) <= 1e-3);
    assert!(
        only["ranks_tried"]
            .as_array()
            .unwrap()
            .iter()
            .all(|r| r["K"].as_u64().unwrap() <= 8)
    );
    // a target it cannot reach names what its ranks reached
    let out = run(&[
        "compress",
        &data,
        "-o",
        &s(&file("x.sssf")),
        "--target-rmse",
        "1e-7",
        "--method",
        "nmf",
        "-T",
        "2",
    ]);
    // rank 1 fitted; rank 2 ruled out by the data's spectrum, its floor
    // under the rank-2 file's RMSE
    common::cli::refused(&out, "nmf reached K = 1: RMSE");
    let said = String::from_utf8_lossy(&out.stderr);
    let needle = "nmf's K = 2 not fitted: a file of rank 2 has RMSE at least ";
    assert!(said.contains(needle), "{said}");
    let least = number_after(&said, needle);
    let fitted = nmf_rank_2(&data, &file("k2.sssf"));
    let rmse = fitted["rmse"].as_f64().unwrap();
    assert!(
        rmse >= least * (1.0 - 1e-4),
        "a rank-2 file at RMSE {rmse}, under its floor {least}"
    );
}

/// `--max-bytes` considers exit terms: within the same bytes, a file of
/// fewer Tucker terms with exit terms where it is more accurate than the
/// paper's model (measured on veined-marble 64²: RMSE 3.9e-4 against
/// 4.8e-4 at 60 KiB), and never a less accurate one.
#[test]
fn size_targets_use_exit_terms_where_they_are_more_accurate() {
    let tmp = tempfile::tempdir().unwrap();
    let data = s(&tmp.path().join("v.npy"));
    common::cli::simulate("veined-marble", &data, 64, 21);
    let target = |extra: &[&str], out: &str| {
        let file = tmp.path().join(out);
        let mut args = vec![
            "compress",
            &data,
            "-o",
            file.to_str().unwrap(),
            "--max-bytes",
            "60K",
            "--method",
            "tucker",
            "-q",
        ];
        args.extend_from_slice(extra);
        ok(&run(&args));
        let bytes = std::fs::metadata(&file).unwrap().len();
        assert!(bytes <= 60 * 1024, "{extra:?}: {bytes} bytes");
        let eval = common::cli::eval_json(&file, &data);
        // the header has no exit_terms key without them
        let exit = ok(&run(&["inspect", &s(&file), "--json"]))["exit_terms"]
            .as_u64()
            .unwrap_or(0);
        (eval["rmse"].as_f64().unwrap(), exit)
    };
    let (paper, paper_exit) = target(&["--exit-terms", "0"], "paper.sssf");
    let (any, any_exit) = target(&[], "any.sssf");
    assert_eq!(paper_exit, 0);
    assert!(
        any_exit > 0,
        "no exit terms chosen (RMSE {any} against {paper})"
    );
    assert!(
        any <= 0.9 * paper,
        "with exit terms RMSE {any}, the paper's model alone {paper}"
    );
}

/// The target modes against a grid of (T, P, S) built one by one with
/// `compress`: at an RMSE a grid file meets, the target's file is at most
/// 5% larger than the smallest grid file meeting it; within the bytes of a
/// grid file, its RMSE at most 5% above the most accurate grid file's.
#[test]
fn target_modes_are_no_worse_than_a_grid_of_files() {
    let tmp = tempfile::tempdir().unwrap();
    let data = s(&tmp.path().join("v.npy"));
    common::cli::simulate("veined-marble", &data, 64, 21);
    let compress = |extra: &[&str], out: &str| {
        let file = s(&tmp.path().join(out));
        let mut args = vec!["compress", &data, "-o", &file, "-q", "--json", "--force"];
        args.extend_from_slice(extra);
        let j = ok(&run(&args));
        let point = (
            j["factored_bytes"].as_u64().unwrap(),
            j["rmse"].as_f64().unwrap(),
        );
        (point, j["exit_term_fits"].as_u64().unwrap_or(0))
    };
    let compress_point = |extra: &[&str], out: &str| compress(extra, out).0;
    let mut grid = Vec::new();
    for t in ["4", "8", "15", "25"] {
        for p in ["2", "4"] {
            for e in ["0", "8"] {
                let point = compress_point(&["-T", t, "-P", p, "--exit-terms", e], "g.sssf");
                grid.push(((t, p, e), point));
            }
        }
    }
    let at = |t, p, e| grid.iter().find(|g| g.0 == (t, p, e)).unwrap().1;
    for (t, p, e) in [("15", "2", "8"), ("25", "2", "8")] {
        let goal = at(t, p, e).1 * 1.001;
        let best = grid
            .iter()
            .filter(|g| g.1.1 <= goal)
            .map(|g| g.1.0)
            .min()
            .unwrap();
        let rmse = format!("{goal:e}");
        let ((bytes, got), fits) =
            compress(&["--target-rmse", &rmse, "--method", "tucker"], "t.sssf");
        assert!(got <= goal, "--target-rmse {rmse}: RMSE {got}");
        // forecast starts and ceilings (target/exit.rs): a handful of fits
        // (6 to 11 measured; walking every base up from S = 4 took 13, 23)
        let fitted = format!("--target-rmse {rmse}: {fits} files with exit terms fitted");
        assert!((1..=12).contains(&fits), "{fitted}");
        assert!(
            bytes as f64 <= 1.05 * best as f64,
            "--target-rmse {rmse}: {bytes} bytes, the grid meets it in {best}"
        );
    }
    // a target's candidates come from one factorization at the largest T
    // (the sweep's), whose leading terms differ in their last bits from a
    // factorization at T alone: its file of the same (T, P, S) is a few
    // hundred bytes either way, so the limit is 2% above the grid file's
    for (t, p, e) in [("4", "2", "8"), ("25", "2", "8")] {
        let limit = (at(t, p, e).0 as f64 * 1.02) as u64;
        let best = grid
            .iter()
            .filter(|g| g.1.0 <= at(t, p, e).0)
            .map(|g| g.1.1)
            .fold(f64::INFINITY, f64::min);
        let max = limit.to_string();
        let (bytes, got) = compress_point(&["--max-bytes", &max, "--method", "tucker"], "b.sssf");
        assert!(bytes <= limit, "--max-bytes {max}: {bytes} bytes");
        assert!(
            got <= 1.05 * best,
            "--max-bytes {max}: RMSE {got}, the grid reaches {best} within it"
        );
    }
}

/// The number right after `needle` in `text`.
fn number_after(text: &str, needle: &str) -> f64 {
    let after = text
        .split(needle)
        .nth(1)
        .unwrap_or_else(|| panic!("{needle} not in {text}"));
    after.split(' ').next().unwrap().parse().unwrap()
}

/// `compress DATA -o OUT --method nmf -T 2`: its JSON summary.
fn nmf_rank_2(data: &str, out: &Path) -> serde_json::Value {
    ok(&run(&[
        "compress",
        data,
        "-o",
        &s(out),
        "--method",
        "nmf",
        "-T",
        "2",
        "--json",
        "-q",
    ]))
}
