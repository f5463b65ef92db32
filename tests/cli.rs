//! The binary, driven as a user would: JSON keys, errors, exit codes.

mod common;

use std::path::Path;

use common::cli::{example_scene, generate, json_of, run as sssfactor, simulate};

#[test]
fn compress_eval_inspect_decode_report_the_documented_keys() {
    let dir = tempfile::tempdir().unwrap();
    let (npy, sssf, dec) = (
        dir.path().join("d.npy"),
        dir.path().join("m.sssf"),
        dir.path().join("out.npy"),
    );
    let s = |p: &Path| p.to_str().unwrap().to_string();
    generate(&npy, "24x20", "9");
    let c = json_of(&sssfactor(&[
        "compress",
        &s(&npy),
        "-o",
        &s(&sssf),
        "-T",
        "5",
        "-P",
        "3",
        "--json",
    ]));
    // values, not only keys: krylov's two passes (the fitting pass
    // projects onto the exit terms) and the default's exit terms' measuring
    // pass read the data three times
    let data_bytes = 24 * 20 * 81 * 3 * 4;
    assert_eq!(c["solver"], "krylov", "{c}");
    assert_eq!(c["exit_terms"], 8, "{c}");
    assert_eq!(c["passes"], 3, "{c}");
    assert_eq!(c["stages"]["exit_passes"], 1, "{c}");
    assert_eq!(c["bytes_read"].as_u64(), Some(3 * data_bytes), "{c}");
    assert!(
        c["seconds"]
            .as_f64()
            .is_some_and(|x| x > 0.0 && x.is_finite())
    );
    let factored = std::fs::metadata(&sssf).unwrap().len();
    assert_eq!(c["factored_bytes"].as_u64(), Some(factored));
    assert_eq!(c["original_bytes"].as_u64(), Some(data_bytes));
    let ratio = c["compression_ratio"].as_f64().unwrap();
    assert!((ratio - data_bytes as f64 / factored as f64).abs() <= 1e-12 * ratio);
    assert_eq!(
        c["checkpoints_written"], 0,
        "a short run writes no checkpoint"
    );
    assert_eq!(c["resumed"], false);
    let e = json_of(&sssfactor(&[
        "eval",
        &s(&sssf),
        "--against",
        &s(&npy),
        "--json",
    ]));
    for key in [
        "rmse",
        "psnr",
        "relative_rmse",
        "max_abs_err",
        "compression_ratio",
        "original_bytes",
        "factored_bytes",
    ] {
        assert!(e[key].is_number(), "eval --json lacks {key}: {e}");
    }
    // the fitting pass measured the same error that eval measures independently
    let (fit, ev) = (c["rmse"].as_f64().unwrap(), e["rmse"].as_f64().unwrap());
    assert!((fit - ev).abs() <= 1e-6 * ev, "{fit} vs {ev}");
    assert_eq!(e["original_bytes"].as_u64().unwrap(), 24 * 20 * 81 * 3 * 4);
    assert_eq!(
        e["factored_bytes"].as_u64().unwrap(),
        std::fs::metadata(&sssf).unwrap().len()
    );
    let i = json_of(&sssfactor(&["inspect", &s(&sssf), "--json"]));
    assert_eq!(i["method"], "tucker");
    assert_eq!(i["T"], 5);
    assert_eq!(i["P"], 3);
    assert_eq!(i["shape"], serde_json::json!([24, 20, 9, 9, 3]));
    assert_eq!(
        i["solver"], "krylov",
        "auto keeps a small dataset's aligned means"
    );
    assert!(i["passes"].as_u64().unwrap() >= 2);
    let names: Vec<&str> = i["sections"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["name"].as_str().unwrap())
        .collect();
    // the default's exit terms included
    assert_eq!(
        names,
        [
            "row_max",
            "row_shift",
            "f",
            "g",
            "h",
            "beta",
            "exit_u",
            "exit_v"
        ]
    );
    let d = sssfactor(&["decode", &s(&sssf), "-o", &s(&dec), "-q"]);
    assert!(d.status.success());
    let decoded = common::read_all(&sssfactor::dataset::NpyDataset::open(&dec).unwrap());
    let original = common::read_all(&sssfactor::dataset::NpyDataset::open(&npy).unwrap());
    // the file decodes to the values eval measured (sums in another order)
    assert!((common::rmse(&decoded, &original) - ev).abs() <= 1e-9 * ev);
}

#[test]
fn bad_inputs_are_errors_naming_the_file_with_exit_code_one() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.npy");
    std::fs::write(&junk, b"not numpy at all").unwrap();
    let out_path = dir.path().join("o.sssf");
    let o = out_path.to_str().unwrap();
    let r = sssfactor(&["compress", junk.to_str().unwrap(), "-o", o]);
    assert_eq!(r.status.code(), Some(1));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("junk.npy") && err.contains("magic"), "{err}");
    assert!(
        !out_path.exists(),
        "nothing is written when compression fails"
    );
    let r = sssfactor(&["compress", "/nonexistent/x.npy", "-o", o]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("/nonexistent/x.npy"));
    let r = sssfactor(&["inspect", junk.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("junk.npy"));
    let r = sssfactor(&[
        "compress",
        "--mem-budget",
        "lots",
        junk.to_str().unwrap(),
        "-o",
        o,
    ]);
    // a malformed value is a usage error, caught as the arguments are parsed
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("--mem-budget"));
    let r = sssfactor(&["compress", "--no-such-flag"]);
    assert_eq!(r.status.code(), Some(2), "usage errors exit with 2");
}

#[test]
fn an_existing_output_is_kept_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let npy = dir.path().join("d.npy");
    generate(&npy, "8", "5");
    let out = dir.path().join("m.sssf");
    std::fs::write(&out, b"precious").unwrap();
    let args = [
        "compress",
        npy.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "-T",
        "2",
        "-q",
    ];
    let r = sssfactor(&args);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("--force"));
    assert_eq!(std::fs::read(&out).unwrap(), b"precious");
    let mut forced = args.to_vec();
    forced.push("--force");
    assert!(sssfactor(&forced).status.success());
    assert!(sssfactor::model::Model::open(&out).is_ok());
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left behind");
}

#[test]
fn hostile_files_exit_with_one_and_leave_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name);
    let s = |path: &Path| path.to_str().unwrap().to_string();
    generate(&p("good.npy"), "6", "5");
    let good = std::fs::read(p("good.npy")).unwrap();
    assert!(
        sssfactor(&[
            "compress",
            &s(&p("good.npy")),
            "-o",
            &s(&p("good.sssf")),
            "-q"
        ])
        .status
        .success()
    );
    let model = std::fs::read(p("good.sssf")).unwrap();
    // datasets: truncated, wrong dtype, oversized shape, a model file, empty
    let mut wrong_dtype = good.clone();
    let at = wrong_dtype.windows(3).position(|w| w == b"<f4").unwrap();
    wrong_dtype[at + 1..at + 3].copy_from_slice(b"i4");
    let mut huge = good.clone();
    let at = huge.windows(6).position(|w| w == b"(6, 6,").unwrap();
    huge[at..at + 6].copy_from_slice(b"(9999,");
    let datasets: Vec<(&str, Vec<u8>)> = vec![
        ("truncated.npy", good[..good.len() - 7].to_vec()),
        ("dtype.npy", wrong_dtype),
        ("huge.npy", huge),
        ("model-as-data.npy", model.clone()),
        ("empty.npy", Vec::new()),
    ];
    // models: truncated, bit-flipped, a dataset, empty
    let mut flipped = model.clone();
    flipped[model.len() / 2] ^= 0x10;
    let models: Vec<(&str, Vec<u8>)> = vec![
        ("truncated.sssf", model[..model.len() / 3].to_vec()),
        ("flipped.sssf", flipped),
        ("data-as-model.sssf", good.clone()),
        ("empty.sssf", Vec::new()),
    ];
    for (name, bytes) in datasets.iter().chain(&models) {
        std::fs::write(p(name), bytes).unwrap();
    }
    let out = p("out.sssf");
    let out_data = p("out.npy");
    // each run with the file its message must name
    let mut runs: Vec<(Vec<String>, String)> = Vec::new();
    for (name, _) in &datasets {
        let culprit = s(&p(name));
        runs.push((
            vec!["compress".into(), culprit.clone(), "-o".into(), s(&out)],
            culprit.clone(),
        ));
        runs.push((
            vec![
                "eval".into(),
                s(&p("good.sssf")),
                "--against".into(),
                culprit.clone(),
            ],
            culprit,
        ));
    }
    for (name, _) in &models {
        let culprit = s(&p(name));
        runs.push((vec!["inspect".into(), culprit.clone()], culprit.clone()));
        runs.push((
            vec!["decode".into(), culprit.clone(), "-o".into(), s(&out_data)],
            culprit.clone(),
        ));
        runs.push((
            vec![
                "eval".into(),
                culprit.clone(),
                "--against".into(),
                s(&p("good.npy")),
            ],
            culprit,
        ));
    }
    for (args, culprit) in runs {
        let argv: Vec<&str> = args.iter().map(|a| a.as_str()).collect();
        let r = sssfactor(&argv);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(1), "{argv:?}: {err}");
        assert!(
            err.starts_with("error: ") && !err.contains("panicked"),
            "{argv:?}: {err}"
        );
        assert!(
            err.contains(&culprit),
            "{argv:?}: the message does not name {culprit}: {err}"
        );
        assert!(
            !out.exists() && !out_data.exists(),
            "{argv:?} left an output behind"
        );
    }
    // an unwritable destination directory (even for root: /proc)
    let r = sssfactor(&[
        "compress",
        &s(&p("good.npy")),
        "-o",
        "/proc/sssfactor-test.sssf",
        "-q",
    ]);
    assert_eq!(r.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&r.stderr).contains("/proc"),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    // a parent that is a file, not a directory
    let r = sssfactor(&[
        "decode",
        &s(&p("good.sssf")),
        "-o",
        &s(&p("good.npy").join("x.npy")),
    ]);
    assert_eq!(r.status.code(), Some(1));
    let stray: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(stray.is_empty(), "temporary files left behind");
}

#[test]
fn the_file_is_the_same_bytes_for_any_threads_and_budget() {
    let dir = tempfile::tempdir().unwrap();
    let npy = dir.path().join("d.npy");
    generate(&npy, "40x36", "9");
    // the small budget cuts the rows into several blocks (and chunks)
    let runs: [(&str, &[&str]); 6] = [
        ("gram", &["--solver", "gram"]),
        ("krylov", &["--solver", "krylov"]),
        ("subspace", &["--solver", "subspace"]),
        ("rank1", &["--solver", "rank1"]),
        ("peers", &["--method", "peers"]),
        ("nmf", &["--method", "nmf"]),
    ];
    for (name, method) in runs {
        let mut files = Vec::new();
        for (i, (threads, budget)) in [("1", "1G"), ("2", "1G"), ("2", "16M")]
            .into_iter()
            .enumerate()
        {
            let out = dir.path().join(format!("{name}{i}.sssf"));
            let (o, n) = (out.to_str().unwrap(), npy.to_str().unwrap());
            let mut args = vec!["compress", n, "-o", o, "-T", "4", "-q"];
            args.extend_from_slice(method);
            args.extend_from_slice(&["--threads", threads, "--mem-budget", budget]);
            let r = sssfactor(&args);
            assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
            files.push(std::fs::read(&out).unwrap());
        }
        assert_eq!(files[0], files[1], "{name}: --threads 1 and 2 differ");
        assert_eq!(files[0], files[2], "{name}: --mem-budget changes the file");
    }
    // a sweep's candidates likewise (its models, kept)
    let mut models = Vec::new();
    for (i, (threads, budget)) in [("1", "1G"), ("2", "16M")].into_iter().enumerate() {
        let out = dir.path().join(format!("sweep{i}"));
        let r = sssfactor(&[
            "sweep",
            npy.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "-T",
            "1,3",
            "-P",
            "1,2",
            "--keep-models",
            "-q",
            "--threads",
            threads,
            "--mem-budget",
            budget,
        ]);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let mut names: Vec<_> = std::fs::read_dir(out.join("models"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        names.sort();
        models.push(
            names
                .iter()
                .map(|p| std::fs::read(p).unwrap())
                .collect::<Vec<_>>(),
        );
    }
    // 4 f32 candidates, and the quantized ones of their front
    assert!(
        models[0].len() > 4 && models[0].len() <= 8,
        "{}",
        models[0].len()
    );
    assert_eq!(
        models[0], models[1],
        "sweep: threads and budget change the models (f32 and quantized)"
    );
}

/// Asserts a usage error (exit 2) whose message holds every needle.
fn usage(args: &[&str], needles: &[&str]) {
    let r = sssfactor(args);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{args:?}: {err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: {n:?} not in {err}");
    }
}

#[test]
fn outputs_are_named_as_what_is_written_and_bad_values_are_usage_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let (d, m) = (p("d.npy"), p("m.sssf"));
    generate(Path::new(&d), "6", "5");
    // a name that says another format than the one written
    usage(
        &["compress", &d, "-o", &p("x.npy")],
        &["a .sssf model", "x.sssf"],
    );
    usage(
        &["compress", &d, "-o", &m, "--keep-dataset", &p("k.json")],
        &["k.npy"],
    );
    json_of(&sssfactor(&["compress", &d, "-o", &m, "-T", "2", "--json"]));
    usage(
        &["decode", &m, "-o", &p("y.exr")],
        &["an Rd dataset", "y.npy"],
    );
    usage(&["albedo", &m, "-o", &p("a.png")], &["OpenEXR", "a.exr"]);
    usage(&["generate", "-o", &p("g.sssf")], &["g.npy"]);
    usage(
        &["convert", &p("cap"), "-o", &p("c.sssf"), "--kernel", "5"],
        &["c.npy"],
    );
    let scene = p("spot.toml");
    example_scene(Path::new(&scene));
    usage(
        &["render", &scene, "--material", &m, "-o", &p("r.png")],
        &["--png", "r.exr"],
    );
    usage(
        &[
            "render",
            &scene,
            "--material",
            &m,
            "-o",
            &p("r.exr"),
            "--png",
            &p("r.jpg"),
        ],
        &["r.png"],
    );
    for gone in [
        "x.npy", "k.json", "y.exr", "a.png", "g.sssf", "c.sssf", "r.png", "r.exr",
    ] {
        assert!(!dir.path().join(gone).exists(), "{gone} was written");
    }
    // extensions compare without case
    json_of(&sssfactor(&["decode", &m, "-o", &p("UP.NPY"), "--json"]));
    let sim = p("v.NPY");
    simulate("chessboard4", &sim, 4, 5);
    assert!(
        Path::new(&sim).is_file(),
        "v.NPY is a dataset, not a capture folder"
    );
    // compare --diff writes exactly the name given
    let r = p("r.exr");
    json_of(&sssfactor(&[
        "render",
        &scene,
        "--material",
        &m,
        "-o",
        &r,
        "--json",
    ]));
    let diff = p("diff.png");
    let c = json_of(&sssfactor(&[
        "compare", &r, &r, "--diff", &diff, "--scale", "5", "--json",
    ]));
    assert_eq!(c["diff"].as_str(), Some(diff.as_str()));
    assert!(Path::new(&diff).is_file());
    // values the parser can judge alone are usage errors
    usage(
        &["compress", &d, "-o", &p("t0.sssf"), "-T", "0"],
        &["--terms"],
    );
    usage(
        &["convert", &p("cap"), "-o", &p("c.npy"), "--kernel", "14"],
        &["odd", "15x15"],
    );
    usage(
        &["generate", "-o", &p("g.npy"), "--kernel", "4x5"],
        &["odd"],
    );
    // the top-level help lists every exit status
    let help = String::from_utf8_lossy(&sssfactor(&["--help"]).stdout).into_owned();
    for status in ["0 success", "1 error", "2 usage error", "75", "130/143"] {
        assert!(help.contains(status), "{status} not in --help");
    }
}

#[test]
fn small_things_read_as_a_person_expects() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let (d, m) = (p("d.npy"), p("m.sssf"));
    generate(Path::new(&d), "6", "5");
    json_of(&sssfactor(&["compress", &d, "-o", &m, "-T", "2", "--json"]));
    // inspect names the shift as the command line does
    let text = String::from_utf8_lossy(&sssfactor(&["inspect", &m]).stdout).into_owned();
    assert!(text.contains("shift 2d"), "{text}");
    // simulate --list: whole sentences
    let list = String::from_utf8_lossy(&sssfactor(&["simulate", "--list"]).stdout).into_owned();
    for line in list.lines() {
        assert!(line.trim_end().ends_with('.'), "cut mid-sentence: {line}");
    }
    assert!(list.contains("(the paper's synthetic two-material case): marble and skin."));
    // a file where a capture folder is wanted, and the reverse
    let r = sssfactor(&["convert", &d, "-o", &p("c.npy"), "--kernel", "5"]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(1), "{err}");
    assert!(
        err.contains("not a capture folder") && err.contains("needs no conversion"),
        "{err}"
    );
    let cap = p("cap");
    simulate("chessboard4", &cap, 4, 5);
    for args in [
        vec!["inspect", &cap],
        vec!["albedo", &cap, "-o", &p("a.exr")],
    ] {
        let r = sssfactor(&args);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(1), "{err}");
        assert!(
            err.contains("is a capture folder") && err.contains("sssfactor convert"),
            "{err}"
        );
    }
    // channels in R, G, B order in compare's JSON, as in render's
    let scene = p("spot.toml");
    example_scene(Path::new(&scene));
    let r = p("r.exr");
    let rendered = json_of(&sssfactor(&[
        "render",
        &scene,
        "--material",
        &m,
        "-o",
        &r,
        "--json",
    ]));
    let compared = json_of(&sssfactor(&["compare", &r, &r, "--json"]));
    assert_eq!(rendered["channels"], serde_json::json!(["R", "G", "B"]));
    assert_eq!(compared["channels"], rendered["channels"]);
    // every --force says what it does
    for cmd in [
        "compress",
        "convert",
        "decode",
        "sweep",
        "compare-methods",
        "render",
        "compare",
        "albedo",
        "simulate",
        "generate",
    ] {
        let help = String::from_utf8_lossy(&sssfactor(&[cmd, "--help"]).stdout).into_owned();
        // the text follows on the option's line, or on the next
        let lines: Vec<&str> = help.lines().collect();
        let at = lines
            .iter()
            .position(|l| l.contains("--force"))
            .expect("a --force");
        let after = lines[at].split("--force").nth(1).unwrap_or("").trim();
        // (a next line that is another option is not help text)
        let next = lines
            .get(at + 1)
            .map_or("", |l| l.trim())
            .trim_start_matches(|c: char| c != '-' && c.is_whitespace());
        assert!(
            !after.is_empty() || (!next.is_empty() && !next.starts_with('-')),
            "{cmd}: --force has no help"
        );
    }
}
