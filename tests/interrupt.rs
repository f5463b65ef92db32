//! Real processes, really killed: `compress` stopped by SIGKILL at many
//! moments (between units, in the middle of checkpoint writes, while the
//! output is written) and by SIGINT resumes to the bytes of an
//! uninterrupted run, and never leaves a partial output behind.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

use common::cli::{BIN, Deadline, run};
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
            "--mem-budget",
            if solver == "krylov" { "24M" } else { "16M" },
            "--checkpoint-every",
            "0",
            "-q",
        ]
    }
}

fn spawn(args: &[&str], stall_ms: Option<u64>) -> Child {
    let mut cmd = Command::new(BIN);
    cmd.args(args).stdout(Stdio::piped()).stderr(Stdio::piped());
    if let Some(ms) = stall_ms {
        cmd.env("SSSFACTOR_STALL_WRITE_MS", ms.to_string());
    }
    cmd.spawn().expect("the binary starts")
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

/// Where to kill a run.
#[derive(Clone, Copy, Debug)]
enum Moment {
    /// Once the checkpoint with this sequence number exists.
    AfterCheckpoint(u64),
    /// While a checkpoint write after this sequence number is in progress.
    InCheckpointWrite(u64),
    /// While the first checkpoint is being written (none exists yet).
    InFirstCheckpointWrite,
    /// While the output file is being written.
    InOutputWrite,
}

/// Kills a run at `moment`; returns false if the run ended first.
fn kill_at(args: &[&str], output: &Path, moment: Moment) -> bool {
    let ckpt = PathBuf::from(format!("{}.ckpt", output.display()));
    let stall = match moment {
        Moment::AfterCheckpoint(_) => None,
        _ => Some(50),
    };
    let mut child = spawn(args, stall);
    let deadline = Deadline::new("waiting for the moment to kill");
    loop {
        deadline.check(&mut child);
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        if output.exists() {
            // renamed into place: the run is complete and about to exit
            // (the caller compares its bytes)
            assert!(child.wait().unwrap().success());
            return false;
        }
        let due = match moment {
            Moment::AfterCheckpoint(n) => sequence(&ckpt).is_some_and(|s| s >= n),
            Moment::InCheckpointWrite(n) => {
                sequence(&ckpt).is_some_and(|s| s >= n) && temp_of(&ckpt).is_some()
            }
            Moment::InFirstCheckpointWrite => !ckpt.exists() && temp_of(&ckpt).is_some(),
            Moment::InOutputWrite => temp_of(output).is_some(),
        };
        if due {
            child.kill().unwrap();
            child.wait().unwrap();
            // an output here was renamed complete just before the kill
            return !output.exists();
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

fn uninterrupted(s: &Setup, solver: &str) -> (Vec<u8>, u64) {
    let out = s.out(&format!("reference-{solver}.sssf"));
    let mut args = s.args(&out, solver);
    args.extend(["--json", "--force"]);
    let summary: Value = serde_json::from_slice(&ok(&run(&args)).stdout).unwrap();
    let units = summary["checkpoints_written"].as_u64().unwrap();
    (std::fs::read(&out).unwrap(), units)
}

/// Kills a run at each moment, resumes it, and compares the result;
/// returns the moments the run finished before (printed, not hidden).
fn kill_and_resume(s: &Setup, solver: &str, moments: &[Moment]) -> Vec<Moment> {
    let (reference, _) = uninterrupted(s, solver);
    let mut missed = Vec::new();
    for (i, &moment) in moments.iter().enumerate() {
        let out = s.out(&format!("{solver}-{i}.sssf"));
        let args = s.args(&out, solver);
        if !kill_at(&args, Path::new(&out), moment) {
            eprintln!("{solver}: the run ended before {moment:?}: not killed there");
            missed.push(moment);
        }
        let mut resume = args.clone();
        resume.push("--resume");
        // (an output already there was completed just before the kill)
        let resumed = !Path::new(&out).exists();
        if resumed {
            ok(&run(&resume));
            let ckpt = PathBuf::from(format!("{out}.ckpt"));
            assert!(!ckpt.exists(), "the checkpoint is removed on success");
            assert!(temp_of(&ckpt).is_none() && temp_of(Path::new(&out)).is_none());
        }
        assert!(
            std::fs::read(&out).unwrap() == reference,
            "{solver}: killed at {moment:?}, the file differs (resumed: {resumed})"
        );
    }
    missed
}

#[test]
fn sigkill_at_many_moments_resumes_to_identical_bytes() {
    let s = Setup::new();
    let (_, units) = uninterrupted(&s, "gram");
    assert!(units >= 40, "only {units} units");
    let mut moments: Vec<Moment> = (0..8)
        .map(|i| Moment::AfterCheckpoint(1 + i * (units - 2) / 7))
        .collect();
    moments.extend([
        Moment::InFirstCheckpointWrite,
        Moment::InCheckpointWrite(0),
        Moment::InCheckpointWrite(units / 3),
        Moment::InCheckpointWrite(units * 2 / 3),
        Moment::InOutputWrite,
    ]);
    let missed = kill_and_resume(&s, "gram", &moments);
    assert!(
        missed.len() <= 2,
        "{} of {} kills missed: {missed:?}",
        missed.len(),
        moments.len()
    );
}

#[test]
fn sigkill_during_rank1_subspace_and_krylov_resumes_to_identical_bytes() {
    let s = Setup::new();
    for solver in ["rank1", "subspace", "krylov"] {
        let (_, units) = uninterrupted(&s, solver);
        let moments = [
            Moment::AfterCheckpoint(units / 4),
            Moment::InCheckpointWrite(units / 2),
            Moment::AfterCheckpoint(units * 3 / 4),
        ];
        let missed = kill_and_resume(&s, solver, &moments);
        assert!(missed.len() <= 1, "{solver}: kills missed at {missed:?}");
    }
}

#[test]
fn sigint_saves_a_checkpoint_and_prints_the_resume_command() {
    let s = Setup::new();
    let (reference, _) = uninterrupted(&s, "gram");
    let out = s.out("int.sssf");
    let ckpt = PathBuf::from(format!("{out}.ckpt"));
    let args = s.args(&out, "gram");
    let mut child = spawn(&args, None);
    signal_at(&mut child, &ckpt, 3, "-INT");
    let done = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&done.stderr);
    assert_eq!(done.status.code(), Some(75), "{stderr}");
    assert!(stderr.contains("progress saved in"), "{stderr}");
    assert!(
        stderr.contains("resume with:") && stderr.contains("--resume"),
        "{stderr}"
    );
    assert!(ckpt.exists() && !Path::new(&out).exists());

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
    let done = Command::new(BIN)
        .args(&loud)
        .env("SSSFACTOR_PROGRESS_EVERY", "0")
        .output()
        .unwrap();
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
    assert!(kill_at(&args, Path::new(&out), Moment::AfterCheckpoint(5)));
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
    assert!(kill_at(&args, Path::new(&out), Moment::AfterCheckpoint(5)));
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

/// Waits for checkpoint `n` of a running child, then sends it `signal`.
fn signal_at(child: &mut Child, ckpt: &Path, n: u64, signal: &str) {
    let deadline = Deadline::new("waiting for a checkpoint to signal at");
    while sequence(ckpt).is_none_or(|s| s < n) {
        deadline.check(child);
        assert!(child.try_wait().unwrap().is_none(), "the run ended first");
        std::thread::sleep(Duration::from_millis(2));
    }
    send(child, signal);
}

/// Sends `signal` (`-INT`, `-TERM`) to a running child.
fn send(child: &Child, signal: &str) {
    let sent = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
}

#[test]
fn sigterm_reports_json_and_resumes_with_other_threads_to_the_same_bytes() {
    let s = Setup::new();
    let (reference, _) = uninterrupted(&s, "gram");
    let out = s.out("term.sssf");
    let ckpt = PathBuf::from(format!("{out}.ckpt"));
    let mut args = s.args(&out, "gram");
    args.extend(["--json", "--threads", "1"]);
    let mut child = spawn(&args, None);
    signal_at(&mut child, &ckpt, 3, "-TERM");
    let done = child.wait_with_output().unwrap();
    assert_eq!(
        done.status.code(),
        Some(75),
        "{}",
        String::from_utf8_lossy(&done.stderr)
    );
    let json: Value = serde_json::from_slice(&done.stdout).expect("stdout is JSON");
    assert_eq!(json["interrupted"], true);
    assert_eq!(json["checkpoint"].as_str(), ckpt.to_str());
    // resumed with two threads instead of one: the same file
    let mut resume = s.args(&out, "gram");
    resume.extend(["--threads", "2", "--resume"]);
    ok(&run(&resume));
    assert!(std::fs::read(&out).unwrap() == reference);
}

#[test]
fn a_second_signal_exits_at_once_keeping_the_last_checkpoint() {
    let s = Setup::new();
    let out = s.out("twice.sssf");
    let ckpt = PathBuf::from(format!("{out}.ckpt"));
    let args = s.args(&out, "gram");
    // each checkpoint write stalls 300 ms: the second signal lands while
    // the first one's checkpoint is being written
    let mut child = spawn(&args, Some(300));
    signal_at(&mut child, &ckpt, 2, "-INT");
    std::thread::sleep(Duration::from_millis(100));
    send(&child, "-INT");
    let done = child.wait_with_output().unwrap();
    assert_eq!(
        done.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&done.stderr)
    );
    // the checkpoint is a complete one (the interrupted write left its
    // temporary file, never a torn checkpoint) and resumes
    assert!(sequence(&ckpt).is_some_and(|n| n >= 2));
    assert!(!Path::new(&out).exists());
    let mut resume = args.clone();
    resume.push("--resume");
    ok(&run(&resume));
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
        if !kill_at(&args, Path::new(&out), Moment::AfterCheckpoint(4)) {
            eprintln!("{method}: the fit ended before checkpoint 4: not killed");
        }
        if !Path::new(&out).exists() {
            let mut resume = args.clone();
            resume.push("--resume");
            ok(&run(&resume));
        }
        assert!(
            std::fs::read(&out).unwrap() == std::fs::read(&reference).unwrap(),
            "{method}: the resumed fit's file differs"
        );
    }
}
