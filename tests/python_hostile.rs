//! The Python package against hostile files (docs/robustness.md, "The
//! Python reader"): about a hundred forged, damaged and foreign inputs of
//! every class (header types, the JSON parser's limits, section tables,
//! values no writer makes, version-2 codes and steps, sizes claimed, files
//! that are not files). For each one, `sssfactor.open(...).decode()` refuses
//! it exactly when `sssfactor decode` does, always with
//! `sssfactor.FormatError` whose message starts with the file's path, never
//! another exception; a file both read decodes to the same bits; and no
//! run of the package grows past 300 MiB or runs past the tests' patience.
//! Fails, not skips, where python3 lacks numpy, zstandard or xxhash.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::cli::{ok, run, s};
use common::forge::Container;
use common::hostile::{MOST, measured, measured_command};
use serde_json::{Value, json};

/// Opens and decodes argv[1] with the package; prints what happened as
/// JSON, comparing the decoded bits with argv[2] (the command line's
/// decode) where that exists.
const PROBE: &str = r#"
import json, os, sys
import numpy as np
import sssfactor
path, theirs = sys.argv[1], sys.argv[2]
try:
    d = sssfactor.open(path).decode()
except sssfactor.FormatError as e:
    print(json.dumps({"refused": str(e), "path": e.path}))
else:
    same = os.path.exists(theirs) and np.array_equal(
        np.load(theirs).view(np.uint32), d.view(np.uint32))
    print(json.dumps({"opened": True, "same": bool(same)}))
"#;

/// Runs the package's probe on `path`; (what it printed, its peak bytes).
fn probe(path: &Path, theirs: &Path) -> (Value, u64) {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("python");
    let m = measured_command(
        Command::new("python3")
            .arg("-c")
            .arg(PROBE)
            .arg(path)
            .arg(theirs)
            .env("PYTHONPATH", &repo),
    );
    assert_eq!(
        m.code,
        Some(0),
        "{}: the package raised something other than FormatError:\n{}",
        path.display(),
        m.stderr
    );
    let said: Value = serde_json::from_str(&m.stdout)
        .unwrap_or_else(|e| panic!("{}: {e}: {}", path.display(), m.stdout));
    (said, m.peak_bytes)
}

#[test]
fn the_package_refuses_exactly_what_the_command_line_refuses() {
    common::require_python_decoder();
    let tmp = tempfile::tempdir().unwrap();
    let p = |name: &str| tmp.path().join(name);
    common::cli::simulate("veined-marble", &s(&p("d.npy")), 10, 7);
    let data = s(&p("d.npy"));
    let bases_opts: [(&str, &[&str]); 5] = [
        (
            "v1t",
            &[
                "-T",
                "3",
                "-P",
                "2",
                "--exit-terms",
                "3",
                "--quantize",
                "off",
            ],
        ),
        ("v2t", &["-T", "3", "-P", "2", "--exit-terms", "3"]),
        ("v1n", &["--method", "nmf", "-T", "2", "--quantize", "off"]),
        ("v2n", &["--method", "peers", "-T", "2"]),
        (
            "v2c",
            &[
                "-T",
                "3",
                "-P",
                "2",
                "--exit-terms",
                "3",
                "--max-abs-error",
                "2e-4",
            ],
        ),
    ];
    let mut files: Vec<(String, PathBuf)> = Vec::new();
    let mut bases = std::collections::HashMap::new();
    for (name, opts) in bases_opts {
        let model = p(&format!("{name}.sssf"));
        let mut args = vec!["compress", &data, "-o", model.to_str().unwrap(), "-q"];
        args.extend_from_slice(opts);
        ok(&run(&args));
        bases.insert(name, Container::parse(&std::fs::read(&model).unwrap()));
        files.push((name.to_string(), model));
    }
    let forged = common::forgeries::all(&bases)
        .into_iter()
        .chain(common::correction_forgeries::all(&bases));
    for (name, bytes) in forged {
        let path = p(&format!("{name}.sssf"));
        std::fs::write(&path, bytes).unwrap();
        files.push((name, path));
    }
    // what is not a regular file, or not there
    let fifo = p("fifo.sssf");
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    std::fs::create_dir(p("folder.sssf")).unwrap();
    std::fs::write(p("empty.sssf"), b"").unwrap();
    for (name, path) in [
        ("fifo", fifo),
        ("folder", p("folder.sssf")),
        ("empty", p("empty.sssf")),
        ("missing", p("missing.sssf")),
        ("dev-zero", PathBuf::from("/dev/zero")),
        ("dev-urandom", PathBuf::from("/dev/urandom")),
        ("dataset", p("d.npy")),
    ] {
        files.push((name.to_string(), path));
    }
    let (mut opened, mut refused) = (Vec::new(), Vec::new());
    for (name, path) in &files {
        let theirs = p(&format!("{name}.decoded.npy"));
        let cli = measured(&["decode", &s(path), "-o", &s(&theirs), "-q"]);
        assert!(
            matches!(cli.code, Some(0 | 1)),
            "{name}: sssfactor decode: {:?} {}",
            cli.code,
            cli.stderr
        );
        assert!(!cli.stderr.contains("panicked"), "{name}: {}", cli.stderr);
        let (said, peak) = probe(path, &theirs);
        assert!(
            peak < MOST,
            "{name}: the package peaked at {} MiB",
            peak >> 20
        );
        match (cli.code, said.get("refused")) {
            (Some(0), None) => {
                assert_eq!(
                    said["same"], true,
                    "{name}: decoded to other bits than the command line's"
                );
                opened.push(name.as_str());
            }
            (Some(1), Some(why)) => {
                let why = why.as_str().unwrap();
                assert!(
                    why.starts_with(&s(path)),
                    "{name}: the message does not name the file: {why}"
                );
                assert_eq!(said["path"], json!(s(path)), "{name}");
                refused.push(name.as_str());
            }
            (code, _) => panic!(
                "{name}: sssfactor decode exits {code:?} ({}), the package says {said}",
                cli.stderr.trim()
            ),
        }
    }
    eprintln!(
        "read by both: {opened:?}\nrefused by both: {} files",
        refused.len()
    );
    // every forged correction layer is refused by both, the legal ones read
    for (name, _) in &files {
        if name.starts_with("corr-") {
            let read = opened.contains(&name.as_str());
            assert_eq!(read, name.starts_with("corr-valid-"), "{name}: read {read}");
        }
    }
    // the suite reaches both outcomes, and most files are refused
    assert!(
        opened.len() >= 8 && refused.len() >= 90,
        "{} opened, {} refused",
        opened.len(),
        refused.len()
    );
}
