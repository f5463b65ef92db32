//! The `.sssf` format as documented: files decode to the same bits through
//! an independent decoder written from docs/format.md alone
//! (tools/sssf_decode.py), and the committed golden files of version 1.0
//! keep decoding to the values they were written with.

mod common;

use std::path::Path;
use std::process::Command;

use common::cli::{ok, run, s};
use sssfactor::dataset::NpyDataset;
use sssfactor::model::{AnyModel, Representation};
use sssfactor::pipeline::ModelRows;

fn python_decode(model: &Path, out: &Path) -> std::process::Output {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/sssf_decode.py");
    common::cli::output(Command::new("python3").arg(script).arg(model).arg(out))
}

/// Every value of a `.npy` dataset, as bits.
fn bits(path: &Path) -> Vec<u32> {
    common::read_all(&NpyDataset::open(path).unwrap())
        .iter()
        .map(|x| x.to_bits())
        .collect()
}

#[test]
fn the_independent_decoder_gives_decode_s_bits_for_every_method() {
    common::require_python_decoder();
    let tmp = tempfile::tempdir().unwrap();
    let data = s(&tmp.path().join("d.npy"));
    common::cli::simulate("veined-marble", &data, 10, 7);
    let cases: [&[&str]; 11] = [
        &["-T", "4", "-P", "2"],
        &["-T", "4", "-P", "2", "--quantize", "off"],
        &["-T", "8", "-P", "3", "--quantize", "20%"],
        &["-T", "3", "-P", "5", "--shift", "linear"],
        &["-T", "2", "-P", "0"],
        &["-T", "6", "-P", "3", "--solver", "rank1"],
        &["-T", "5", "-P", "4", "--solver", "subspace"],
        &["--method", "peers", "-T", "2"],
        &["--method", "nmf", "-T", "3"],
        &["-T", "3", "-P", "2", "--exit-terms", "4"],
        &[
            "-T",
            "3",
            "-P",
            "2",
            "--exit-terms",
            "2",
            "--quantize",
            "off",
        ],
    ];
    for (i, opts) in cases.iter().enumerate() {
        let model = tmp.path().join(format!("m{i}.sssf"));
        let mut args = vec!["compress", &data, "-o", model.to_str().unwrap(), "-q"];
        args.extend_from_slice(opts);
        ok(&run(&args));
        let ours = tmp.path().join(format!("ours{i}.npy"));
        ok(&run(&["decode", &s(&model), "-o", &s(&ours), "-q"]));
        let theirs = tmp.path().join(format!("theirs{i}.npy"));
        let out = python_decode(&model, &theirs);
        assert!(
            out.status.success(),
            "{opts:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let (a, b) = (bits(&ours), bits(&theirs));
        let differ = a.iter().zip(&b).filter(|(x, y)| x != y).count();
        assert_eq!((a.len(), differ), (b.len(), 0), "{opts:?}: values differ");
    }
}

/// A file with rows of their own steps (`row_exp`, docs/format.md): rows
/// spanning 1e-30 to 1e30 make them.
#[test]
fn the_independent_decoder_reads_rows_with_finer_steps_of_their_own() {
    common::require_python_decoder();
    let tmp = tempfile::tempdir().unwrap();
    let base = tmp.path().join("base.npy");
    common::cli::simulate("veined-marble", &s(&base), 12, 7);
    let src = sssfactor::dataset::NpyDataset::open(&base).unwrap();
    let rows = common::read_all(&src);
    let mut rng = common::Rng(11);
    let len = 7 * 7 * 3;
    let wide: Vec<u8> = rows
        .chunks(len)
        .flat_map(|row| {
            let scale = 10f64.powf(30.0 * rng.next());
            row.iter()
                .flat_map(move |&v| ((v as f64 * scale) as f32).to_le_bytes())
                .collect::<Vec<u8>>()
        })
        .collect();
    let data = tmp.path().join("wide.npy");
    common::write_raw_npy(&data, "<f4", [12, 12, 7, 7, 3], &wide);
    let model = tmp.path().join("wide.sssf");
    // the paper's model: with exit terms, error held by one row gets f32
    // sections (docs/guarantees.md)
    ok(&run(&[
        "compress",
        &s(&data),
        "-o",
        &s(&model),
        "--exit-terms",
        "0",
        "-q",
    ]));
    let header = ok(&run(&["inspect", &s(&model), "--json"]));
    let refined = header["quantization"]["refined_rows"].as_u64().unwrap_or(0);
    assert!(
        refined > 0,
        "no row was refined: {}",
        header["quantization"]
    );
    let ours = tmp.path().join("ours.npy");
    ok(&run(&["decode", &s(&model), "-o", &s(&ours), "-q"]));
    let theirs = tmp.path().join("theirs.npy");
    let out = python_decode(&model, &theirs);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (a, b) = (bits(&ours), bits(&theirs));
    let differ = a.iter().zip(&b).filter(|(x, y)| x != y).count();
    assert_eq!((a.len(), differ), (b.len(), 0), "values differ");
}

#[test]
fn the_independent_decoder_refuses_a_damaged_file_clearly() {
    common::require_python_decoder();
    let tmp = tempfile::tempdir().unwrap();
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden-v1.0-tucker.sssf");
    let mut bytes = std::fs::read(golden).unwrap();
    let last = bytes.len() - 3;
    bytes[last] ^= 0x40; // inside the last section's payload
    let bad = tmp.path().join("bad.sssf");
    std::fs::write(&bad, bytes).unwrap();
    let out = python_decode(&bad, &tmp.path().join("x.npy"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("checksum"), "{err}");
    assert!(!tmp.path().join("x.npy").exists());
    // and sssfactor refuses it too
    let r = run(&["decode", &s(&bad), "-o", &s(&tmp.path().join("y.npy"))]);
    assert_eq!(r.status.code(), Some(1));
}

/// The committed golden files, the xxh3-64 of their decoded values (f32,
/// little-endian, in (H, W, KH, KW, C) order) when they were written:
/// `simulate veined-marble --grid 6 --kernel 5`, then `compress -T 3 -P 2`
/// and `compress --method peers -T 2`, sssfactor 0.1.0, format 1.0.
const GOLDEN: [(&str, u64); 2] = [
    ("golden-v1.0-tucker.sssf", 0xc4b6_e660_8f47_3612),
    ("golden-v1.0-peers.sssf", 0x3642_c903_9834_8279),
];

#[test]
fn golden_version_1_0_files_decode_to_the_values_they_were_written_with() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    common::require_python_decoder();
    let tmp = tempfile::tempdir().unwrap();
    for (name, want) in GOLDEN {
        let path = dir.join(name);
        let model = AnyModel::open(&path).unwrap();
        let values = common::read_all(&ModelRows(&model));
        assert_eq!(model.shape().as_array(), [6, 6, 5, 5, 3], "{name}");
        let bytes: Vec<u8> = values.iter().flat_map(|x| x.to_le_bytes()).collect();
        assert_eq!(
            xxhash_rust::xxh3::xxh3_64(&bytes),
            want,
            "{name}: decodes to other values than it was written with"
        );
        let theirs = tmp.path().join(format!("{name}.npy"));
        assert!(python_decode(&path, &theirs).status.success());
        let ours: Vec<u32> = values.iter().map(|x| x.to_bits()).collect();
        assert_eq!(ours, bits(&theirs), "{name}: the decoders disagree");
    }
}

/// Opens forged bytes; the error's text.
fn refusal(dir: &Path, name: &str, bytes: Vec<u8>) -> String {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    match AnyModel::open(&path) {
        Ok(_) => panic!("{name}: a forged file was accepted"),
        Err(e) => e.to_string(),
    }
}

/// `m` with `edit` applied to its parts, written through the library's
/// own writer (every checksum right), opened: the error's text.
fn forged_refusal(
    m: &sssfactor::model::Model,
    dir: &Path,
    name: &str,
    edit: &dyn Fn(&mut sssfactor::model::Parts),
) -> String {
    let mut parts = m.parts();
    edit(&mut parts);
    let forged = sssfactor::model::Model::from_parts(m.header.clone(), parts).unwrap();
    let mut bytes = Vec::new();
    forged.write_to(&mut bytes).unwrap();
    refusal(dir, name, bytes)
}

#[test]
fn forged_files_with_valid_checksums_reach_every_semantic_check() {
    let tmp = tempfile::tempdir().unwrap();
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden-v1.0-tucker.sssf");
    let good = std::fs::read(golden).unwrap();
    let header_len = u32::from_le_bytes(good[12..16].try_into().unwrap()) as usize;
    let entry = |i: usize| 32 + header_len + 64 * i;
    let field = |bytes: &mut Vec<u8>, i: usize, at: usize, f: &dyn Fn(u64) -> u64| {
        let o = entry(i) + at;
        let v = u64::from_le_bytes(bytes[o..o + 8].try_into().unwrap());
        bytes[o..o + 8].copy_from_slice(&f(v).to_le_bytes());
    };
    // the raw checksum of section 0 (row_max), the table resealed
    let mut b = good.clone();
    field(&mut b, 0, 48, &|v| v ^ 1);
    let e = refusal(tmp.path(), "raw.sssf", common::forge::resealed(b));
    assert!(
        e.contains("'row_max' is corrupted (checksum mismatch)"),
        "{e}"
    );
    // a raw length the header's shape does not need
    let mut b = good.clone();
    field(&mut b, 0, 40, &|v| v + 4);
    let e = refusal(tmp.path(), "len.sssf", common::forge::resealed(b));
    assert!(
        e.contains("'row_max' holds") && e.contains("the header's shape needs"),
        "{e}"
    );
    // a payload where the previous one does not end
    let mut b = good.clone();
    field(&mut b, 1, 24, &|v| v + 1);
    let e = refusal(tmp.path(), "offset.sssf", common::forge::resealed(b));
    assert!(e.contains("'row_shift' starts at"), "{e}");
    // a payload past the end of the file
    let mut b = good.clone();
    let last = u32::from_le_bytes(good[16..20].try_into().unwrap()) as usize - 1;
    field(&mut b, last, 32, &|v| v + 1000);
    let e = refusal(tmp.path(), "past.sssf", common::forge::resealed(b));
    assert!(e.contains("truncated"), "{e}");
    // valid container, every checksum right, but a row's shift outside
    // the window: written through the library's own writer
    let m = sssfactor::model::Model::open(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden-v1.0-tucker.sssf"),
    )
    .unwrap();
    let mut parts = m.parts();
    parts.row_shift[7] = [5, 0]; // KH = 5
    let forged = sssfactor::model::Model::from_parts(m.header.clone(), parts).unwrap();
    let path = tmp.path().join("shift-written.sssf");
    forged.save(&path, false).unwrap();
    let e = refusal(tmp.path(), "shift.sssf", std::fs::read(&path).unwrap());
    assert!(
        e.contains("row 7 has a shift outside the 5x5 kernel"),
        "{e}"
    );
}

/// A small quantized model (format 2), compressed through the library.
fn quantized_model() -> sssfactor::model::Model {
    // rank 3 with T = 2: a model with an error (an exact one cannot be
    // quantized within a fraction of none, and is written with f32 sections)
    let data = common::low_rank_dataset(6, 7, 5, 3);
    let opts = sssfactor::pipeline::CompressOptions {
        terms: 2,
        degree: 2,
        quantize: Some(sssfactor::quant::DEFAULT_BUDGET),
        ..Default::default()
    };
    sssfactor::pipeline::compress(&data, &opts, &common::hidden())
        .unwrap()
        .0
}

#[test]
fn forged_version_2_files_reach_every_semantic_check() {
    let tmp = tempfile::tempdir().unwrap();
    let m = quantized_model();
    let mut good = Vec::new();
    m.write_to(&mut good).unwrap();
    assert_eq!(u16::from_le_bytes([good[8], good[9]]), 2, "format 2");
    assert!(AnyModel::from_bytes(Path::new("good"), &good).is_ok());
    let header_len = u32::from_le_bytes(good[12..16].try_into().unwrap()) as usize;
    let entry = |i: usize| 32 + header_len + 64 * i;
    // an unknown predictor byte (the entry's offset 18), resealed
    let mut b = good.clone();
    b[entry(2) + 18] = 9;
    let e = refusal(tmp.path(), "predictor.sssf", common::forge::resealed(b));
    assert!(e.contains("section 'f' has unknown predictor 9"), "{e}");
    // a major version that disagrees with the header
    let mut b = good.clone();
    b[8] = 1;
    let e = refusal(tmp.path(), "major.sssf", common::forge::resealed(b));
    assert!(
        e.contains("format version 1, but the header has quantization"),
        "{e}"
    );
    // codes forged through the library's own writer, every checksum right
    let forge = |name: &str, edit: &dyn Fn(&mut sssfactor::model::Parts)| {
        forged_refusal(&m, tmp.path(), name, edit)
    };
    let e = forge("shift.sssf", &|p| p.row_shift[7] = [0, 5]);
    assert!(
        e.contains("row 7 has a shift outside the 5x5 kernel"),
        "{e}"
    );
    let e = forge("max.sssf", &|p| {
        p.codes.as_mut().unwrap().row_max[3] = 0xFF00
    });
    assert!(
        e.contains("row 3's maximum has code 65280, not that of a finite f32"),
        "{e}"
    );
    let e = forge("beta.sssf", &|p| {
        p.codes.as_mut().unwrap().beta[4] = i32::MAX
    });
    assert!(
        e.contains("section 'beta': code 4 is 2147483647, beyond"),
        "{e}"
    );
    let e = forge("f.sssf", &|p| p.codes.as_mut().unwrap().f[2] = i32::MIN);
    assert!(
        e.contains("section 'f': code 2 is -2147483648, beyond"),
        "{e}"
    );
}

#[test]
fn a_version_2_file_decodes_to_what_was_fitted_and_rewrites_identically() {
    let m = quantized_model();
    let mut bytes = Vec::new();
    m.write_to(&mut bytes).unwrap();
    let read = sssfactor::model::Model::from_bytes(Path::new("q"), &bytes).unwrap();
    assert_eq!(read.header, m.header);
    for (a, b) in [
        (&read.f, &m.f),
        (&read.h, &m.h),
        (&read.beta, &m.beta),
        (&read.row_max, &m.row_max),
    ] {
        let (a, b): (Vec<u32>, Vec<u32>) = (
            a.iter().map(|x| x.to_bits()).collect(),
            b.iter().map(|x| x.to_bits()).collect(),
        );
        assert_eq!(a, b);
    }
    let mut again = Vec::new();
    read.write_to(&mut again).unwrap();
    assert!(again == bytes, "written back to other bytes");
}

#[test]
fn forged_values_no_writer_makes_are_refused_at_open_naming_the_section() {
    let tmp = tempfile::tempdir().unwrap();
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden-v1.0-tucker.sssf");
    let m = sssfactor::model::Model::open(&golden).unwrap();
    // each forged through the library's own writer: every checksum right
    let forge = |name: &str, edit: &dyn Fn(&mut sssfactor::model::Parts)| {
        forged_refusal(&m, tmp.path(), name, edit)
    };
    type Edit<'a> = &'a dyn Fn(&mut sssfactor::model::Parts);
    let cases: [(&str, Edit, &str); 7] = [
        ("max-nan.sssf", &|p| p.row_max[3] = f32::NAN, "'row_max'"),
        (
            "max-neg.sssf",
            &|p| p.row_max[3] = -1.0,
            "negative row maximum",
        ),
        ("f-inf.sssf", &|p| p.f[5] = f32::INFINITY, "'f'"),
        ("g-neg.sssf", &|p| p.g[0] = -0.5, "'g'"),
        ("g-nan.sssf", &|p| p.g[1] = f64::NAN, "'g'"),
        ("h-nan.sssf", &|p| p.h[2] = f32::NAN, "'h'"),
        (
            "beta-inf.sssf",
            &|p| p.beta[9] = f32::NEG_INFINITY,
            "'beta'",
        ),
    ];
    for (name, edit, needle) in cases {
        let e = forge(name, edit);
        assert!(e.contains(name) && e.contains(needle), "{name}: {e}");
    }
}
