//! `compress --target-*` and `sweep` really interrupted: SIGTERM in the
//! sweep's pass (before any fit is kept) and between fits exits 75 naming
//! the command that continues it; SIGKILL just after a fit is kept, in the
//! middle of keeping one, and after the output is in place; each resumed
//! (again and again) to the bytes of an uninterrupted run, with nothing
//! left beside the output. Every run is held at its moment
//! (lib/src/pause.rs).

mod common;

use std::path::{Path, PathBuf};

use common::cli::{finish, held, ok, run, s, send};

struct Setup {
    _tmp: tempfile::TempDir,
    dir: PathBuf,
    input: String,
    reference: Vec<u8>,
}

impl Setup {
    /// veined-marble 32², 9 × 9: at this target the search quantizes
    /// candidates, fits 24 files with exit terms and nmf's ranks 1, 2, 4
    /// (measured), each one a step of its journal.
    fn new() -> Self {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().to_path_buf();
        let input = s(&dir.join("v.npy"));
        common::cli::simulate("veined-marble", &input, 32, 9);
        let mut setup = Setup {
            _tmp: tmp,
            dir,
            input,
            reference: Vec::new(),
        };
        let out = setup.out("reference.sssf");
        let mut args = setup.args(&out);
        args.push("--json");
        let summary = ok(&run(&args));
        assert!(
            summary["exit_term_fits"].as_u64().unwrap() >= 8
                && !summary["ranks_tried"].as_array().unwrap().is_empty(),
            "the search fits too few files to interrupt: {summary}"
        );
        setup.reference = std::fs::read(&out).unwrap();
        setup
    }

    fn out(&self, name: &str) -> String {
        s(&self.dir.join(name))
    }

    fn args<'a>(&'a self, output: &'a str) -> Vec<&'a str> {
        vec![
            "compress",
            &self.input,
            "-o",
            output,
            "--target-rmse",
            "1e-3",
            "-T",
            "8",
            "-P",
            "3",
            "-q",
        ]
    }

    /// Resumes the run of `output` to its end; checks its bytes and that
    /// nothing but the inputs and outputs is left in the folder.
    fn resume_to_the_reference(&self, output: &str, what: &str) {
        let mut args = self.args(output);
        args.push("--resume");
        ok(&run(&args));
        assert!(
            std::fs::read(output).unwrap() == self.reference,
            "{what}: the resumed file differs from the uninterrupted one"
        );
        self.nothing_left(what);
    }

    /// No checkpoint, temporary file or spill folder in the folder.
    fn nothing_left(&self, what: &str) {
        let left: Vec<String> = std::fs::read_dir(&self.dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with('.') || n.ends_with(".ckpt") || n.ends_with(".pause"))
            .collect();
        assert!(left.is_empty(), "{what}: left behind {left:?}");
    }
}

fn mark_of(output: &str) -> PathBuf {
    PathBuf::from(format!("{output}.pause"))
}

/// A run held at `point`, sent SIGTERM there, let go: it exits 75 with a
/// checkpoint and says how to continue.
fn terminate_at(setup: &Setup, output: &str, point: &str) {
    let mark = mark_of(output);
    let mut child = held(&setup.args(output), point, &mark);
    send(&mut child, "-TERM");
    std::fs::remove_file(&mark).unwrap();
    let out = finish(child, "a terminated target run");
    let said = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(75), "{point}: {said}");
    assert!(
        said.contains("progress saved in") && said.contains("--resume"),
        "{point}: {said}"
    );
    assert!(!Path::new(output).exists(), "{point}: no output yet");
    assert!(Path::new(&format!("{output}.ckpt")).exists(), "{point}");
}

/// A run held at `point` and killed there.
fn kill_at(setup: &Setup, output: &str, point: &str) {
    let mut child = held(&setup.args(output), point, &mark_of(output));
    child.kill().unwrap();
    child.wait().unwrap();
    let _ = std::fs::remove_file(mark_of(output));
}

#[test]
fn sigterm_in_the_sweep_and_between_fits_exits_75_and_resumes_to_the_same_bytes() {
    let setup = Setup::new();
    // in the sweep's pass: no fit kept yet, the journal written empty
    let out = setup.out("sweep.sssf");
    terminate_at(&setup, &out, "sweep:chunk#2");
    setup.resume_to_the_reference(&out, "SIGTERM in the sweep");
    // after the third fit is kept
    let out = setup.out("fits.sssf");
    terminate_at(&setup, &out, "written:fits.sssf.ckpt#3");
    // another target's resume is refused, naming what differs
    let mut other: Vec<&str> = setup.args(&out);
    other[5] = "2e-3";
    other.push("--resume");
    common::cli::refused(&run(&other), "search target rmse: was 0.001, now 0.002");
    // without --resume or --force, the journal is not overwritten
    common::cli::refused(&run(&setup.args(&out)), "add --resume");
    setup.resume_to_the_reference(&out, "SIGTERM after the third fit");
}

#[test]
fn sigkill_at_any_moment_resumes_to_the_same_bytes() {
    let setup = Setup::new();
    for (i, point) in ["written:{}.ckpt#1", "written:{}.ckpt#6", "write:{}.ckpt#4"]
        .iter()
        .enumerate()
    {
        let name = format!("k{i}.sssf");
        let out = setup.out(&name);
        kill_at(&setup, &out, &point.replace("{}", &name));
        setup.resume_to_the_reference(&out, point);
    }
    // killed again and again: each resumed run killed at its own second write
    let out = setup.out("again.sssf");
    kill_at(&setup, &out, "written:again.sssf.ckpt#2");
    let mut args = setup.args(&out);
    args.push("--resume");
    for _ in 0..3 {
        let mut child = held(&args, "written:again.sssf.ckpt#2", &mark_of(&out));
        child.kill().unwrap();
        child.wait().unwrap();
        let _ = std::fs::remove_file(mark_of(&out));
    }
    setup.resume_to_the_reference(&out, "killed four times");
    // killed once the output is in place, before its journal is removed:
    // --resume says it is complete and removes the journal
    let out = setup.out("done.sssf");
    kill_at(&setup, &out, "written:done.sssf");
    assert!(std::fs::read(&out).unwrap() == setup.reference);
    let mut args = setup.args(&out);
    args.push("--resume");
    let done = run(&args);
    ok(&done);
    let said = done.stdout;
    assert!(
        String::from_utf8_lossy(&said).contains("is complete"),
        "{}",
        String::from_utf8_lossy(&said)
    );
    setup.nothing_left("killed after the output was written");
}

/// A sweep's files, keyed by name: its kept models' bytes, and sweep.json's
/// points without their times (those are measured, never the same twice).
fn sweep_result(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let models = dir.join("models");
    let mut names: Vec<_> = std::fs::read_dir(&models)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    names.sort();
    for name in names {
        out.push((
            name.to_string_lossy().into_owned(),
            std::fs::read(models.join(&name)).unwrap(),
        ));
    }
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("sweep.json")).unwrap()).unwrap();
    for key in ["points", "quantized_points"] {
        for p in json[key].as_array().unwrap() {
            let p = if p["point"].is_object() {
                &p["point"]
            } else {
                p
            };
            let fields: Vec<String> = ["T", "P", "rmse", "max_abs_err", "bytes", "spot_psnr"]
                .iter()
                .map(|k| p[*k].to_string())
                .collect();
            out.push((key.to_string(), fields.join(" ").into_bytes()));
        }
    }
    out
}

#[test]
fn an_interrupted_sweep_resumes_to_the_same_files() {
    let tmp = tempfile::tempdir().unwrap();
    let input = s(&tmp.path().join("v.npy"));
    common::cli::simulate("veined-marble", &input, 32, 9);
    let args = |dir: &str| -> Vec<String> {
        [
            "sweep",
            &input,
            "-o",
            dir,
            "-T",
            "1,2,4,8",
            "-P",
            "1,2,3",
            "--keep-models",
            "-q",
        ]
        .map(String::from)
        .to_vec()
    };
    let reference_dir = s(&tmp.path().join("reference"));
    let a = args(&reference_dir);
    ok(&run(&a.iter().map(String::as_str).collect::<Vec<_>>()));
    let reference = sweep_result(Path::new(&reference_dir));
    assert!(
        reference
            .iter()
            .filter(|(k, _)| k == "quantized_points")
            .count()
            >= 4,
        "too few quantized fits to interrupt"
    );
    let check = |dir: &str, what: &str| {
        let mut resume = args(dir);
        resume.push("--resume".into());
        ok(&run(&resume.iter().map(String::as_str).collect::<Vec<_>>()));
        assert!(
            sweep_result(Path::new(dir)) == reference,
            "{what}: the resumed sweep differs"
        );
        let left: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with('.') || n.ends_with(".ckpt"))
            .collect();
        assert!(left.is_empty(), "{what}: left behind {left:?}");
    };
    // SIGTERM after the second quantized fit: 75, and the command to continue
    let dir = s(&tmp.path().join("term"));
    let a = args(&dir);
    let a: Vec<&str> = a.iter().map(String::as_str).collect();
    let mark = tmp.path().join("term.pause");
    let mut child = held(&a, "written:sweep.ckpt#2", &mark);
    send(&mut child, "-TERM");
    std::fs::remove_file(&mark).unwrap();
    let out = finish(child, "a terminated sweep");
    let said = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(75), "{said}");
    assert!(said.contains("--resume"), "{said}");
    check(&dir, "SIGTERM after the second fit");
    // SIGKILL in the sweep's pass, and in the middle of a journal write
    for (name, point) in [
        ("kill-pass", "sweep:chunk#2"),
        ("kill-write", "write:sweep.ckpt#3"),
    ] {
        let dir = s(&tmp.path().join(name));
        let a = args(&dir);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        let mark = tmp.path().join(format!("{name}.pause"));
        let mut child = held(&a, point, &mark);
        child.kill().unwrap();
        child.wait().unwrap();
        let _ = std::fs::remove_file(&mark);
        check(&dir, point);
    }
}
