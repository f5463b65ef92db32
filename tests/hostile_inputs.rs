//! Hostile inputs (docs/robustness.md) that claim more than they hold: no
//! file or image claiming a huge shape grows the process past 300 MiB,
//! bounds on values and sizes are usage or option errors, and each refusal
//! is exit status 1 (2 for a usage error) with a message that names the
//! culprit and shows the bad token.

mod common;

use std::path::Path;
use std::time::Duration;

use common::cli::{ok, run, s};
use common::forge::{Container, Raw};
use common::hostile::{Fixture, MOST, measured, refused_within};

/// A valid version-1 model whose header claims `h` x `w` light points,
/// its sections zeros compressed to a few KB: checksums all right.
fn claiming(model: &Path, h: u64, w: u64) -> Vec<u8> {
    let mut c = Container::parse(&std::fs::read(model).unwrap());
    assert_eq!(c.major, 1, "an unquantized model");
    let shape = &mut c.header["shape"];
    let old_n = shape[0].as_u64().unwrap() * shape[1].as_u64().unwrap();
    shape[0] = h.into();
    shape[1] = w.into();
    let n = h * w;
    for sec in &mut c.sections {
        let Raw::Bytes(b) = &sec.raw else {
            unreachable!()
        };
        // per-row sections grow with the rows; g and h do not
        let len = b.len() as u64;
        if len.is_multiple_of(old_n) && !["g", "h"].contains(&sec.name.as_str()) {
            sec.raw = Raw::Zeros(len / old_n * n);
        }
    }
    c.build(false)
}

#[test]
fn a_file_claiming_a_huge_shape_is_refused_before_it_is_decoded() {
    let f = Fixture::new();
    ok(&run(&[
        "compress",
        &f.p("d.npy"),
        "-o",
        &f.p("v1.sssf"),
        "-T",
        "2",
        "-P",
        "1",
        "--quantize",
        "off",
        "-q",
    ]));
    let forged = f.path("huge.sssf");
    std::fs::write(&forged, claiming(&f.path("v1.sssf"), 6000, 6000)).unwrap();
    let size = std::fs::metadata(&forged).unwrap().len();
    assert!(size < 200_000, "{size} bytes");
    // header-only: inspect shows it without decoding a section
    let m = measured(&["inspect", &s(&forged)]);
    assert_eq!(m.code, Some(0), "{}", m.stderr);
    assert!(m.peak_bytes < MOST, "inspect: {} MiB", m.peak_bytes >> 20);
    let shown = ok(&run(&["inspect", &s(&forged), "--json"]));
    assert_eq!(shown["shape"][0], 6000);
    // everything that decodes checks the budget first
    let out = f.p("out.npy");
    let out_exr = f.p("out.exr");
    let (m_, d) = (s(&forged), f.p("d.npy"));
    let scene = f.p("spot.toml");
    for args in [
        vec!["decode", &m_, "-o", &out, "--mem-budget", "64M"],
        vec!["decode", &m_, "-o", &out],
        vec!["eval", &m_, "--against", &d, "--mem-budget", "64M"],
        vec![
            "render",
            &scene,
            "--material",
            &m_,
            "-o",
            &out_exr,
            "--mem-budget",
            "64M",
        ],
        vec!["albedo", &m_, "-o", &out_exr, "--mem-budget", "64M"],
    ] {
        let m = measured(&args);
        refused_within(&m, 1, &["--mem-budget", "huge.sssf"]);
        assert!(!Path::new(&out).exists());
    }
}

/// A copy of a capture's first image whose header claims `w` x `h` pixels
/// (data and display windows patched), a few KB whatever it claims.
fn exr_claiming(image: &[u8], w: i32, h: i32) -> Vec<u8> {
    let mut b = image.to_vec();
    for name in [&b"dataWindow\0box2i\0"[..], b"displayWindow\0box2i\0"] {
        let at = b.windows(name.len()).position(|x| x == name).unwrap() + name.len();
        assert_eq!(i32::from_le_bytes(b[at..at + 4].try_into().unwrap()), 16);
        for (i, v) in [0, 0, w - 1, h - 1].into_iter().enumerate() {
            b[at + 4 + 4 * i..at + 8 + 4 * i].copy_from_slice(&v.to_le_bytes());
        }
    }
    b
}

#[test]
fn images_claiming_huge_sizes_are_refused_before_their_pixels() {
    let f = Fixture::new();
    let cap = f.capture();
    let manifest = cap.join("capture.json");
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    let files: Vec<String> = m["images"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["file"].as_str().unwrap().to_string())
        .collect();
    let original = std::fs::read(cap.join(&files[0])).unwrap();
    for file in &files {
        std::fs::write(cap.join(file), exr_claiming(&original, 20000, 20000)).unwrap();
    }
    // the images disagree with the manifest
    let out = f.p("c.npy");
    let r = measured(&["convert", &s(&cap), "-o", &out, "--kernel", "5"]);
    refused_within(&r, 1, &["20000 x 20000", "the manifest says"]);
    // the manifest agrees: the budget refuses before any pixel is decoded
    m["width"] = 20000.into();
    m["height"] = 20000.into();
    std::fs::write(&manifest, m.to_string()).unwrap();
    let r = measured(&["convert", &s(&cap), "-o", &out, "--kernel", "5"]);
    refused_within(&r, 1, &["--mem-budget", "20000 x 20000"]);
    let r = measured(&["compress", &s(&cap), "-o", &f.p("x.sssf"), "--kernel", "5"]);
    refused_within(&r, 1, &["--mem-budget", "20000 x 20000"]);
    // a render to compare that claims 20000 x 20000
    let big = f.path("big.exr");
    std::fs::write(&big, exr_claiming(&original, 20000, 20000)).unwrap();
    let r = measured(&["compare", &s(&big), &s(&big)]);
    refused_within(&r, 1, &["big.exr", "claims 20000 x 20000"]);
    assert!(!Path::new(&out).exists());
}

#[test]
fn bounds_on_threads_thresholds_and_sizes_are_usage_or_option_errors() {
    let f = Fixture::new();
    let m = measured(&["--threads", "5000", "inspect", &f.p("m.sssf")]);
    refused_within(&m, 1, &["--threads", "5000", "per core"]);
    let exr = f.p("a.exr");
    ok(&run(&[
        "render",
        &f.p("spot.toml"),
        "--material",
        &f.p("m.sssf"),
        "-o",
        &exr,
    ]));
    for bad in ["nan", "inf", "-1"] {
        let r = measured(&["compare", &exr, &exr, &format!("--fail-above={bad}")]);
        refused_within(&r, 2, &["--fail-above"]);
    }
    for (opt, bad) in [("--scale", "0"), ("--scale", "nan")] {
        let r = measured(&["compare", &exr, &exr, opt, bad]);
        refused_within(&r, 2, &[opt]);
    }
    // validated before any compression, and nothing left behind
    let dir = f.path("cmp");
    let r = measured(&[
        "compare-methods",
        &f.p("d.npy"),
        "-o",
        &s(&dir),
        "--sizes",
        "0",
    ]);
    refused_within(&r, 2, &["--sizes"]);
    // refused after the folder was made: it goes again
    let r = measured(&[
        "compare-methods",
        &f.p("d.npy"),
        "-o",
        &s(&dir),
        "--ranks",
        "0",
    ]);
    refused_within(&r, 1, &["--ranks"]);
    assert!(!dir.exists(), "an option error left {}", dir.display());
    let r = measured(&["sweep", &f.p("d.npy"), "-o", &s(&dir), "-T", "0"]);
    assert!(matches!(r.code, Some(1 | 2)), "{}", r.stderr);
    assert!(!dir.exists(), "an option error left {}", dir.display());
}

#[test]
fn values_beyond_what_float32_reconstructs_are_refused_by_position() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("big.npy");
    // finite float32 values up to 3.4e38: a model would overflow
    let shape = [4usize, 4, 3, 3, 3];
    let n: usize = shape.iter().product();
    let mut bytes = Vec::new();
    for i in 0..n {
        let v = if i == 100 {
            3.4e38f32
        } else {
            1.0 + (i % 7) as f32
        };
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    common::write_raw_npy(&data, "<f4", shape, &bytes);
    let out = dir.path().join("big.sssf");
    let m = measured(&["compress", &s(&data), "-o", &s(&out), "-T", "1", "-q"]);
    // element 100: row 100 / 27 = 3 (iy 0, ix 3), offset 19 / 3 = 6 (dy 2, dx 0), channel 1
    refused_within(
        &m,
        1,
        &["big.npy", "3.4", "iy=0, ix=3", "dy=2, dx=0", "channel 1"],
    );
    assert!(!out.exists());
}

#[test]
fn messages_say_what_a_file_is_and_show_the_bad_token() {
    let dir = tempfile::tempdir().unwrap();
    // a checkpoint where a model is wanted
    let src = sssfactor::synth::Synthetic::new(
        (40, 40),
        (15, 15),
        3,
        sssfactor::synth::Pattern::Veins(3.0),
    );
    let opts = sssfactor::pipeline::CompressOptions {
        terms: 4,
        degree: 2,
        solver: sssfactor::solve::Solver::Gram,
        mem_budget: 16 << 20,
        ..Default::default()
    };
    let ckpt_path = dir.path().join("run.ckpt");
    let ckpt = sssfactor::checkpoint::Checkpointer::new(
        ckpt_path.clone(),
        sssfactor::pipeline::identity(&src, &opts).to_json(),
        Duration::ZERO,
        std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false)),
    )
    .stop_after(2);
    let r = sssfactor::pipeline::compress_resumable(&src, &opts, &common::hidden(), &ckpt, None);
    assert!(
        matches!(r, Err(sssfactor::Error::Interrupted { .. })),
        "{:?}",
        r.err()
    );
    let out = s(&dir.path().join("x.npy"));
    let out_exr = s(&dir.path().join("x.exr"));
    for args in [
        vec!["decode", &s(&ckpt_path), "-o", &out],
        vec!["albedo", &s(&ckpt_path), "-o", &out_exr],
    ] {
        let m = measured(&args);
        refused_within(
            &m,
            1,
            &["run.ckpt", "a checkpoint of an interrupted compression"],
        );
    }
    // .npy headers: the offending token, not an empty one
    let npy = dir.path().join("bad.npy");
    for (dict, token) in [
        (
            "{'descr': '<f4', 'fortran_order': False, 'shape': (2, -3, 3, 3, 1), }",
            "'-3'",
        ),
        (
            "{'descr': '<f4', 'fortran_order': 'no', 'shape': (2, 3, 3, 3, 1), }",
            "''no''",
        ),
    ] {
        let mut bytes = vec![0x93, b'N', b'U', b'M', b'P', b'Y', 1, 0];
        let text = format!("{dict:<118}\n");
        bytes.extend_from_slice(&(text.len() as u16).to_le_bytes());
        bytes.extend_from_slice(text.as_bytes());
        bytes.extend_from_slice(&[0u8; 2 * 3 * 3 * 3 * 4]);
        std::fs::write(&npy, bytes).unwrap();
        let m = measured(&["compress", &s(&npy), "-o", &s(&dir.path().join("y.sssf"))]);
        refused_within(&m, 1, &["bad.npy", token]);
    }
    // a header error is the header's, not the first section's
    let model = dir.path().join("m.sssf");
    ok(&run(&[
        "generate",
        "-o",
        &s(&dir.path().join("d.npy")),
        "--grid",
        "6",
        "--kernel",
        "3",
        "-q",
    ]));
    ok(&run(&[
        "compress",
        &s(&dir.path().join("d.npy")),
        "-o",
        &s(&model),
        "-T",
        "1",
        "-q",
    ]));
    let mut c = Container::parse(&std::fs::read(&model).unwrap());
    c.header.as_object_mut().unwrap().remove("method");
    let forged = dir.path().join("nomethod.sssf");
    std::fs::write(&forged, c.build(false)).unwrap();
    let m = measured(&["inspect", &s(&forged)]);
    refused_within(&m, 1, &["nomethod.sssf", "header: missing field `method`"]);
    assert!(!m.stderr.contains("section '"), "{}", m.stderr);
}

/// Forged steps behind valid checksums (finite codes, but steps so large
/// that the values they make, or their products, overflow): whatever a
/// command writes holds only finite values, and a command that would write
/// a NaN or an infinity refuses, writing nothing and naming the file.
#[test]
fn no_output_holds_a_non_finite_value() {
    use sssfactor::dataset::NpyDataset;
    use sssfactor::render::image::FloatImage;
    let f = Fixture::new();
    let model = f.path("m.sssf");
    let (scene, dec, exr) = (f.p("spot.toml"), f.p("dec.npy"), f.p("r.exr"));
    let mut refused = 0;
    for (key, value) in [
        ("f_step", 1e15),
        ("f_step", 1e30),
        ("f_step", 1e36),
        ("beta_step", 1e30),
        ("beta_step", 1e37),
    ] {
        let mut c = Container::parse(&std::fs::read(&model).unwrap());
        assert!(c.header["quantization"].get(key).is_some(), "{key}");
        c.header["quantization"][key] = serde_json::json!(value);
        let forged = f.path(&format!("forged-{key}-{value:e}.sssf"));
        std::fs::write(&forged, c.build(false)).unwrap();
        let forged = s(&forged);
        let runs = [
            vec!["decode", forged.as_str(), "-o", dec.as_str(), "--force"],
            vec![
                "render",
                scene.as_str(),
                "--material",
                forged.as_str(),
                "-o",
                exr.as_str(),
                "--force",
            ],
        ];
        for (args, out) in runs.iter().zip([dec.as_str(), exr.as_str()]) {
            let _ = std::fs::remove_file(out);
            let m = measured(args);
            match m.code {
                Some(0) => {
                    let values = if out.ends_with(".npy") {
                        common::read_all(&NpyDataset::open(Path::new(out)).unwrap())
                    } else {
                        FloatImage::read_exr(Path::new(out)).unwrap().pixels
                    };
                    let bad = values.iter().filter(|v| !v.is_finite()).count();
                    assert_eq!(
                        bad, 0,
                        "{key} {value:e}: {args:?} wrote {bad} non-finite values"
                    );
                }
                Some(1) => {
                    refused += 1;
                    assert!(
                        m.stderr.contains(out) || m.stderr.contains(&forged),
                        "{key} {value:e}: {args:?}: {}",
                        m.stderr
                    );
                    assert!(
                        !Path::new(out).exists(),
                        "{key} {value:e}: {args:?} wrote {out}"
                    );
                }
                other => panic!("{key} {value:e}: {args:?}: {other:?} {}", m.stderr),
            }
        }
    }
    assert!(refused > 0, "some forgery overflows");
}

/// Names from a capture manifest (files, channels) reach the terminal
/// shown, never sent: an escape sequence in one cannot clear the screen or
/// retitle the window of whoever reads the message.
#[test]
fn untrusted_names_never_reach_the_terminal_raw() {
    let f = Fixture::new();
    let cap = f.capture();
    let manifest = cap.join("capture.json");
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    let evil = "img\u{1b}[2J\u{1b}]0;PWNED\u{7}.exr";
    m["images"][0]["file"] = serde_json::json!(evil);
    m["channels"][0] = serde_json::json!("R\u{1b}[31m");
    std::fs::write(&manifest, serde_json::to_vec(&m).unwrap()).unwrap();
    for on_bad in ["error", "skip"] {
        let out = run(&[
            "convert",
            &s(&cap),
            "-o",
            &f.p(&format!("c-{on_bad}.npy")),
            "--kernel",
            "5",
            "--on-bad-image",
            on_bad,
        ]);
        for text in [&out.stdout, &out.stderr] {
            let text = String::from_utf8_lossy(text);
            assert!(
                !text.contains('\u{1b}') && !text.contains('\u{7}'),
                "{on_bad}: {text:?}"
            );
        }
    }
}

/// A small-window model claiming many rows (4000 × 4000 lights, a 1 × 1
/// window, one channel: 16 M rows of a few bytes each, zeros compressed to
/// KB): under `--mem-budget 256M` every command that decodes it refuses
/// before decompressing, under 300 MiB, naming the budget as given; under
/// the default budget it is decoded within it.
#[test]
fn a_file_claiming_many_small_rows_is_held_to_the_budget() {
    let f = Fixture::new();
    let data = f.path("k1.npy");
    ok(&run(&[
        "generate",
        "-o",
        &s(&data),
        "--grid",
        "8",
        "--kernel",
        "1",
        "--channels",
        "1",
        "-q",
    ]));
    let small = f.path("k1.sssf");
    ok(&run(&[
        "compress",
        &s(&data),
        "-o",
        &s(&small),
        "-T",
        "1",
        "-P",
        "0",
        "--quantize",
        "off",
        "-q",
    ]));
    let forged = f.path("many.sssf");
    std::fs::write(&forged, claiming(&small, 4000, 4000)).unwrap();
    let (m_, out, out_exr, scene) = (s(&forged), f.p("out.npy"), f.p("out.exr"), f.p("spot.toml"));
    // each command under a 256 MiB budget: refused, the budget named as
    // given (the file and its sections twice need about 640 MB)
    for mut args in [
        vec!["decode", m_.as_str(), "-o", out.as_str()],
        vec!["albedo", m_.as_str(), "-o", out_exr.as_str()],
        vec![
            "render",
            scene.as_str(),
            "--material",
            m_.as_str(),
            "-o",
            out_exr.as_str(),
        ],
    ] {
        args.extend(["--mem-budget", "256M"]);
        let m = measured(&args);
        assert!(
            m.peak_bytes < MOST,
            "{args:?}: {} MiB (exit {:?}: {})",
            m.peak_bytes >> 20,
            m.code,
            m.stderr
        );
        refused_within(
            &m,
            1,
            &["--mem-budget 256.0 MiB is too small", "opened, it holds"],
        );
        let _ = std::fs::remove_file(&out);
        let _ = std::fs::remove_file(&out_exr);
    }
    // under the default 1 GiB it fits (about 640 MB at its peak, while the
    // model is built): held within the budget (albedo held a vector a row,
    // 1.4 GB, before)
    for args in [
        vec!["decode", m_.as_str(), "-o", out.as_str()],
        vec!["albedo", m_.as_str(), "-o", out_exr.as_str()],
    ] {
        let m = measured(&args);
        assert_eq!(m.code, Some(0), "{args:?}: {}", m.stderr);
        assert!(
            m.peak_bytes < 1 << 30,
            "{args:?}: {} MiB under a 1 GiB budget",
            m.peak_bytes >> 20
        );
    }
}

/// A capture manifest padded with an unknown key of millions of empty
/// arrays (45 MB of text, which as parsed values would take over 700 MB):
/// the key is skipped as it is read, so the conversion stays small.
#[test]
fn an_unknown_manifest_key_is_never_held() {
    let f = Fixture::new();
    let cap = f.capture();
    let manifest = cap.join("capture.json");
    let text = std::fs::read_to_string(&manifest).unwrap();
    let body = text.trim_end().strip_suffix('}').unwrap();
    let padding = "[],".repeat(15_000_000);
    let padded = format!("{body}, \"notes\": [{}[]]}}", padding);
    std::fs::write(&manifest, padded).unwrap();
    let m = measured(&[
        "convert",
        &s(&cap),
        "-o",
        &f.p("c.npy"),
        "--kernel",
        "5",
        "--mem-budget",
        "64M",
    ]);
    assert_eq!(m.code, Some(0), "{}", m.stderr);
    assert!(m.peak_bytes < MOST, "{} MiB", m.peak_bytes >> 20);
}
