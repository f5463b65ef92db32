//! The baselines (`--method peers`, `--method nmf`) through the same
//! interface as the paper's model: they round-trip through `decode` and
//! `eval`, their factors are non-negative, their RMSE falls as K grows, the
//! loss weighting behaves as documented, and `compare-methods` reports every
//! method's points with the keys the issue names.

mod common;

use common::cli::{ok, run, s, simulate};
use std::path::Path;

use sssfactor::dataset::{NpyDataset, RowSource};
use sssfactor::model::{AnyModel, Representation};

fn dataset(dir: &Path, preset: &str) -> String {
    let path = dir.join(format!("{preset}.npy")).display().to_string();
    simulate(preset, &path, 16, 9);
    path
}

fn read(path: &str) -> Vec<f32> {
    let d = NpyDataset::open(Path::new(path)).unwrap();
    let s = d.shape();
    let mut v = vec![0.0f32; s.rows() * s.row_len()];
    d.read_rows(0, &mut v).unwrap();
    v
}

#[test]
fn baselines_round_trip_and_improve_with_rank() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path(), "veined-marble");
    let original = read(&data);
    for method in ["peers", "nmf"] {
        let mut last = f64::INFINITY;
        for k in [1, 2, 4, 8] {
            let file = s(&tmp.path().join(format!("{method}{k}.sssf")));
            let ks = k.to_string();
            let c = ok(&run(&[
                "compress", &data, "-o", &file, "--method", method, "-T", &ks, "--json", "-q",
            ]));
            assert_eq!(c["method"], method);
            let rmse = c["rmse"].as_f64().unwrap();
            assert!(
                rmse < last,
                "{method}: RMSE {rmse} at K={k} did not fall below {last}"
            );
            last = rmse;
            // decode, and measure the decoded data independently
            let decoded = s(&tmp.path().join("decoded.npy"));
            ok(&run(&["decode", &file, "-o", &decoded, "--force", "-q"]));
            let back = read(&decoded);
            let sse: f64 = original
                .iter()
                .zip(&back)
                .map(|(a, b)| (*a as f64 - *b as f64).powi(2))
                .sum();
            let independent = (sse / original.len() as f64).sqrt();
            let e = ok(&run(&["eval", &file, "--against", &data, "--json", "-q"]));
            let er = e["rmse"].as_f64().unwrap();
            assert!(
                (er - independent).abs() <= 1e-9 * independent,
                "{er} vs {independent}"
            );
            assert!((er - rmse).abs() <= 1e-9 * rmse, "header {rmse}, eval {er}");
            assert_eq!(
                e["factored_bytes"].as_u64().unwrap(),
                std::fs::metadata(&file).unwrap().len()
            );
            // the factors are non-negative; albedo is the window sum
            let AnyModel::Nmf(model) = AnyModel::open(Path::new(&file)).unwrap() else {
                panic!("{method} opened as another model");
            };
            assert!(model.w.iter().chain(&model.h).all(|&x| x >= 0.0));
            assert!(model.scale.iter().all(|&x| x > 0.0));
            let albedo = model.albedo();
            let shape = model.shape();
            let (kd, ch) = (shape.offsets(), shape.channels());
            for row in [0, 37, shape.rows() - 1] {
                for c in 0..ch {
                    let sum: f64 = (0..kd)
                        .map(|d| back[row * kd * ch + d * ch + c] as f64)
                        .sum();
                    let a = albedo[[row / shape.w as usize, row % shape.w as usize, c]] as f64;
                    assert!(
                        (a - sum).abs() <= 1e-5 * sum.abs().max(1e-12),
                        "{a} vs {sum}"
                    );
                }
            }
            let info = ok(&run(&["inspect", &file, "--json"]));
            assert_eq!(info["method"], method);
            assert_eq!(info["T"], k);
            assert!(info["nmf"]["iterations"].as_u64().unwrap() >= 1);
        }
    }
}

#[test]
fn the_loss_weighting_is_what_the_docs_say() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path(), "chessboard4");
    let rmse = |method: &str, weight: &str| -> f64 {
        let file = s(&tmp.path().join("w.sssf"));
        let mut args = vec![
            "compress", &data, "-o", &file, "--method", method, "-T", "3", "--json", "-q",
            "--force",
        ];
        if method == "peers" {
            args.extend(["--peers-weight", weight]);
        }
        ok(&run(&args))["rmse"].as_f64().unwrap()
    };
    // weights profile^2 rescale columns only: the same problem as plain NMF
    // (and the same start), so the same model, bit for bit
    assert_eq!(rmse("peers", "profile2"), rmse("nmf", ""));
    // the unweighted remainder spends its rank on the dim far field: a worse
    // RMSE than weighting towards the data's own error
    let (none, one, two) = (
        rmse("peers", "none"),
        rmse("peers", "profile"),
        rmse("peers", "profile2"),
    );
    assert!(none > one && one > two, "{none} {one} {two}");
}

#[test]
fn compare_methods_reports_every_method() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path(), "chessboard4");
    let out = tmp.path().join("cmp");
    let (out_s, plain_s) = (s(&out), s(&tmp.path().join("plain")));
    let args = |dir: &str| {
        let grid = [
            "-T",
            "1,2,4",
            "-P",
            "2",
            "--ranks",
            "1,2,4",
            "--repeats",
            "1",
            "-q",
        ];
        let mut a = vec!["compare-methods", &data, "-o", dir];
        a.extend(grid);
        a.iter().map(|x| x.to_string()).collect::<Vec<String>>()
    };
    let run_of = |a: Vec<String>| run(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let mut json = args(&out_s);
    json.push("--json".into());
    let summary = ok(&run_of(json));
    let points = summary["points"].as_array().unwrap();
    // tucker's (T, P) twice: f32 and quantized (the default --quantize auto)
    assert_eq!(points.len(), 3 + 3 + 3 + 3);
    for p in points {
        for key in [
            "method",
            "params",
            "bytes",
            "rmse",
            "compress_seconds",
            "albedo_seconds",
        ] {
            assert!(!p[key].is_null(), "{key} missing from {p}");
        }
    }
    for m in ["tucker", "tucker-quantized", "peers", "nmf"] {
        assert_eq!(points.iter().filter(|p| p["method"] == m).count(), 3);
    }
    // each quantized point is compress's default file of its (T, P)
    let q = points
        .iter()
        .find(|p| p["method"] == "tucker-quantized" && p["params"]["T"] == 2)
        .unwrap();
    let qfile = s(&tmp.path().join("q.sssf"));
    let c = ok(&run(&[
        "compress",
        &data,
        "-o",
        &qfile,
        "-T",
        "2",
        "-P",
        "2",
        "--exit-terms",
        "0",
        "--json",
        "-q",
    ]));
    assert_eq!(q["bytes"], c["factored_bytes"]);
    assert_eq!(q["rmse"], c["rmse"]);
    // and its spot render's PSNR is what eval reports for that file
    let e = common::cli::eval_json(std::path::Path::new(&qfile), &data);
    assert_eq!(e["renders"][0]["scene"], "spot");
    let (pq, pe) = (
        q["spot_psnr"].as_f64().unwrap(),
        e["renders"][0]["psnr"].as_f64().unwrap(),
    );
    assert!(
        (pq - pe).abs() <= 1e-9 * pe.abs(),
        "compare-methods {pq}, eval {pe}"
    );
    // each point's bytes are a real file's: tucker T=2 P=2 against compress
    // (compare-methods measures f32 sections, format 1)
    let file = s(&tmp.path().join("t.sssf"));
    let c = ok(&run(&[
        "compress",
        &data,
        "-o",
        &file,
        "-T",
        "2",
        "-P",
        "2",
        "--json",
        "-q",
        "--quantize",
        "off",
        "--exit-terms",
        "0",
    ]));
    let p = points
        .iter()
        .find(|p| p["method"] == "tucker" && p["params"]["T"] == 2)
        .unwrap();
    assert_eq!(p["bytes"], c["factored_bytes"]);
    assert_eq!(p["rmse"], c["rmse"]);
    let tables = std::fs::read_to_string(out.join("tables.md")).unwrap();
    assert!(tables.contains("RMSE at matched size") && tables.contains("matched RMSE"));
    let png = std::fs::read(out.join("rmse_vs_bytes.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let svg = std::fs::read_to_string(out.join("rmse_vs_bytes.svg")).unwrap();
    assert!(svg.contains("peers") && svg.contains("file size") && svg.contains(" KB"));
    // the terminal's summary is narrow, and its matched RMSE are the JSON's
    let plain = run_of(args(&plain_s));
    ok(&plain);
    let text = String::from_utf8_lossy(&plain.stdout);
    let widest = text.lines().map(|l| l.chars().count()).max().unwrap();
    assert!(widest <= 100, "a line of {widest} characters in\n{text}");
    let at_size = &summary["rmse_at_size"][0]["methods"];
    let row = text
        .lines()
        .skip_while(|l| !l.starts_with("RMSE at matched size"))
        .nth(2)
        .unwrap_or_else(|| panic!("no matched-size row in\n{text}"));
    for v in at_size.as_array().unwrap() {
        if let Some(x) = v["rmse"].as_f64() {
            let shown = format!("{x:.3e}");
            assert!(row.contains(&shown), "{} {shown} not in {row}", v["method"]);
        }
    }
}

#[test]
fn baseline_options_are_checked() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path(), "chessboard4");
    let file = s(&tmp.path().join("x.sssf"));
    let refused = |args: &[&str], needle: &str| {
        let out = run(args);
        assert_eq!(out.status.code(), Some(1), "{out:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{needle} not in {err}");
    };
    refused(
        &[
            "compress", &data, "-o", &file, "--method", "peers", "-P", "2",
        ],
        "-P",
    );
    // a usage error (2), refused by the parser
    let out = run(&["compress", &data, "-o", &file, "--method", "nmf", "-T", "0"]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("--terms"));
    assert!(!Path::new(&file).exists());
    let out = s(&tmp.path().join("cmp"));
    refused(
        &["compare-methods", &data, "-o", &out, "--ranks", "2,0"],
        "--ranks",
    );
}

#[test]
fn hostile_baseline_files_are_refused() {
    use sssfactor::model::NmfModel;
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path(), "chessboard4");
    let file = s(&tmp.path().join("p.sssf"));
    ok(&run(&[
        "compress",
        &data,
        "-o",
        &file,
        "--method",
        "peers",
        "-T",
        "2",
        "-q",
        "--quantize",
        "off",
    ]));
    let AnyModel::Nmf(model) = AnyModel::open(Path::new(&file)).unwrap() else {
        panic!("not a baseline model");
    };
    // a negative coefficient, a zero scale: well-formed containers, refused
    for (i, part) in ["w", "scale"].iter().enumerate() {
        let (mut w, mut scale) = (model.w.clone(), model.scale.clone());
        if i == 0 {
            w[5] = -1.0;
        } else {
            scale[3] = 0.0;
        }
        let bad = NmfModel::from_parts(model.header.clone(), w, model.h.clone(), scale).unwrap();
        let path = tmp.path().join(format!("bad-{part}.sssf"));
        bad.save(&path, false).unwrap();
        let err = AnyModel::open(&path).unwrap_err().to_string();
        assert!(err.contains(&format!("section {part}")), "{err}");
        let out = run(&["eval", &s(&path), "--against", &data]);
        assert_eq!(out.status.code(), Some(1));
    }
}

/// A HALS fit stopped after every few iterations and resumed, many times,
/// writes the bytes of an uninterrupted fit; a checkpoint of another rank is
/// refused naming -T.
#[test]
fn interrupted_baseline_fits_resume_to_the_same_bytes() {
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;
    use std::time::Duration;

    use sssfactor::checkpoint::Checkpointer;
    use sssfactor::pipeline::nmf_fit::{self, Baseline, NmfOptions};
    use sssfactor::synth::{Pattern, Synthetic};

    let tmp = tempfile::tempdir().unwrap();
    let src = Synthetic::new((24, 24), (9, 9), 3, Pattern::Veins(3.0));
    let bar = common::hidden();
    for method in [Baseline::Peers, Baseline::Nmf] {
        let opts = NmfOptions {
            method,
            rank: 4,
            max_iterations: 40,
            tolerance: 1e-6,
            mem_budget: 16 << 20,
            ..Default::default()
        };
        let bytes = |m: &sssfactor::model::NmfModel, name: &str| {
            let p = tmp.path().join(name);
            m.save(&p, true).unwrap();
            std::fs::read(p).unwrap()
        };
        let (whole, stats) = nmf_fit::fit(&src, &opts, &bar).unwrap();
        assert!(stats.iterations >= 10, "{} iterations", stats.iterations);
        let reference = bytes(&whole, "whole.sssf");
        let ckpt_path = tmp.path().join("run.ckpt");
        let _ = std::fs::remove_file(&ckpt_path);
        let make = |o: &NmfOptions| {
            Checkpointer::new(
                ckpt_path.clone(),
                nmf_fit::identity(&src, o).to_json(),
                Duration::ZERO,
                Arc::new(AtomicBool::new(false)),
            )
        };
        let mut interrupted = 0;
        let result = loop {
            let ckpt = make(&opts).stop_after(3);
            let resume = if ckpt_path.exists() {
                Some(ckpt.load().unwrap())
            } else {
                None
            };
            match nmf_fit::fit_resumable(&src, &opts, &bar, &ckpt, resume) {
                Err(sssfactor::Error::Interrupted { .. }) => interrupted += 1,
                Ok((m, _)) => break m,
                Err(e) => panic!("{e}"),
            }
        };
        assert!(interrupted >= 3, "only {interrupted} interruptions");
        assert_eq!(bytes(&result, "resumed.sssf"), reference, "{method:?}");
        // a checkpoint of this run does not fit a run of another rank
        let _ = std::fs::remove_file(&ckpt_path);
        let ckpt = make(&opts).stop_after(2);
        assert!(matches!(
            nmf_fit::fit_resumable(&src, &opts, &bar, &ckpt, None),
            Err(sssfactor::Error::Interrupted { .. })
        ));
        let other = NmfOptions {
            rank: 5,
            ..opts.clone()
        };
        let Err(err) = make(&other).load() else {
            panic!("a checkpoint of rank 4 was accepted for rank 5");
        };
        let err = err.to_string();
        assert!(err.contains("K: was 4, now 5"), "{err}");
        let _ = std::fs::remove_file(&ckpt_path);
    }
}

/// A capture folder goes straight to a baseline file (converted once into a
/// working dataset, removed after): the bytes of compressing the converted
/// dataset. Target runs take folders too.
#[test]
fn capture_folders_go_straight_to_baselines_and_targets() {
    let tmp = tempfile::tempdir().unwrap();
    let folder = s(&tmp.path().join("capture"));
    simulate("chessboard4", &folder, 10, 7);
    let npy = s(&tmp.path().join("converted.npy"));
    ok(&run(&[
        "convert", &folder, "-o", &npy, "--kernel", "5", "-q",
    ]));
    let (a, b) = (s(&tmp.path().join("a.sssf")), s(&tmp.path().join("b.sssf")));
    ok(&run(&[
        "compress", &folder, "--kernel", "5", "-o", &a, "--method", "nmf", "-T", "2", "-q",
    ]));
    ok(&run(&[
        "compress", &npy, "-o", &b, "--method", "nmf", "-T", "2", "-q",
    ]));
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let t = s(&tmp.path().join("t.sssf"));
    let c = ok(&run(&[
        "compress",
        &folder,
        "--kernel",
        "5",
        "-o",
        &t,
        "--target-psnr",
        "20",
        "-T",
        "3",
        "-P",
        "2",
        "--json",
        "-q",
    ]));
    assert!(c["psnr"].as_f64().unwrap() >= 20.0);
    let left: Vec<String> = std::fs::read_dir(tmp.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("dataset") || n.starts_with('.'))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}

/// Ranks of 2 and more start their streamed iterations from HALS on a
/// sketch of the data (lib/src/pipeline/nmf_fit/sketch.rs): the fit ends
/// within 0.2% of the RMSE the streamed iterations from the mean row reach
/// (each measured here from the decoded rows; NMF's local optima differ:
/// 0.06% worse to 0.7% better on this data), in fewer passes, and the same
/// bytes for any thread count.
#[test]
fn sketched_starts_fit_as_well_in_fewer_passes() {
    use sssfactor::pipeline::nmf_fit::{self, Baseline, NmfOptions};
    use sssfactor::synth::{Pattern, Synthetic};

    let tmp = tempfile::tempdir().unwrap();
    let src = Synthetic::new((40, 40), (9, 9), 3, Pattern::Veins(5.0));
    let shape = src.shape();
    let mut data = vec![0.0f32; shape.rows() * shape.row_len()];
    src.read_rows(0, &mut data).unwrap();
    let bar = common::hidden();
    let decoded_rmse = |m: &sssfactor::model::NmfModel| -> f64 {
        let mut row = vec![0.0f32; shape.row_len()];
        let mut acc = vec![0.0f64; shape.offsets()];
        let mut sse = 0.0f64;
        for r in 0..shape.rows() {
            m.reconstruct_row(r, &mut acc, &mut row);
            let want = &data[r * shape.row_len()..][..shape.row_len()];
            sse += want
                .iter()
                .zip(&row)
                .map(|(a, b)| (*a as f64 - *b as f64).powi(2))
                .sum::<f64>();
        }
        (sse / data.len() as f64).sqrt()
    };
    let bytes = |m: &sssfactor::model::NmfModel, name: &str| {
        let p = tmp.path().join(name);
        m.save(&p, true).unwrap();
        std::fs::read(p).unwrap()
    };
    for (method, rank) in [(Baseline::Nmf, 2), (Baseline::Nmf, 4), (Baseline::Peers, 4)] {
        let opts = NmfOptions {
            method,
            rank,
            quantize: Some(0.02),
            ..Default::default()
        };
        let streamed = NmfOptions {
            sketch: false,
            ..opts.clone()
        };
        let (a, sa) = nmf_fit::fit(&src, &opts, &bar).unwrap();
        let (b, sb) = nmf_fit::fit(&src, &streamed, &bar).unwrap();
        let (ra, rb) = (decoded_rmse(&a), decoded_rmse(&b));
        assert!(
            ra <= rb * 1.002,
            "{method:?} K = {rank}: sketched {ra:e} against streamed {rb:e}"
        );
        assert!(
            (ra - a.header.fit.rmse).abs() <= 1e-6 * ra,
            "{method:?} K = {rank}: header {} decoded {ra}",
            a.header.fit.rmse
        );
        assert!(
            sa.sketch_iterations.is_some() && sb.sketch_iterations.is_none(),
            "{:?} {:?}",
            sa.sketch_iterations,
            sb.sketch_iterations
        );
        assert!(
            sa.passes < sb.passes,
            "{method:?} K = {rank}: {} passes sketched, {} streamed",
            sa.passes,
            sb.passes
        );
        let reference = bytes(&a, "one.sssf");
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let (m, _) = pool.install(|| nmf_fit::fit(&src, &opts, &bar).unwrap());
            assert_eq!(bytes(&m, "again.sssf"), reference, "{threads} threads");
        }
    }
}
