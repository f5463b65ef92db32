//! Hostile command lines and files (docs/robustness.md): nothing the user
//! owns is replaced or removed, no input that claims more than it holds
//! grows the process past 300 MiB, and each refusal is exit status 1 (2 for
//! a usage error) with a message that names the culprit.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::cli::{BIN, PATIENCE, ok, run, s};
use common::forge::{Container, Raw};

/// What a run of the binary did: exit status, stderr, and its peak
/// resident memory (the kernel's high-water mark, from wait4).
struct Measured {
    code: Option<i32>,
    stderr: String,
    peak_bytes: u64,
}

/// Runs `sssfactor ARGS` (stdout discarded), waiting at most PATIENCE.
// reaped by wait4 below (which also gives its peak memory), not Child::wait
#[allow(clippy::zombie_processes)]
fn measured(args: &[&str]) -> Measured {
    let child = Command::new(BIN)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id() as libc::pid_t;
    let mut stderr = child.stderr.unwrap();
    let reader = std::thread::spawn(move || {
        let mut text = String::new();
        std::io::Read::read_to_string(&mut stderr, &mut text).unwrap();
        text
    });
    let start = Instant::now();
    let (status, usage) = loop {
        let mut status = 0;
        #[allow(unsafe_code)]
        // SAFETY: rusage is plain data, written by the kernel
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        #[allow(unsafe_code)]
        // SAFETY: pid is our child, not yet reaped; the pointers are valid
        let got = unsafe { libc::wait4(pid, &mut status, libc::WNOHANG, &mut usage) };
        assert!(got >= 0, "wait4 failed");
        if got == pid {
            break (status, usage);
        }
        if start.elapsed() > PATIENCE {
            #[allow(unsafe_code)]
            // SAFETY: signalling our own child
            unsafe {
                libc::kill(pid, libc::SIGKILL)
            };
            panic!("{args:?} ran past {PATIENCE:?}");
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    Measured {
        code: libc::WIFEXITED(status).then(|| libc::WEXITSTATUS(status)),
        stderr: reader.join().unwrap(),
        peak_bytes: usage.ru_maxrss as u64 * 1024,
    }
}

const MOST: u64 = 300 << 20;

/// Asserts a refusal: `code`, every needle in the message, no panic, and
/// peak memory under 300 MiB.
fn refused_within(m: &Measured, code: i32, needles: &[&str]) {
    assert_eq!(m.code, Some(code), "{}", m.stderr);
    for n in needles {
        assert!(m.stderr.contains(n), "{n:?} not in: {}", m.stderr);
    }
    assert!(!m.stderr.contains("panicked"), "{}", m.stderr);
    assert!(
        m.peak_bytes < MOST,
        "{} MiB peak: {}",
        m.peak_bytes >> 20,
        m.stderr
    );
}

/// Every file under `dir` with its bytes, to compare before and after.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            let meta = std::fs::symlink_metadata(&p).unwrap();
            if meta.is_dir() {
                stack.push(p);
            } else if meta.is_file() {
                out.push((p.clone(), std::fs::read(&p).unwrap()));
            } else {
                out.push((p, Vec::new()));
            }
        }
    }
    out.sort();
    out
}

struct Fixture {
    dir: tempfile::TempDir,
}

impl Fixture {
    fn new() -> Self {
        let f = Fixture {
            dir: tempfile::tempdir().unwrap(),
        };
        ok(&run(&[
            "generate",
            "-o",
            &f.p("d.npy"),
            "--grid",
            "8",
            "--kernel",
            "5",
            "-q",
        ]));
        ok(&run(&[
            "compress",
            &f.p("d.npy"),
            "-o",
            &f.p("m.sssf"),
            "-T",
            "2",
            "-P",
            "1",
            "-q",
        ]));
        common::cli::example_scene(&f.path("spot.toml"));
        std::os::unix::fs::symlink("d.npy", f.path("link.npy")).unwrap();
        // the inputs again under names an output of another kind may have
        for (input, alias) in [
            ("d.npy", "d-as.sssf"),
            ("d.npy", "d-as.png"),
            ("m.sssf", "m-as.npy"),
            ("m.sssf", "m-as.exr"),
            ("spot.toml", "spot-as.exr"),
        ] {
            std::fs::hard_link(f.path(input), f.path(alias)).unwrap();
        }
        std::os::unix::fs::symlink("d.npy", f.path("d-link-as.sssf")).unwrap();
        f
    }
    /// A 4 x 4-light chessboard capture folder, `cap`, in the fixture.
    fn capture(&self) -> PathBuf {
        let cap = self.path("cap");
        common::cli::simulate("chessboard4", &s(&cap), 4, 5);
        cap
    }
    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }
    fn p(&self, name: &str) -> String {
        s(&self.path(name))
    }
}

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
