//! Real processes, really killed: `compress` stopped by SIGKILL at many
//! moments (between units, in the middle of checkpoint writes, while the
//! output is written, between krylov products) and by SIGINT and SIGTERM
//! resumes to the bytes of an uninterrupted run, and never leaves a partial
//! output behind. Every run is held at its moment (lib/src/pause.rs), so
//! every kill lands where it is named.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output};
use std::time::Duration;

use common::cli::{BIN, finish, held, run, send};
use serde_json::Value;

fn ok(out: &Output) -> &Output {
    assert!(
        out.status.success(),
        "failed ({:?}): {}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

struct Setup {
    _dir: tempfile::TempDir,
    dir: PathBuf,
    input: String,
}

impl Setup {
    fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().to_path_buf();
        let input = path.join("d.npy").to_str().unwrap().to_string();
        ok(&run(&[
            "generate", "-o", &input, "--grid", "64x64", "--kernel", "15", "--layout", "veins",
            "-q",
        ]));
        Setup {
            _dir: dir,
            dir: path,
            input,
        }
    }

    fn out(&self, name: &str) -> String {
        self.dir.join(name).to_str().unwrap().to_string()
    }

    /// The compress command line for `output` (4096 rows, 16 MiB budget:
    /// about 30 blocks a pass, each a unit of work; 24 MiB for krylov,
    /// which keeps the aligned means).
    fn args<'a>(&'a self, output: &'a str, solver: &'a str) -> Vec<&'a str> {
        vec![
            "compress",
            &self.input,
            "-o",
            output,
            "-T",
            "8",
            "-P",
            "3",
            "--solver",
            solver,
            "--max-iterations",
            "6",
            // the paper's model: exit terms' basis sample would not fit
            // budgets this small (tests/resume.rs interrupts exit terms)
            "--exit-terms",
            "0",
            "--mem-budget",
            if solver == "krylov" { "24M" } else { "16M" },
            "--checkpoint-every",
            "0",
            "-q",
        ]
    }
}

/// The checkpoint's sequence number, if one can be read now.
fn sequence(ckpt: &Path) -> Option<u64> {
    sssfactor::checkpoint::read_header(ckpt).ok()?["sequence"].as_u64()
}

fn temp_of(path: &Path) -> Option<PathBuf> {
    let prefix = format!(".{}.", path.file_name()?.to_str()?);
    std::fs::read_dir(path.parent()?)
        .ok()?
        .flatten()
        .map(|e| e.path())
        .find(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                // tempfile's names: six random characters before ".tmp"
                .is_some_and(|n| {
                    n.len() == prefix.len() + 10 && n.starts_with(&prefix) && n.ends_with(".tmp")
                })
        })
}

/// Where to stop a run: a point the run is held at (lib/src/pause.rs), so
/// that every kill and signal lands exactly there.
#[derive(Clone, Copy, Debug)]
enum Moment {
    /// Just after the n-th checkpoint is in place.
    AfterCheckpoint(u64),
    /// In the middle of the n-th checkpoint write (the first: while no
    /// checkpoint exists yet).
    InCheckpointWrite(u64),
    /// In the middle of writing the output.
    InOutputWrite,
    /// Before the krylov solver's n-th product over the means in memory.
    BeforeKrylovProduct(u64),
}

impl Moment {
    /// The pause point of this moment in a run writing `output`.
    fn point(self, output: &Path) -> String {
        let name = output.file_name().unwrap().to_str().unwrap();
        match self {
            Moment::AfterCheckpoint(n) => format!("written:{name}.ckpt#{n}"),
            Moment::InCheckpointWrite(n) => format!("write:{name}.ckpt#{n}"),
            Moment::InOutputWrite => format!("write:{name}"),
            Moment::BeforeKrylovProduct(n) => format!("krylov:product#{n}"),
        }
    }
}

/// A run of `args` (writing `output`) held at `moment`, and the mark whose
/// removal lets it go on; asserts that the files on disk are those of that
/// moment.
fn hold(args: &[&str], output: &Path, moment: Moment) -> (Child, PathBuf) {
    let mark = PathBuf::from(format!("{}.pause", output.display()));
    let child = held(args, &moment.point(output), &mark);
    let ckpt = PathBuf::from(format!("{}.ckpt", output.display()));
    assert!(!output.exists(), "{moment:?}: the output is not there yet");
    match moment {
        Moment::AfterCheckpoint(n) => {
            assert_eq!(sequence(&ckpt), Some(n), "{moment:?}");
            assert!(temp_of(&ckpt).is_none(), "{moment:?}");
        }
        Moment::InCheckpointWrite(n) => {
            assert_eq!(sequence(&ckpt), (n > 1).then(|| n - 1), "{moment:?}");
            assert!(temp_of(&ckpt).is_some(), "{moment:?}");
        }
        Moment::InOutputWrite => assert!(temp_of(output).is_some(), "{moment:?}"),
        Moment::BeforeKrylovProduct(_) => assert!(ckpt.exists(), "{moment:?}"),
    }
    (child, mark)
}

/// Kills a run of `args` at `moment`.
fn kill_at(args: &[&str], output: &Path, moment: Moment) {
    let (mut child, _mark) = hold(args, output, moment);
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!output.exists(), "{moment:?}: killed before its output");
}

fn uninterrupted(s: &Setup, solver: &str) -> (Vec<u8>, u64) {
    let out = s.out(&format!("reference-{solver}.sssf"));
    let mut args = s.args(&out, solver);
    args.extend(["--json", "--force"]);
    let summary: Value = serde_json::from_slice(&ok(&run(&args)).stdout).unwrap();
    let units = summary["checkpoints_written"].as_u64().unwrap();
    (std::fs::read(&out).unwrap(), units)
}

/// Kills a run at each moment, resumes it, and compares the result with
/// `reference`, the uninterrupted run's bytes.
fn kill_and_resume(s: &Setup, solver: &str, reference: &[u8], moments: &[Moment]) {
    for (i, &moment) in moments.iter().enumerate() {
        let out = s.out(&format!("{solver}-{i}.sssf"));
        let args = s.args(&out, solver);
        kill_at(&args, Path::new(&out), moment);
        let mut resume = args.clone();
        resume.push("--resume");
        ok(&run(&resume));
        let ckpt = PathBuf::from(format!("{out}.ckpt"));
        assert!(!ckpt.exists(), "the checkpoint is removed on success");
        assert!(temp_of(&ckpt).is_none() && temp_of(Path::new(&out)).is_none());
        assert!(
            std::fs::read(&out).unwrap() == reference,
            "{solver}: killed at {moment:?}, the resumed file differs"
        );
    }
}

#[test]
fn sigkill_at_many_moments_resumes_to_identical_bytes() {
    let s = Setup::new();
    let (reference, units) = uninterrupted(&s, "gram");
    assert!(units >= 40, "only {units} units");
    let mut moments: Vec<Moment> = (0..8)
        .map(|i| Moment::AfterCheckpoint(1 + i * (units - 2) / 7))
        .collect();
    moments.extend([
        Moment::InCheckpointWrite(1),
        Moment::InCheckpointWrite(units / 3),
        Moment::InCheckpointWrite(units * 2 / 3),
        Moment::InOutputWrite,
    ]);
    kill_and_resume(&s, "gram", &reference, &moments);
}

#[test]
fn sigkill_during_rank1_subspace_and_krylov_resumes_to_identical_bytes() {
    let s = Setup::new();
    for solver in ["rank1", "subspace", "krylov"] {
        let (reference, units) = uninterrupted(&s, solver);
        let mut moments = vec![
            Moment::AfterCheckpoint(units / 4),
            Moment::InCheckpointWrite(units / 2),
            Moment::AfterCheckpoint(units * 3 / 4),
        ];
        if solver == "krylov" {
            // in the products over the means in memory, after every
            // checkpoint of the aligning pass
            moments.push(Moment::BeforeKrylovProduct(2));
        }
        kill_and_resume(&s, solver, &reference, &moments);
    }
}

#[test]
fn sigint_saves_a_checkpoint_and_prints_the_resume_command() {
    let s = Setup::new();
    let (reference, _) = uninterrupted(&s, "gram");
    let out = s.out("int.sssf");
    let ckpt = PathBuf::from(format!("{out}.ckpt"));
    let args = s.args(&out, "gram");
    let done = signal_at(&args, Path::new(&out), Moment::AfterCheckpoint(3), "-INT");
    let stderr = String::from_utf8_lossy(&done.stderr);
    assert_eq!(done.status.code(), Some(75), "{stderr}");
    assert!(stderr.contains("progress saved in"), "{stderr}");
    assert!(
        stderr.contains("resume with:") && stderr.contains("--resume"),
        "{stderr}"
    );
    // the stop came at the end of the unit after the third checkpoint
    assert_eq!(sequence(&ckpt), Some(4));
    assert!(!Path::new(&out).exists());

    // the input changed (touched): refused, naming what differs
    let input_time = std::fs::metadata(&s.input).unwrap().modified().unwrap();
    let file = std::fs::File::options().write(true).open(&s.input).unwrap();
    file.set_modified(input_time + Duration::from_secs(5))
        .unwrap();
    let mut resume = args.clone();
    resume.push("--resume");
    let refused = run(&resume);
    let msg = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1));
    assert!(msg.contains("reading mtime_ns: was"), "{msg}");
    file.set_modified(input_time).unwrap();

    // an option that matters changed: refused
    let mut other = resume.clone();
    other[7] = "7"; // -P 3 -> -P 7
    let refused = run(&other);
    let msg = String::from_utf8_lossy(&refused.stderr);
    assert!(msg.contains("P: was 3, now 7"), "{msg}");

    // without --resume: told how to resume or start over
    let refused = run(&args);
    let msg = String::from_utf8_lossy(&refused.stderr);
    assert!(msg.contains("--resume") && msg.contains("--force"), "{msg}");

    // resumed without -q: it says where it resumed, and in a pipe its
    // progress comes as plain lines (every one, as asked)
    let loud: Vec<&str> = resume.iter().copied().filter(|a| *a != "-q").collect();
    let done = common::cli::output(
        Command::new(BIN)
            .args(&loud)
            .env("SSSFACTOR_PROGRESS_EVERY", "0"),
    );
    let stderr = String::from_utf8_lossy(&done.stderr);
    assert!(done.status.success(), "{stderr}");
    let first = stderr.lines().next().unwrap_or_default();
    assert!(
        first.starts_with(&format!(
            "resuming from {}: stage gram, row ",
            ckpt.display()
        )) && first.contains("after 0 passes over the data"),
        "{stderr}"
    );
    assert!(
        stderr.contains("sssfactor: [")
            && stderr.contains("colour regression: ")
            && stderr.contains(" rows, pass 2 of 2"),
        "{stderr}"
    );
    assert!(std::fs::read(&out).unwrap() == reference);
    assert!(!ckpt.exists());
}

#[test]
fn force_discards_a_checkpoint_and_starts_over() {
    let s = Setup::new();
    let (reference, _) = uninterrupted(&s, "gram");
    let out = s.out("force.sssf");
    let args = s.args(&out, "gram");
    kill_at(&args, Path::new(&out), Moment::AfterCheckpoint(5));
    let mut force = args.clone();
    force.push("--force");
    ok(&run(&force));
    assert!(std::fs::read(&out).unwrap() == reference);
    assert!(!PathBuf::from(format!("{out}.ckpt")).exists());
}

#[test]
fn a_run_killed_after_its_output_was_written_resumes_as_complete() {
    let s = Setup::new();
    let out = s.out("late.sssf");
    let ckpt = PathBuf::from(format!("{out}.ckpt"));
    let args = s.args(&out, "gram");
    kill_at(&args, Path::new(&out), Moment::AfterCheckpoint(5));
    let stale = std::fs::read(&ckpt).unwrap();
    let mut resume = args.clone();
    resume.push("--resume");
    ok(&run(&resume));
    let done = std::fs::read(&out).unwrap();
    // as if killed between writing the output and removing the checkpoint
    std::fs::write(&ckpt, &stale).unwrap();
    let again = run(&resume);
    ok(&again);
    assert!(String::from_utf8_lossy(&again.stdout).contains("is complete"));
    assert!(!ckpt.exists() && std::fs::read(&out).unwrap() == done);
    // an output made with other options is another run's: not touched
    std::fs::write(&ckpt, &stale).unwrap();
    let mut other = resume.clone();
    other[5] = "7"; // -T 8 -> -T 7
    let refused = run(&other);
    assert_eq!(refused.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("already exists"));
    assert!(std::fs::read(&out).unwrap() == done);
}

/// Holds a run of `args` at `moment`, sends it `signal`, lets it go on and
/// waits for its end.
fn signal_at(args: &[&str], output: &Path, moment: Moment, signal: &str) -> Output {
    let (mut child, mark) = hold(args, output, moment);
    send(&mut child, signal);
    std::fs::remove_file(&mark).unwrap();
    finish(child, "a signalled run")
}

/// Asserts that a `--json` run stopped by a signal exited 75, said so in
/// its JSON naming `ckpt`, and left a checkpoint of stage `stage`.
fn stopped_with_json(done: &Output, ckpt: &Path, stage: &str) {
    let stderr = String::from_utf8_lossy(&done.stderr);
    assert_eq!(done.status.code(), Some(75), "{stderr}");
    let json: Value = serde_json::from_slice(&done.stdout).expect("stdout is JSON");
    assert_eq!(json["interrupted"], true, "{json}");
    assert_eq!(json["checkpoint"].as_str(), ckpt.to_str());
    let header = sssfactor::checkpoint::read_header(ckpt).unwrap();
    assert_eq!(header["stage"], stage, "{header}");
}

#[test]
fn sigterm_reports_json_and_resumes_with_other_threads_to_the_same_bytes() {
    let s = Setup::new();
    let (reference, units) = uninterrupted(&s, "gram");
    let out = s.out("term.sssf");
    let ckpt = PathBuf::from(format!("{out}.ckpt"));
    let mut args = s.args(&out, "gram");
    args.extend(["--json", "--threads", "1"]);
    // late in the fitting pass: both passes' sums are split between the
    // two processes
    let late = Moment::AfterCheckpoint(units - 4);
    let done = signal_at(&args, Path::new(&out), late, "-TERM");
    stopped_with_json(&done, &ckpt, "fit");
    // resumed with two threads instead of one: the same file
    let mut resume = s.args(&out, "gram");
    resume.extend(["--threads", "2", "--resume"]);
    ok(&run(&resume));
    assert!(std::fs::read(&out).unwrap() == reference);
}

#[test]
fn a_signal_during_krylov_products_stops_before_the_next_and_resumes() {
    let s = Setup::new();
    let (reference, _) = uninterrupted(&s, "krylov");
    let out = s.out("krylov-int.sssf");
    let ckpt = PathBuf::from(format!("{out}.ckpt"));
    let mut args = s.args(&out, "krylov");
    args.push("--json");
    let done = signal_at(
        &args,
        Path::new(&out),
        Moment::BeforeKrylovProduct(2),
        "-INT",
    );
    // stopped in the factorization, not at the fitting pass's first unit
    stopped_with_json(&done, &ckpt, "krylov");
    assert!(!Path::new(&out).exists());
    let mut resume = s.args(&out, "krylov");
    resume.push("--resume");
    ok(&run(&resume));
    assert!(std::fs::read(&out).unwrap() == reference);
}

#[test]
fn a_second_signal_exits_at_once_keeping_the_last_checkpoint() {
    let s = Setup::new();
    let out = s.out("twice.sssf");
    let ckpt = PathBuf::from(format!("{out}.ckpt"));
    let args = s.args(&out, "gram");
    // held in the middle of the third checkpoint write: the first signal
    // asks for a stop, the second ends the process at once
    let (mut child, _mark) = hold(&args, Path::new(&out), Moment::InCheckpointWrite(3));
    send(&mut child, "-INT");
    send(&mut child, "-INT");
    let done = finish(child, "a run signalled twice");
    assert_eq!(
        done.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&done.stderr)
    );
    // the checkpoint is the last complete one (the interrupted write left
    // its temporary file, never a torn checkpoint) and resumes
    assert_eq!(sequence(&ckpt), Some(2));
    assert!(temp_of(&ckpt).is_some() && !Path::new(&out).exists());
    let mut resume = args.clone();
    resume.push("--resume");
    ok(&run(&resume));
    assert!(temp_of(&ckpt).is_none(), "the resume removed the leftover");
}

#[test]
fn sigkill_of_a_baseline_fit_resumes_to_identical_bytes() {
    let s = Setup::new();
    for method in ["peers", "nmf"] {
        let out = s.out(&format!("{method}.sssf"));
        let reference = s.out(&format!("{method}-ref.sssf"));
        let base = |o: &'_ str| -> Vec<String> {
            [
                "compress",
                &s.input,
                "-o",
                o,
                "--method",
                method,
                "-T",
                "3",
                "--nmf-iterations",
                "12",
                // every iteration runs (from the sketch, rank 3 converges
                // in a few): checkpoints enough to kill at the fourth
                "--nmf-tolerance",
                "1e-9",
            ]
            .iter()
            .map(|x| x.to_string())
            .chain(["--checkpoint-every", "0", "-q", "--mem-budget", "16M"].map(String::from))
            .collect()
        };
        let r: Vec<String> = base(&reference);
        ok(&run(&r.iter().map(String::as_str).collect::<Vec<_>>()));
        let a: Vec<String> = base(&out);
        let args: Vec<&str> = a.iter().map(String::as_str).collect();
        kill_at(&args, Path::new(&out), Moment::AfterCheckpoint(4));
        let mut resume = args.clone();
        resume.push("--resume");
        ok(&run(&resume));
        assert!(
            std::fs::read(&out).unwrap() == std::fs::read(&reference).unwrap(),
            "{method}: the resumed fit's file differs"
        );
    }
}

#[test]
fn a_live_run_s_checkpoint_is_neither_resumed_nor_discarded_by_another() {
    let s = Setup::new();
    let out = s.out("live.sssf");
    let ckpt = PathBuf::from(format!("{out}.ckpt"));
    let args = s.args(&out, "gram");
    let (child, mark) = hold(&args, Path::new(&out), Moment::AfterCheckpoint(3));
    let before = std::fs::read(&ckpt).unwrap();
    // a second run of the same output, resuming, forcing or neither: each
    // is told a live run is writing the checkpoint, which stays as it was
    for extra in [&[][..], &["--resume"], &["--force"]] {
        let mut again = args.clone();
        again.extend_from_slice(extra);
        let said = run(&again);
        assert_eq!(said.status.code(), Some(1), "{extra:?}");
        let err = String::from_utf8_lossy(&said.stderr);
        assert!(
            err.contains("a running compression of this output"),
            "{extra:?}: {err}"
        );
        assert!(std::fs::read(&ckpt).unwrap() == before, "{extra:?}");
        assert!(!Path::new(&out).exists());
    }
    // the live run goes on to its output
    std::fs::remove_file(&mark).unwrap();
    let done = common::cli::finish(child, "the held run");
    assert!(
        done.status.success(),
        "{}",
        String::from_utf8_lossy(&done.stderr)
    );
    assert!(Path::new(&out).exists() && !ckpt.exists());
}

#[test]
fn a_resume_refuses_an_input_edited_in_place_with_its_time_put_back() {
    let s = Setup::new();
    let out = s.out("edited.sssf");
    let args = s.args(&out, "gram");
    kill_at(&args, Path::new(&out), Moment::AfterCheckpoint(5));
    // a value of row 3 changed (between the fingerprint's first two
    // sampled pieces, at the data's start and 176 KB on), the file's time
    // put back
    let input = Path::new(&s.input);
    let when = std::fs::metadata(input).unwrap().modified().unwrap();
    let mut bytes = std::fs::read(input).unwrap();
    let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let at = 10 + header_len + 8192;
    let v = f32::from_le_bytes(bytes[at..at + 4].try_into().unwrap());
    bytes[at..at + 4].copy_from_slice(&(v + 1.0).to_le_bytes());
    let file = std::fs::OpenOptions::new().write(true).open(input).unwrap();
    std::io::Write::write_all(&mut &file, &bytes).unwrap();
    file.set_modified(when).unwrap();
    drop(file);
    let mut resume = args.clone();
    resume.push("--resume");
    let refused = run(&resume);
    assert_eq!(refused.status.code(), Some(1));
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        err.contains("input content") && err.contains("was changed"),
        "{err}"
    );
    assert!(!Path::new(&out).exists());
    // put back, the same checkpoint resumes
    bytes[at..at + 4].copy_from_slice(&v.to_le_bytes());
    std::fs::write(input, &bytes).unwrap();
    let file = std::fs::File::options().write(true).open(input).unwrap();
    file.set_modified(when).unwrap();
    drop(file);
    ok(&run(&resume));
    assert!(Path::new(&out).exists());
}
