//! Hostile command lines and files (docs/robustness.md), what they must not
//! touch: nothing the user owns is replaced or removed, no input is a
//! device, a pipe or a link out of its folder, every output honours the
//! umask (inputs that claim more than they hold: tests/hostile_inputs.rs).

mod common;

use std::path::Path;
use std::process::Command;

use common::cli::{BIN, ok, run, s};
use common::hostile::{Fixture, measured, refused_within, snapshot};

#[test]
fn no_output_ever_replaces_a_file_the_command_reads() {
    let f = Fixture::new();
    let (d, m, link) = (f.p("d.npy"), f.p("m.sssf"), f.p("link.npy"));
    let scene = f.p("spot.toml");
    let before = snapshot(f.dir.path());
    // the same file under an output's name: a hard link, a symlink, or
    // reached through a symlinked input
    let (d_sssf, d_link_sssf, d_png) = (f.p("d-as.sssf"), f.p("d-link-as.sssf"), f.p("d-as.png"));
    let (m_npy, m_exr, scene_exr) = (f.p("m-as.npy"), f.p("m-as.exr"), f.p("spot-as.exr"));
    let r_exr = f.p("r.exr");
    let cases: Vec<Vec<&str>> = vec![
        vec!["compress", &d, "-o", &d_sssf, "--force", "-T", "2", "-q"],
        vec!["compress", &link, "-o", &d_sssf, "--force", "-T", "2", "-q"],
        vec![
            "compress",
            &d,
            "-o",
            &d_link_sssf,
            "--force",
            "-T",
            "2",
            "-q",
        ],
        vec![
            "compress", &d, "-o", &d_sssf, "--force", "--method", "nmf", "-T", "2", "-q",
        ],
        vec!["decode", &m, "-o", &m_npy, "--force", "-q"],
        vec![
            "render",
            &scene,
            "--material",
            &m,
            "-o",
            &scene_exr,
            "--force",
        ],
        vec![
            "render",
            &scene,
            "--material",
            &d,
            "-o",
            &r_exr,
            "--png",
            &d_png,
            "--force",
        ],
        vec!["albedo", &m, "-o", &m_exr, "--force"],
    ];
    for args in &cases {
        let out = measured(args);
        assert_eq!(out.code, Some(1), "{args:?}: {}", out.stderr);
        refused_within(&out, 1, &["never replaces a file the command reads"]);
        assert_eq!(snapshot(f.dir.path()), before, "{args:?} changed a file");
    }
    // the same name: refused already by the parser, as a name that says
    // another format
    for args in [
        vec!["compress", &d, "-o", &d, "--force", "-q"],
        vec!["decode", &m, "-o", &m, "--force", "-q"],
        vec!["albedo", &m, "-o", &m, "--force"],
    ] {
        let out = measured(&args);
        refused_within(&out, 2, &["this writes"]);
        assert_eq!(snapshot(f.dir.path()), before, "{args:?} changed a file");
    }
    // a checkpoint path that is the input (a file, but not a checkpoint)
    let out = measured(&["compress", &d, "-o", &f.p("x.sssf"), "--checkpoint", &link]);
    refused_within(&out, 1, &["--checkpoint", "is not a checkpoint"]);
    // or the output, which does not exist yet: the identity check says so
    let x = f.p("x.sssf");
    let out = measured(&["compress", &d, "-o", &x, "--checkpoint", &x]);
    refused_within(&out, 1, &["--checkpoint", "is the input or the output"]);
    assert_eq!(snapshot(f.dir.path()), before);
}

#[test]
fn a_capture_folder_s_files_are_never_outputs_or_working_files() {
    let f = Fixture::new();
    let cap = s(&f.capture());
    // the manifest and an image under the names of a dataset output
    std::fs::hard_link(f.path("cap/capture.json"), f.path("cap/manifest.npy")).unwrap();
    std::fs::hard_link(f.path("cap/img_00001.exr"), f.path("cap/image.npy")).unwrap();
    let manifest = s(&f.path("cap/manifest.npy"));
    let image = s(&f.path("cap/image.npy"));
    let out_model = f.p("x.sssf");
    // a user's file where compress would put its working dataset
    std::fs::write(f.path("x.sssf.dataset.npy"), b"precious").unwrap();
    let before = snapshot(f.dir.path());
    let plain = [
        "compress", &cap, "-o", &out_model, "--kernel", "5", "-T", "2", "-q",
    ];
    let out = measured(&plain);
    refused_within(
        &out,
        1,
        &["x.sssf.dataset.npy", "working dataset", "--force"],
    );
    assert_eq!(snapshot(f.dir.path()), before);
    // a failed run removes the working dataset it made, so a retry is not
    // refused because of it
    // (--max-iterations 0 is refused by the solver, after the conversion)
    let failing = [
        "compress",
        &cap,
        "-o",
        &out_model,
        "--kernel",
        "5",
        "-T",
        "2",
        "--force",
        "--solver",
        "rank1",
        "--max-iterations",
        "0",
        "-q",
    ];
    std::fs::remove_file(f.path("x.sssf.dataset.npy")).unwrap();
    let out = measured(&failing);
    assert_eq!(out.code, Some(1), "{}", out.stderr);
    assert!(!f.path("x.sssf.dataset.npy").exists(), "{}", out.stderr);
    std::fs::write(f.path("x.sssf.dataset.npy"), b"precious").unwrap();
    std::fs::remove_file(f.path("x.sssf.dataset.npy")).unwrap();
    let before = snapshot(f.dir.path());
    for (args, needle) in [
        (
            vec![
                "compress",
                &cap,
                "-o",
                &out_model,
                "--kernel",
                "5",
                "-T",
                "2",
                "--keep-dataset",
                &manifest,
                "--force",
                "-q",
            ],
            "manifest.npy",
        ),
        (
            vec![
                "compress",
                &cap,
                "-o",
                &out_model,
                "--kernel",
                "5",
                "-T",
                "2",
                "--keep-dataset",
                &image,
                "--force",
                "-q",
            ],
            "image.npy",
        ),
        (
            vec![
                "convert", &cap, "-o", &manifest, "--kernel", "5", "--force", "-q",
            ],
            "manifest.npy",
        ),
        (
            vec![
                "convert", &cap, "-o", &image, "--kernel", "5", "--force", "-q",
            ],
            "image.npy",
        ),
    ] {
        let out = measured(&args);
        refused_within(&out, 1, &[needle, "never replaces"]);
        assert_eq!(snapshot(f.dir.path()), before, "{args:?}");
    }
}

#[test]
fn only_a_real_checkpoint_is_resumed_refused_or_removed() {
    let f = Fixture::new();
    std::fs::write(f.path("notes.txt"), b"my notes").unwrap();
    let before = snapshot(f.dir.path());
    for extra in [None, Some("--force"), Some("--resume")] {
        let mut args = vec![
            "compress".to_string(),
            f.p("d.npy"),
            "-o".into(),
            f.p("y.sssf"),
            "--checkpoint".into(),
            f.p("notes.txt"),
            "-q".into(),
        ];
        args.extend(extra.map(String::from));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = measured(&args);
        refused_within(&out, 1, &["notes.txt", "is not a checkpoint"]);
        assert_eq!(snapshot(f.dir.path()), before, "{extra:?}");
    }
    // the default checkpoint path too
    std::fs::write(f.path("y.sssf.ckpt"), b"not mine to delete").unwrap();
    let out = measured(&[
        "compress",
        &f.p("d.npy"),
        "-o",
        &f.p("y.sssf"),
        "--force",
        "-q",
    ]);
    refused_within(&out, 1, &["y.sssf.ckpt", "is not a checkpoint"]);
    assert_eq!(
        std::fs::read(f.path("y.sssf.ckpt")).unwrap(),
        b"not mine to delete"
    );
}

#[test]
fn a_live_run_s_temporary_file_is_not_a_leftover() {
    let f = Fixture::new();
    // a temporary file of a write in flight: its writer holds the lock
    let live = f.path(".z.sssf.AbCdEf.tmp");
    let file = std::fs::File::create(&live).unwrap();
    file.lock().unwrap();
    // and one a killed run left: nobody holds it
    let stale = f.path(".z.sssf.GhIjKl.tmp");
    std::fs::write(&stale, b"half a file").unwrap();
    ok(&run(&[
        "compress",
        &f.p("d.npy"),
        "-o",
        &f.p("z.sssf"),
        "-T",
        "2",
        "-q",
    ]));
    assert!(live.exists(), "a live write's temporary file was removed");
    assert!(!stale.exists(), "a killed write's temporary file was kept");
    drop(file);
    ok(&run(&[
        "compress",
        &f.p("d.npy"),
        "-o",
        &f.p("z.sssf"),
        "-T",
        "2",
        "--force",
        "-q",
    ]));
    assert!(!live.exists(), "unlocked, it is a leftover");
}

/// A FIFO at `path` (mkfifo).
fn mkfifo(path: &Path) {
    let c = std::ffi::CString::new(path.as_os_str().as_encoded_bytes()).unwrap();
    #[allow(unsafe_code)]
    // SAFETY: a valid NUL-terminated path
    let made = unsafe { libc::mkfifo(c.as_ptr(), 0o600) };
    assert_eq!(made, 0);
}

#[test]
fn inputs_that_are_not_regular_files_are_refused_by_what_they_are() {
    let f = Fixture::new();
    let fifo = f.path("pipe.npy");
    mkfifo(&fifo);
    let (fifo, m, d, scene) = (s(&fifo), f.p("m.sssf"), f.p("d.npy"), f.p("spot.toml"));
    let out = f.p("out");
    let folder = s(f.dir.path());
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["inspect", "/dev/zero"], "character device"),
        (
            vec!["decode", "/dev/urandom", "-o", &out],
            "character device",
        ),
        (
            vec!["compress", "/dev/zero", "-o", &out],
            "character device",
        ),
        (vec!["compress", &fifo, "-o", &out], "FIFO"),
        (
            vec!["eval", &m, "--against", "/dev/zero"],
            "character device",
        ),
        (
            vec!["eval", "/dev/zero", "--against", &d],
            "character device",
        ),
        (
            vec!["render", &scene, "--material", "/dev/zero", "-o", &out],
            "character device",
        ),
        (
            vec!["render", "/dev/zero", "--material", &m, "-o", &out],
            "character device",
        ),
        (vec!["albedo", &fifo, "-o", &out], "FIFO"),
        (
            vec!["compare", "/dev/zero", "/dev/zero"],
            "character device",
        ),
        (
            vec!["simulate", "/dev/zero", "-o", &out],
            "character device",
        ),
        (vec!["inspect", &folder], "directory"),
    ];
    for (args, kind) in &cases {
        let m = measured(args);
        refused_within(&m, 1, &[kind]);
        assert!(!f.path("out").exists(), "{args:?} wrote an output");
    }
    // a capture folder whose manifest is a device, or whose image is a folder
    let cap = f.capture();
    let manifest = cap.join("capture.json");
    let text = std::fs::read_to_string(&manifest).unwrap();
    std::fs::remove_file(&manifest).unwrap();
    std::os::unix::fs::symlink("/dev/zero", &manifest).unwrap();
    let m = measured(&["convert", &s(&cap), "-o", &out, "--kernel", "5"]);
    refused_within(&m, 1, &["capture.json", "character device"]);
    std::fs::remove_file(&manifest).unwrap();
    std::fs::write(&manifest, text.replace("img_00002.exr", "sub")).unwrap();
    std::fs::create_dir(cap.join("sub")).unwrap();
    let m = measured(&["convert", &s(&cap), "-o", &out, "--kernel", "5"]);
    refused_within(&m, 1, &["sub", "directory"]);
}

#[test]
fn capture_images_must_resolve_inside_the_folder() {
    let f = Fixture::new();
    let cap = f.capture();
    let outside = f.path("outside");
    std::fs::create_dir(&outside).unwrap();
    std::fs::rename(cap.join("img_00003.exr"), outside.join("img_00003.exr")).unwrap();
    std::os::unix::fs::symlink(&outside, cap.join("away")).unwrap();
    let manifest = cap.join("capture.json");
    let text = std::fs::read_to_string(&manifest).unwrap();
    std::fs::write(
        &manifest,
        text.replace("img_00003.exr", "away/img_00003.exr"),
    )
    .unwrap();
    let m = measured(&["convert", &s(&cap), "-o", &f.p("c.npy"), "--kernel", "5"]);
    refused_within(&m, 1, &["away/img_00003.exr", "outside the capture folder"]);
    // a symlink that stays inside is fine
    std::fs::rename(outside.join("img_00003.exr"), cap.join("img_00003.exr")).unwrap();
    std::fs::remove_file(cap.join("away")).unwrap();
    std::os::unix::fs::symlink(".", cap.join("away")).unwrap();
    ok(&run(&[
        "convert",
        &s(&cap),
        "-o",
        &f.p("c.npy"),
        "--kernel",
        "5",
        "-q",
    ]));
}

#[test]
fn every_output_honours_the_umask() {
    use std::os::unix::fs::PermissionsExt;
    let f = Fixture::new();
    let (d, m, scene) = (f.p("d.npy"), f.p("m.sssf"), f.p("spot.toml"));
    for (mask, want) in [("022", 0o644), ("027", 0o640), ("077", 0o600)] {
        let outs = [
            f.p(&format!("m{mask}.sssf")),
            f.p(&format!("r{mask}.exr")),
            f.p(&format!("r{mask}.png")),
            f.p(&format!("a{mask}.exr")),
            f.p(&format!("d{mask}.npy")),
        ];
        let script = format!(
            "umask {mask} && {bin} compress {d} -o {o0} -T 2 -q && \
             {bin} render {scene} --material {m} -o {o1} --png {o2} && \
             {bin} albedo {m} -o {o3} && {bin} decode {m} -o {o4} -q",
            bin = BIN,
            o0 = outs[0],
            o1 = outs[1],
            o2 = outs[2],
            o3 = outs[3],
            o4 = outs[4],
        );
        let r = common::cli::output(Command::new("sh").arg("-c").arg(&script));
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        for o in &outs {
            let mode = std::fs::metadata(o).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, want, "{o} under umask {mask}: {mode:o}");
        }
    }
}

#[test]
fn a_folder_replaced_as_a_whole_never_holds_the_command_s_input() {
    let f = Fixture::new();
    let cap = f.capture();
    let scene = cap.join("scene.toml");
    std::fs::write(&scene, run(&["simulate", "--print", "chessboard4"]).stdout).unwrap();
    let before = snapshot(f.dir.path());
    let m = measured(&[
        "simulate",
        &s(&scene),
        "-o",
        &s(&cap),
        "--grid",
        "4",
        "--kernel",
        "5",
        "--force",
        "-q",
    ]);
    refused_within(&m, 1, &["scene.toml", "never replaces"]);
    assert_eq!(snapshot(f.dir.path()), before);
}

/// `simulate --force` over an earlier capture replaces only that capture's
/// files (its manifest and the images it lists): the user's other files
/// stay, a folder whose manifest is not one is refused untouched, and so
/// is a foreign file under a name the new capture writes.
#[test]
fn a_replaced_capture_keeps_the_user_s_files() {
    let dir = tempfile::tempdir().unwrap();
    let cap = dir.path().join("cap");
    let c = s(&cap);
    common::cli::simulate("chessboard4", &c, 4, 5);
    std::fs::write(cap.join("notes.txt"), "mine").unwrap();
    std::fs::create_dir(cap.join("sub")).unwrap();
    std::fs::write(cap.join("sub/y.txt"), "mine too").unwrap();
    let again = |grid: &str| {
        measured(&[
            "simulate",
            "chessboard4",
            "-o",
            &c,
            "--grid",
            grid,
            "--kernel",
            "5",
            "-q",
            "--force",
        ])
    };
    assert_eq!(again("6").code, Some(0));
    let images = std::fs::read_dir(&cap)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .ends_with(".exr")
        })
        .count();
    assert_eq!(images, 36, "the new capture's images, and no earlier one");
    assert_eq!(
        std::fs::read_to_string(cap.join("notes.txt")).unwrap(),
        "mine"
    );
    assert_eq!(
        std::fs::read_to_string(cap.join("sub/y.txt")).unwrap(),
        "mine too"
    );
    // a foreign file under a name the new capture writes: refused, untouched
    std::fs::write(cap.join("img_00050.exr"), "not an image").unwrap();
    let before = snapshot(dir.path());
    refused_within(&again("8"), 1, &["img_00050.exr", "not overwritten"]);
    assert_eq!(snapshot(dir.path()), before);
    // a manifest that is not one: nothing in the folder can be told ours
    std::fs::write(cap.join("capture.json"), "not json at all").unwrap();
    let before = snapshot(dir.path());
    refused_within(&again("6"), 1, &["capture.json", "not overwritten"]);
    assert_eq!(snapshot(dir.path()), before);
}

/// One command never names one file as two of its outputs (one would
/// replace the other), and `demo` replaces an earlier demo only with
/// --force: each refused before anything is written.
#[test]
fn a_command_s_outputs_are_distinct_and_never_silently_replaced() {
    let f = Fixture::new();
    let (scene, m) = (f.p("spot.toml"), f.p("m.sssf"));
    ok(&run(&[
        "render",
        &scene,
        "--material",
        &m,
        "-o",
        &f.p("r.exr"),
        "-q",
    ]));
    let before = snapshot(f.dir.path());
    let (z, r, png, dot_png) = (f.p("z.exr"), f.p("r.exr"), f.p("p.png"), f.p("./p.png"));
    let (d, e) = (f.p("d.png"), f.p("e.png"));
    let cases: [(Vec<&str>, &str); 3] = [
        (
            vec![
                "render",
                &scene,
                "--material",
                &m,
                "-o",
                &z,
                "--irradiance",
                &z,
            ],
            "-o and --irradiance",
        ),
        (
            vec!["compare", &r, &r, "--png", &png, &dot_png],
            "--png and --png",
        ),
        (
            vec!["compare", &r, &r, "--diff", &d, "--png", &d, &e],
            "--diff and --png",
        ),
    ];
    for (args, names) in &cases {
        refused_within(&measured(args), 1, &["named as two outputs", names]);
        assert_eq!(snapshot(f.dir.path()), before, "{args:?}");
    }
    // demo: an earlier demo's files are replaced with --force only
    let demo = f.p("demo");
    ok(&run(&["demo", "-o", &demo, "-q"]));
    std::fs::write(f.path("demo/report.html"), "my edits").unwrap();
    let before = snapshot(f.dir.path());
    refused_within(
        &measured(&["demo", "-o", &demo, "-q"]),
        1,
        &["already exists", "--force"],
    );
    assert_eq!(snapshot(f.dir.path()), before);
    ok(&run(&["demo", "-o", &demo, "-q", "--force"]));
    assert!(
        std::fs::read_to_string(f.path("demo/report.html"))
            .unwrap()
            .contains("<html")
    );
}
