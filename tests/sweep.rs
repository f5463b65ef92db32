//! `sweep` against what it claims: each point's RMSE and bytes are those of
//! `compress -T T -P P` followed by `eval`; RMSE does not rise with T; the
//! CSV, JSON and plots are well formed; a quantized sweep measures each
//! file of its front (the target modes: tests/targets.rs).

mod common;

use common::cli::{eval_json, ok, refused, run, s, usage_error};
use common::sweeps::{dataset, find, points};
use std::path::Path;

use serde_json::Value;

#[test]
fn sweep_points_are_what_compress_and_eval_give() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path());
    let out = tmp.path().join("sweep");
    let summary = ok(&run(&[
        "sweep",
        &data,
        "-T",
        "1,3,6,10",
        "-P",
        "0,1,3,5",
        "-o",
        &s(&out),
        "--json",
        "-q",
        "--quantize",
        "off",
    ]));
    let pts = points(&summary);
    assert_eq!(pts.len(), 16);
    // auto takes gram for a sweep (exactly nested terms): one pass for the
    // Gram matrix, one for every candidate
    assert_eq!(summary["passes"], 2);
    assert_eq!(summary["solver"], "gram");
    for (t, p) in [(1, 0), (3, 1), (6, 3), (10, 5), (10, 0)] {
        let file = tmp.path().join(format!("c{t}_{p}.sssf"));
        let (ts, ps) = (t.to_string(), p.to_string());
        let c = ok(&run(&[
            "compress",
            &data,
            "-o",
            &s(&file),
            "-T",
            &ts,
            "-P",
            &ps,
            "--solver",
            "gram",
            "--quantize",
            "off",
            "--exit-terms",
            "0",
            "--json",
            "-q",
        ]));
        let e = eval_json(&file, &data);
        let pt = find(&pts, t, p);
        let (rs, re) = (pt["rmse"].as_f64().unwrap(), e["rmse"].as_f64().unwrap());
        // the same model, reconstructed by the same code
        assert!(
            (rs - re).abs() <= 1e-9 * re,
            "T={t} P={p}: sweep {rs} eval {re}"
        );
        assert!(
            (pt["max_abs_err"].as_f64().unwrap() - e["max_abs_err"].as_f64().unwrap()).abs()
                <= 1e-9 * e["max_abs_err"].as_f64().unwrap()
        );
        assert_eq!(pt["bytes"], c["factored_bytes"], "T={t} P={p}");
        assert_eq!(
            pt["bytes"].as_u64().unwrap(),
            std::fs::metadata(&file).unwrap().len()
        );
        // the spot render's PSNR is eval's for the same file
        let spot = &e["renders"][0];
        assert_eq!(spot["scene"], "spot");
        let (ps, pe) = (
            pt["spot_psnr"].as_f64().unwrap(),
            spot["psnr"].as_f64().unwrap(),
        );
        assert!(
            (ps - pe).abs() <= 1e-9 * pe.abs(),
            "T={t} P={p}: sweep {ps} eval {pe}"
        );
    }
    // RMSE does not rise with T at any P
    for p in [0, 1, 3, 5] {
        let mut last = f64::INFINITY;
        for t in [1, 3, 6, 10] {
            let r = find(&pts, t, p)["rmse"].as_f64().unwrap();
            assert!(r <= last * (1.0 + 1e-9), "P={p}: RMSE rose to {r} at T={t}");
            last = r;
        }
    }
    // the paper's solver: its own sweep agrees with its own compress (1%)
    let out1 = tmp.path().join("sweep-rank1");
    let summary = ok(&run(&[
        "sweep",
        &data,
        "-T",
        "2,5",
        "-P",
        "2",
        "-o",
        &s(&out1),
        "--json",
        "-q",
        "--solver",
        "rank1",
    ]));
    let file = tmp.path().join("r5.sssf");
    ok(&run(&[
        "compress",
        &data,
        "-o",
        &s(&file),
        "-T",
        "5",
        "-P",
        "2",
        "--solver",
        "rank1",
        "--quantize",
        "off",
        "--exit-terms",
        "0",
        "-q",
    ]));
    let e = eval_json(&file, &data);
    let r = find(&points(&summary), 5, 2)["rmse"].as_f64().unwrap();
    let re = e["rmse"].as_f64().unwrap();
    // greedy deflation: the first T terms of a T_max run are a T run's, so
    // the sweep's candidate is the file compress writes (measured equal)
    assert!((r - re).abs() <= 1e-9 * re, "rank1: sweep {r}, eval {re}");
}

fn read_png(path: &Path) -> (u32, u32) {
    let (buf, c, size) = common::read_png(path);
    // not blank: many distinct colours
    let mut seen: Vec<&[u8]> = buf.chunks(c).collect();
    seen.sort();
    seen.dedup();
    assert!(
        seen.len() > 20,
        "{}: {} colours",
        path.display(),
        seen.len()
    );
    size
}

#[test]
fn sweep_writes_csv_json_plots_and_models() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path());
    let out = tmp.path().join("sweep");
    let args = [
        "sweep",
        &data,
        "-T",
        "1,2,4",
        "-P",
        "1,2",
        "-o",
        &s(&out),
        "-q",
        "--keep-models",
        "--quantize",
        "off",
    ];
    let text = run(&args);
    assert!(text.status.success(), "{text:?}");
    let stdout = String::from_utf8_lossy(&text.stdout);
    assert!(stdout.contains("2 passes"), "{stdout}");
    // the table says which files its sizes are, the last line every file
    // written
    assert!(stdout.contains("--exit-terms 0"), "{stdout}");
    let last = stdout.lines().last().unwrap();
    for name in ["sweep.csv", "sweep.json", "plots", "report.html"] {
        assert!(last.contains(name), "{name} not in {last}");
        if name.contains('.') {
            assert!(out.join(name).is_file(), "{name} not written");
        }
    }
    assert!(!out.join("sweep_quantized.csv").exists());
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in [
        "T",
        "P",
        "rmse",
        "psnr",
        "bytes",
        "compression_ratio",
        "compress_seconds",
    ] {
        assert!(header.contains(&col), "{col} missing from {header:?}");
    }
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 6);
    let json: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    for (row, pt) in rows.iter().zip(points(&json)) {
        assert_eq!(row[col("T")], pt["T"].as_f64().unwrap());
        assert_eq!(row[col("rmse")], pt["rmse"].as_f64().unwrap());
        assert!(row[col("compress_seconds")] > 0.0);
        // every candidate's model was kept, and it is what the row describes
        let model = out.join(format!("models/T{}_P{}.sssf", pt["T"], pt["P"]));
        assert_eq!(
            std::fs::metadata(&model).unwrap().len(),
            pt["bytes"].as_u64().unwrap()
        );
        let e = eval_json(&model, &data);
        assert!((e["rmse"].as_f64().unwrap() - row[col("rmse")]).abs() <= 1e-9 * row[col("rmse")]);
    }
    // at least the smallest file is on the bytes front
    let smallest = rows
        .iter()
        .min_by(|a, b| a[col("bytes")].total_cmp(&b[col("bytes")]))
        .unwrap();
    assert_eq!(smallest[col("pareto_bytes")], 1.0);
    for stem in [
        "rmse_vs_T",
        "ratio_vs_T",
        "rmse_vs_P",
        "pareto_bytes",
        "pareto_seconds",
    ] {
        assert_eq!(read_png(&out.join(format!("{stem}.png"))), (900, 600));
        let svg = std::fs::read_to_string(out.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(
            svg.contains("RMSE") || svg.contains("compression ratio"),
            "{stem}"
        );
    }
    let svg = std::fs::read_to_string(out.join("rmse_vs_T.svg")).unwrap();
    assert!(svg.contains("T (terms)") && svg.contains("P = 2"));
    // a second sweep into the same directory is refused without --force
    refused(&run(&args), "sweep.csv");
}

#[test]
fn a_sweep_quantizes_its_front_and_measures_each_file() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path());
    let out = tmp.path().join("sweep");
    let summary = ok(&run(&[
        "sweep",
        &data,
        "-T",
        "1,2,4,8",
        "-P",
        "1,2,3",
        "-o",
        &s(&out),
        "-q",
        "--json",
        "--keep-models",
    ]));
    let pts = points(&summary);
    let quantized = summary["quantized_points"].as_array().unwrap();
    let front: Vec<&Value> = pts.iter().filter(|p| p["pareto_bytes"] == true).collect();
    assert_eq!(
        quantized.len(),
        front.len(),
        "one quantized file per front candidate"
    );
    // one fitting pass each, after gram's and the sweep's
    assert_eq!(summary["passes"], 2 + front.len());
    for (q, f) in quantized.iter().zip(&front) {
        assert_eq!((&q["T"], &q["P"]), (&f["T"], &f["P"]));
        let (qr, fr) = (q["rmse"].as_f64().unwrap(), f["rmse"].as_f64().unwrap());
        assert!(
            qr <= fr * (1.02f64).sqrt(),
            "{q}: RMSE {qr} against f32 {fr}"
        );
        assert!(
            q["bytes"].as_u64().unwrap() * 2 < f["bytes"].as_u64().unwrap(),
            "{q}"
        );
        // the kept file is the point: its bytes, and eval's RMSE
        let model = out.join(format!("models/T{}_P{}.quantized.sssf", q["T"], q["P"]));
        assert_eq!(
            std::fs::metadata(&model).unwrap().len(),
            q["bytes"].as_u64().unwrap()
        );
        let e = eval_json(&model, &data);
        assert!((e["rmse"].as_f64().unwrap() - qr).abs() <= 1e-9 * qr);
    }
    let csv = std::fs::read_to_string(out.join("sweep_quantized.csv")).unwrap();
    assert_eq!(csv.lines().count(), quantized.len() + 1);
}

#[test]
fn bad_sweep_options_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path());
    let out = s(&tmp.path().join("sw"));
    usage_error(
        &run(&["sweep", &data, "-T", "0,2", "-o", &out, "-q"]),
        "--terms",
    );
    refused(&run(&["sweep", &data, "-P", "40", "-o", &out, "-q"]), "-P");
    // more candidates than spill files allowed: refused before any pass
    let many: Vec<String> = (1..=130).map(|t| t.to_string()).collect();
    refused(
        &run(&[
            "sweep",
            &data,
            "-T",
            &many.join(","),
            "-P",
            "0,1,2,3",
            "-o",
            &out,
            "-q",
        ]),
        "candidates",
    );
    let file = s(&tmp.path().join("x.sssf"));
    usage_error(
        &run(&["compress", &data, "-o", &file, "--target-rmse", "0", "-q"]),
        "--target-rmse",
    );
    usage_error(
        &run(&[
            "compress",
            &data,
            "-o",
            &file,
            "--target-rmse",
            "1",
            "-T",
            "0",
            "-q",
        ]),
        "--terms",
    );
    let both = run(&[
        "compress",
        &data,
        "-o",
        &file,
        "--target-rmse",
        "1e-3",
        "--max-bytes",
        "1M",
    ]);
    assert_eq!(both.status.code(), Some(2), "two targets are a usage error");
}
