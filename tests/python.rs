//! The Python package (python/, `import sssfactor`): opened on files of
//! every method, its values are the command line's bit for bit (decode, a
//! row, single values of Rd) and its albedo the command's; a damaged file
//! is refused with a clear error, never read as garbage. Skipped, saying
//! so, where python3 lacks numpy, zstandard or xxhash (.ci/run installs
//! them and the package).

mod common;

use std::path::Path;
use std::process::Command;

use common::cli::{ok, run, s};
use serde_json::Value;
use sssfactor::dataset::NpyDataset;
use sssfactor::dataset::RowSource;

/// Runs `script` with python3, the package importable from the
/// repository's python/ when it is not installed; its stdout as JSON.
fn python(script: &str, args: &[&str]) -> Result<Value, String> {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("python");
    let out = common::cli::output(
        Command::new("python3")
            .arg("-c")
            .arg(script)
            .args(args)
            .env("PYTHONPATH", &repo),
    );
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr).into_owned());
    }
    Ok(serde_json::from_slice(&out.stdout).expect("the script prints JSON"))
}

/// A JSON array of whole numbers (f32 bits).
fn u64s(v: &Value) -> Vec<u64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap())
        .collect()
}

/// What the script reports of a model: its shape and method, row (3, 4)
/// as f32 bits, Rd((3, 4), (4, 6)) as bits, and the albedo.
const PROBE: &str = r#"
import json, sys
import numpy as np
import sssfactor
m = sssfactor.open(sys.argv[1])
row = m.decode_row(3, 4)
print(json.dumps({
    "shape": list(m.shape),
    "method": m.method,
    "version": m.version,
    "rmse": m.header["fit"]["rmse"],
    "row": row.reshape(-1).view(np.uint32).tolist(),
    "rd": m.rd((3, 4), (4, 6)).view(np.uint32).tolist(),
    "outside": m.rd((3, 4), (3, 4 + m.shape[3])).tolist(),
    "decode_equals_rows": bool(np.array_equal(m.decode()[3, 4], row)),
    "albedo": m.albedo().reshape(-1).tolist(),
}))
"#;

#[test]
fn the_package_reads_every_method_as_the_command_line_does() {
    common::require_python_decoder();
    let tmp = tempfile::tempdir().unwrap();
    let p = |name: &str| s(&tmp.path().join(name));
    common::cli::simulate("veined-marble", &p("d.npy"), 10, 7);
    let cases: [&[&str]; 7] = [
        &["-T", "4", "-P", "2"],
        &["-T", "4", "-P", "2", "--quantize", "off"],
        &["-T", "3", "-P", "2", "--exit-terms", "3"],
        &["--method", "peers", "-T", "2"],
        &["--method", "nmf", "-T", "3", "--quantize", "off"],
        &["-T", "3", "-P", "2", "--max-abs-error", "1e-3"],
        &[
            "-T",
            "2",
            "-P",
            "1",
            "--quantize",
            "off",
            "--max-abs-error",
            "1e-5",
        ],
    ];
    for (i, opts) in cases.iter().enumerate() {
        let model = p(&format!("m{i}.sssf"));
        let data = p("d.npy");
        let mut args = vec!["compress", &data, "-o", &model, "-q"];
        args.extend_from_slice(opts);
        ok(&run(&args));
        let decoded = p(&format!("m{i}.npy"));
        ok(&run(&["decode", &model, "-o", &decoded, "-q"]));
        let albedo = p(&format!("a{i}.exr"));
        ok(&run(&["albedo", &model, "-o", &albedo, "-q"]));
        let got = python(PROBE, &[&model]).unwrap_or_else(|e| panic!("{opts:?}: {e}"));
        assert_eq!(got["shape"], serde_json::json!([10, 10, 7, 7, 3]));
        assert!(got["decode_equals_rows"].as_bool().unwrap());
        // row (3, 4) and one value, bit for bit as `sssfactor decode`
        let d = NpyDataset::open(Path::new(&decoded)).unwrap();
        let mut row = vec![0f32; d.shape().row_len()];
        d.read_rows(3 * 10 + 4, &mut row).unwrap();
        let bits: Vec<u64> = row.iter().map(|v| v.to_bits() as u64).collect();
        assert_eq!(bits, u64s(&got["row"]), "{opts:?}: row (3, 4)");
        // xo = (4, 6) from xi = (3, 4): offset (1, 2) from the centre (3, 3)
        let at = ((3 + 1) * 7 + (3 + 2)) * 3;
        assert_eq!(u64s(&got["rd"]), bits[at..at + 3], "{opts:?}: rd");
        assert_eq!(got["outside"], serde_json::json!([0.0, 0.0, 0.0]));
        // the albedo: the command's, to f32 rounding of different sums
        let img = sssfactor::render::image::FloatImage::read_exr(Path::new(&albedo)).unwrap();
        let theirs: Vec<f64> = got["albedo"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(img.pixels.len(), theirs.len());
        let peak = img.peak();
        for (a, b) in img.pixels.iter().zip(&theirs) {
            assert!(
                (*a as f64 - b).abs() <= 1e-5 * peak,
                "{opts:?}: albedo {a} against {b}"
            );
        }
        let header = sssfactor::model::read_header(Path::new(&model)).unwrap();
        assert_eq!(got["rmse"].as_f64().unwrap(), header.0.fit.rmse);
    }
}

/// A way to damage a file's bytes.
type Damage = fn(&mut Vec<u8>);

#[test]
fn the_package_refuses_damaged_and_foreign_files_clearly() {
    common::require_python_decoder();
    let tmp = tempfile::tempdir().unwrap();
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden-v1.0-tucker.sssf");
    let bytes = std::fs::read(&golden).unwrap();
    let open = "import json, sys, sssfactor\ntry:\n    sssfactor.open(sys.argv[1])\nexcept sssfactor.FormatError as e:\n    print(json.dumps(str(e)))\nelse:\n    print(json.dumps('opened'))\n";
    let cases: [(&str, Damage, &str); 4] = [
        (
            "payload.sssf",
            |b| {
                let n = b.len();
                b[n - 3] ^= 0x40
            },
            "checksum",
        ),
        ("short.sssf", |b| b.truncate(b.len() / 2), "truncated"),
        ("magic.sssf", |b| b[1] = b'X', "magic"),
        ("tiny.sssf", |b| b.truncate(10), "shorter than"),
    ];
    for (name, damage, needle) in cases {
        let mut b = bytes.clone();
        damage(&mut b);
        let path = tmp.path().join(name);
        std::fs::write(&path, &b).unwrap();
        let said =
            python(open, &[&s(&path)]).unwrap_or_else(|e| panic!("{name}: not a FormatError: {e}"));
        let said = said.as_str().unwrap();
        assert!(said.contains(needle), "{name}: {said}");
    }
    // the golden file itself opens (format 1.0)
    let said = python(open, &[&s(&golden)]).unwrap();
    assert_eq!(said, "opened");
}

/// A correction layer whose blocks do not start a light-grid row (the
/// library's `correct_in_blocks`; `compress` cuts whole grid rows), with
/// each predictor alone: the package decodes it to the library's bits.
#[test]
fn the_package_reads_correction_blocks_of_any_size() {
    common::require_python_decoder();
    let tmp = tempfile::tempdir().unwrap();
    let data = s(&tmp.path().join("d.npy"));
    common::cli::simulate("chessboard8", &data, 12, 5);
    let source = NpyDataset::open(Path::new(&data)).unwrap();
    let opts = sssfactor::pipeline::CompressOptions {
        terms: 2,
        degree: 1,
        quantize: Some(0.02),
        ..Default::default()
    };
    let (model, _) = sssfactor::pipeline::compress(&source, &opts, &common::hidden()).unwrap();
    let never = || Ok(());
    use sssfactor::model::correction::Predictor;
    for (rows, pred) in [1, 17, 40]
        .into_iter()
        .flat_map(|r| Predictor::ALL.map(|p| (r, p)))
    {
        let blocks = sssfactor::pipeline::correct::Blocks {
            rows,
            predictors: &[pred],
        };
        let (m, _) = sssfactor::pipeline::correct::correct_in_blocks(
            model.clone(),
            &source,
            2e-5,
            blocks,
            1 << 30,
            &common::hidden(),
            &never,
        )
        .unwrap();
        let file = tmp.path().join(format!("m{rows}-{pred:?}.sssf"));
        sssfactor::model::Representation::save(&m, &file, true).unwrap();
        let bits: Vec<u64> = sssfactor::model::Representation::decode_all(&m)
            .iter()
            .map(|v| v.to_bits() as u64)
            .collect();
        let got = python(
            "import json, sys, numpy as np, sssfactor\n\
             d = sssfactor.open(sys.argv[1]).decode()\n\
             print(json.dumps(d.reshape(-1).view(np.uint32).tolist()))",
            &[&s(&file)],
        )
        .unwrap();
        assert_eq!(u64s(&got), bits, "blocks of {rows} rows, {pred:?}");
    }
}
