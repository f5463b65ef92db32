//! The promises of a quantized file, measured from decoded arrays the way a
//! user would check them (docs/guarantees.md): quantizing adds at most the
//! documented 2% to the MSE of the same options' f32 file, with and without
//! exit terms, for every method and at every degree the target modes try;
//! dim rows keep their precision; tiny constants write readable files; a
//! file with exit terms is the same for any budget and thread count; exit
//! terms render sharper. Nothing here reads the header's own claims except
//! to check them against the arrays.

mod common;

use std::path::{Path, PathBuf};

use common::cli::{ok, run, s, simulate};
use sssfactor::dataset::{NpyDataset, RowSource};
use sssfactor::model::{AnyModel, Representation};

/// The figure README.md and docs/guarantees.md state (not the library's
/// constant: if either changed, this should fail).
const DOCUMENTED_BUDGET: f64 = 0.02;

/// Every value of `data` and of `model` decoded, in f64.
fn arrays(model: &Path, data: &Path) -> (Vec<f64>, Vec<f64>) {
    let m = AnyModel::open(model).unwrap();
    let decoded: Vec<f64> = m.decode_all().iter().map(|&v| v as f64).collect();
    let d = NpyDataset::open(data).unwrap();
    let values: Vec<f64> = common::read_all(&d).iter().map(|&v| v as f64).collect();
    assert_eq!(decoded.len(), values.len());
    (decoded, values)
}

/// Per-row squared errors of `model` against `data` (rows of `len`), and
/// per-row sums of squares of the data.
fn row_errors(model: &Path, data: &Path, len: usize) -> (Vec<f64>, Vec<f64>) {
    let (decoded, values) = arrays(model, data);
    let sse = decoded
        .chunks(len)
        .zip(values.chunks(len))
        .map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum())
        .collect();
    let norm = values
        .chunks(len)
        .map(|b| b.iter().map(|y| y * y).sum())
        .collect();
    (sse, norm)
}

/// `compress DATA -o OUT -q --force OPTS...`, asserted to succeed.
fn compress(data: &Path, out: &Path, opts: &[&str]) {
    let (d, o) = (s(data), s(out));
    let mut args = vec!["compress", &d, "-o", &o, "-q", "--force"];
    args.extend_from_slice(opts);
    ok(&run(&args));
}

struct Pair {
    quantized: PathBuf,
    f32: PathBuf,
    len: usize,
}

/// `compress DATA OPTS` twice: as is (quantized) and with `--quantize off`.
fn pair(dir: &Path, name: &str, data: &Path, opts: &[&str]) -> Pair {
    let quantized = dir.join(format!("{name}-q.sssf"));
    let f32 = dir.join(format!("{name}-f.sssf"));
    compress(data, &quantized, opts);
    compress(data, &f32, &[opts, &["--quantize", "off"][..]].concat());
    let shape = NpyDataset::open(data).unwrap().shape();
    Pair {
        quantized,
        f32,
        len: shape.row_len(),
    }
}

/// MSE(quantized file) / MSE(f32 file) − 1, from the decoded arrays.
fn added(p: &Pair, data: &Path) -> f64 {
    let sse = |m: &Path| {
        let (a, b) = arrays(m, data);
        a.iter().zip(&b).map(|(x, y)| (x - y).powi(2)).sum::<f64>()
    };
    let (q, f) = (sse(&p.quantized), sse(&p.f32));
    if f > 0.0 {
        q / f - 1.0
    } else if q > 0.0 {
        f64::INFINITY
    } else {
        0.0
    }
}

fn npy(dir: &Path, name: &str, shape: [usize; 5], values: &[f32]) -> PathBuf {
    let path = dir.join(name);
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    common::write_raw_npy(&path, "<f4", shape, &bytes);
    path
}

#[test]
fn quantizing_adds_at_most_the_budget_on_the_presets() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let mut worst = (0.0f64, String::new());
    for preset in ["chessboard4", "veined-marble", "marble"] {
        let data = dir.join(format!("{preset}.npy"));
        simulate(preset, &s(&data), 32, 15);
        let mut runs: Vec<Vec<&str>> = vec![
            // the default (T 15, P 2, 8 exit terms)
            vec![],
            vec!["-T", "15", "-P", "4", "--exit-terms", "0"],
            vec!["-T", "8", "-P", "7", "--exit-terms", "0"],
            vec!["-T", "8", "-P", "3", "--exit-terms", "8"],
            vec!["-T", "4", "-P", "2", "--exit-terms", "8"],
        ];
        if preset == "chessboard4" {
            runs.push(vec!["--method", "peers", "-T", "4"]);
            runs.push(vec!["--method", "nmf", "-T", "4"]);
        }
        for (i, opts) in runs.iter().enumerate() {
            let p = pair(dir, &format!("{preset}-{i}"), &data, opts);
            let a = added(&p, &data);
            assert!(
                a <= DOCUMENTED_BUDGET,
                "{preset} {opts:?}: quantizing added {:.2}% to the f32 file's MSE",
                a * 100.0
            );
            if a > worst.0 {
                worst = (a, format!("{preset} {opts:?}"));
            }
        }
    }
    eprintln!("largest addition: {:.2}% ({})", worst.0 * 100.0, worst.1);
}

#[test]
fn quantizing_adds_at_most_the_budget_on_hard_cases() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let base = dir.join("base.npy");
    common::cli::generate(&base, "12", "7");
    let rd = common::read_all(&NpyDataset::open(&base).unwrap());
    let peak = rd.iter().fold(0.0f32, |m, &v| m.max(v));
    let shape = [12, 12, 7, 7, 3];
    // rows of few distinct values, fitted at degree 12
    let few: Vec<f32> = rd.iter().map(|&v| (2.0 * v * 50.0).round() / 2.0).collect();
    let few = npy(dir, "few.npy", shape, &few);
    let p = pair(dir, "few", &few, &["-T", "15", "-P", "12"]);
    let a = added(&p, &few);
    assert!(
        a <= DOCUMENTED_BUDGET,
        "few-valued rows at P = 12: +{:.2}%",
        a * 100.0
    );
    // rows spanning 1e-30 to 1e30: the budget, and each row's precision
    let mut rng = common::Rng(30);
    let scales: Vec<f64> = (0..144).map(|_| 10f64.powf(30.0 * rng.next())).collect();
    let wide: Vec<f32> = rd
        .iter()
        .enumerate()
        .map(|(i, &v)| (v as f64 / peak as f64 * scales[i / (7 * 7 * 3)]) as f32)
        .collect();
    let wide = npy(dir, "wide.npy", shape, &wide);
    // with exit terms too: one row holds the error, where the whole
    // model's budget is not measured but kept with f32 sections
    for opts in [
        &["--exit-terms", "8"][..],
        &["-T", "15", "-P", "12", "--exit-terms", "4"],
    ] {
        let data = if opts.len() == 2 { &wide } else { &few };
        let p = pair(dir, "exit", data, opts);
        let a = added(&p, data);
        assert!(
            a <= DOCUMENTED_BUDGET,
            "{opts:?} on {}: +{:.2}%",
            data.display(),
            a * 100.0
        );
    }
    let p = pair(dir, "wide", &wide, &[]);
    let a = added(&p, &wide);
    assert!(
        a <= DOCUMENTED_BUDGET,
        "rows of 1e-30..1e30: +{:.2}%",
        a * 100.0
    );
    let (q, norm) = row_errors(&p.quantized, &wide, p.len);
    let (f, _) = row_errors(&p.f32, &wide, p.len);
    let relative = |e: &[f64]| {
        e.iter()
            .zip(&norm)
            .map(|(e, n)| (e / n).sqrt())
            .sum::<f64>()
            / e.len() as f64
    };
    let (rq, rf) = (relative(&q), relative(&f));
    assert!(
        rq <= 1.05 * rf,
        "dim rows lost their precision: mean per-row relative RMSE {rq} against the f32 file's {rf}"
    );
}

#[test]
fn tiny_constants_write_files_their_own_readers_take() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    for c in [1e-35f32, 1e-38, 0.0] {
        let data = npy(dir, "c.npy", [4, 4, 3, 3, 3], &[c; 4 * 4 * 27]);
        let out = dir.join("c.sssf");
        compress(&data, &out, &[]);
        let inspect = ok(&run(&["inspect", &s(&out), "--json"]));
        // every number of the header is a number (JSON has no NaN: a
        // non-finite value would be null)
        fn no_null(v: &serde_json::Value, at: &str) {
            match v {
                serde_json::Value::Null => panic!("{at} is null"),
                serde_json::Value::Object(m) => {
                    m.iter().for_each(|(k, v)| no_null(v, &format!("{at}.{k}")))
                }
                serde_json::Value::Array(a) => a.iter().for_each(|v| no_null(v, at)),
                _ => {}
            }
        }
        assert!(
            inspect["quantization"].is_object(),
            "constant {c}: quantized (nothing to lose)"
        );
        no_null(
            &inspect["quantization"],
            &format!("constant {c}: quantization"),
        );
        no_null(&inspect["fit"], &format!("constant {c}: fit"));
        let decoded = dir.join("c-decoded.npy");
        ok(&run(&[
            "decode",
            &s(&out),
            "-o",
            &s(&decoded),
            "-q",
            "--force",
        ]));
        let (a, b) = arrays(&out, &data);
        let err = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(err <= c as f64 * 1e-6, "constant {c}: error {err}");
    }
}

#[test]
fn exit_terms_give_the_same_bytes_for_any_budget_and_threads() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    // 48 x 48 rows of 15 x 15 x 3: 64 rows a chunk, 36 chunks
    let data = dir.join("vm.npy");
    simulate("veined-marble", &s(&data), 48, 15);
    let mut files = Vec::new();
    for (budget, threads) in [("1G", "2"), ("64M", "2"), ("1G", "1"), ("40M", "1")] {
        let out = dir.join(format!("vm-{budget}-{threads}.sssf"));
        let opts = [
            "-T",
            "8",
            "-P",
            "2",
            "--exit-terms",
            "4",
            "--solver",
            "gram",
        ];
        compress(
            &data,
            &out,
            &[&opts[..], &["--mem-budget", budget, "--threads", threads]].concat(),
        );
        files.push((budget, threads, std::fs::read(&out).unwrap()));
    }
    let m = AnyModel::open(&dir.join("vm-1G-2.sssf")).unwrap();
    assert_eq!(m.header().exit_terms, 4, "the exit terms were kept");
    for (budget, threads, bytes) in &files[1..] {
        assert!(
            *bytes == files[0].2,
            "--mem-budget {budget} --threads {threads} wrote another file than 1G, 2"
        );
    }
}

#[test]
fn exit_terms_render_veins_sharper_under_the_spot_light() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let data = dir.join("vm.npy");
    simulate("veined-marble", &s(&data), 48, 15);
    let spot = |opts: &[&str], name: &str| {
        let out = dir.join(name);
        compress(&data, &out, opts);
        let eval = common::cli::eval_json(&out, &s(&data));
        let renders = eval["renders"].as_array().unwrap().clone();
        let spot = renders.iter().find(|r| r["scene"] == "spot").unwrap();
        (
            spot["psnr"].as_f64().unwrap(),
            std::fs::metadata(&out).unwrap().len(),
        )
    };
    let (plain, plain_bytes) = spot(&["-T", "8", "-P", "3", "--exit-terms", "0"], "plain.sssf");
    let (exit, exit_bytes) = spot(&["-T", "8", "-P", "3", "--exit-terms", "8"], "exit.sssf");
    eprintln!("spot PSNR {plain:.2} dB ({plain_bytes} B) -> {exit:.2} dB ({exit_bytes} B)");
    // measured: 32.4 -> 45.2 dB for 46% more bytes
    assert!(
        exit >= plain + 6.0,
        "exit terms: spot render {exit:.2} dB against {plain:.2} dB without"
    );
}

/// A file whose shared steps sit on their floors (one ill-conditioned row
/// with colour coefficients in the thousands holds the β step) still
/// quantizes: its rows are held tighter in the next pass, not the whole
/// file given up to f32 sections. Measured from the decoded arrays.
#[test]
fn an_ill_conditioned_row_does_not_send_the_file_to_f32_sections() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("v.npy");
    simulate("veined-marble", &s(&data), 64, 21);
    let p = pair(
        tmp.path(),
        "p7",
        &data,
        &["-T", "25", "-P", "7", "--exit-terms", "0"],
    );
    let header = AnyModel::open(&p.quantized).unwrap().header().clone();
    assert!(header.quantization.is_some(), "written with f32 sections");
    let (q, f) = (file_len(&p.quantized), file_len(&p.f32));
    assert!(q * 3 < f * 2, "{q} bytes quantized against {f} as f32");
    let a = added(&p, &data);
    assert!(a <= DOCUMENTED_BUDGET, "quantizing added {:.2}%", a * 100.0);
    // and each row within its own bound: 1 + 8 × budget at most of its
    // unquantized error (the f32 file's), or of its share of the floor
    let (sq, norm) = row_errors(&p.quantized, &data, p.len);
    let (sf, _) = row_errors(&p.f32, &data, p.len);
    let median = {
        let mut rel: Vec<f64> = sf
            .iter()
            .zip(&norm)
            .map(|(e, n)| e / n.max(1e-300))
            .collect();
        rel.sort_by(f64::total_cmp);
        rel[rel.len() / 2]
    };
    for (i, ((q, f), n)) in sq.iter().zip(&sf).zip(&norm).enumerate() {
        let own = f.max(median / 16.0 * n) + n * 2f64.powi(-40);
        assert!(
            *q <= f + 8.0 * DOCUMENTED_BUDGET * own * 1.01,
            "row {i}: {q} against {f}"
        );
    }
}

fn file_len(p: &Path) -> u64 {
    std::fs::metadata(p).unwrap().len()
}
