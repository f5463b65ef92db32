//! An interrupted target search resumes to the model an uninterrupted one
//! returns, to the bit: stopped after each of its fits (the journal's
//! steps), and part way through its sweep and its fits (a stop requested
//! from the progress of its passes), once or again and again.

mod common;

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use sssfactor::Error;
use sssfactor::checkpoint::Checkpointer;
use sssfactor::checkpoint::journal::Journal;
use sssfactor::model::Representation;
use sssfactor::pipeline::CompressOptions;
use sssfactor::pipeline::nmf_fit::{Baseline, NmfOptions};
use sssfactor::pipeline::target::{self, Target, TargetOptions};
use sssfactor::progress::Progress;
use sssfactor::synth::{Pattern, Synthetic};

fn dataset() -> Synthetic {
    Synthetic::new((24, 24), (9, 9), 3, Pattern::Veins(3.0))
}

/// A target below the paper's model's reach at T ≤ 6, P ≤ 3, so that the
/// search quantizes candidates, fits exit terms and nmf's ranks.
fn options() -> TargetOptions {
    let compress = CompressOptions {
        quantize: Some(0.02),
        ..Default::default()
    };
    let nmf = NmfOptions {
        method: Baseline::Nmf,
        ..Default::default()
    };
    TargetOptions::new(Target::Rmse(RMSE), None, (Some(6), Some(3)), compress, nmf)
}

// (at 1.6e-3 the forecast's search met it in one fit with exit terms: 1.2e-3
// takes 6, up from S = 4 and down from the forecast's counts)
const RMSE: f64 = 1.2e-3;

/// Asks for a stop once `at` rows have been reported done (0: never).
struct StopAt {
    at: u64,
    done: AtomicU64,
    stop: Arc<AtomicBool>,
}

impl Progress for StopAt {
    fn advance(&self, n: u64) {
        let done = self.done.fetch_add(n, Ordering::SeqCst) + n;
        if self.at > 0 && done >= self.at {
            self.stop.store(true, Ordering::SeqCst);
        }
    }
}

fn bytes(found: &target::Found) -> Vec<u8> {
    common::file_bytes(&found.model)
}

/// One attempt of a run: a stop after `steps` steps (0: none) or at `rows`
/// rows of progress (0: none), resumed from `ckpt_path` if it exists.
fn attempt(
    ckpt_path: &Path,
    spill: &Path,
    (steps, rows): (u64, u64),
) -> (sssfactor::Result<target::Found>, u64) {
    common::hidden();
    let stop = Arc::new(AtomicBool::new(false));
    let identity = serde_json::json!({"test": "target_resume", "rmse": RMSE});
    let mut ckpt = Checkpointer::new(
        ckpt_path.to_path_buf(),
        identity,
        Duration::from_secs(3600),
        stop.clone(),
    );
    if steps > 0 {
        ckpt = ckpt.stop_after(steps);
    }
    let resume = ckpt_path.exists().then(|| ckpt.load().unwrap());
    let journal = Journal::new(ckpt, resume).unwrap();
    let progress = StopAt {
        at: rows,
        done: AtomicU64::new(0),
        stop,
    };
    let found = target::search_journaled(&dataset(), &options(), spill, &progress, &journal);
    if found.is_ok() {
        journal.remove().unwrap();
    }
    (found, progress.done.load(Ordering::SeqCst))
}

/// Runs to the end, each attempt stopped as `stops` says (then none);
/// returns the model's bytes and the interruptions.
fn run_with_stops(dir: &Path, stops: &[(u64, u64)]) -> (Vec<u8>, usize) {
    let ckpt_path = dir.join("search.ckpt");
    let _ = std::fs::remove_file(&ckpt_path);
    let mut interruptions = 0;
    for i in 0.. {
        let stop = stops.get(i).copied().unwrap_or((0, 0));
        match attempt(&ckpt_path, dir, stop).0 {
            Ok(found) => {
                assert!(!ckpt_path.exists(), "a finished search removes its journal");
                return (bytes(&found), interruptions);
            }
            Err(Error::Interrupted { checkpoint }) => {
                assert_eq!(checkpoint.as_deref(), Some(ckpt_path.as_path()));
                assert!(ckpt_path.exists(), "an interruption leaves the journal");
                interruptions += 1;
            }
            Err(e) => panic!("attempt {i} stopped at {stop:?}: {e}"),
        }
    }
    unreachable!()
}

#[test]
fn an_interrupted_search_resumes_to_the_same_file() {
    let dir = tempfile::tempdir().unwrap();
    // the reference: no journal at all, then a journal never stopped
    let plain = target::search(&dataset(), &options(), dir.path(), &common::hidden()).unwrap();
    let reference = bytes(&plain);
    assert!(
        plain.model.header().fit.rmse <= RMSE,
        "the search's file misses its target"
    );
    let journaled = dir.path().join("count.ckpt");
    let (found, rows) = attempt(&journaled, dir.path(), (0, 0));
    assert_eq!(
        bytes(&found.unwrap()),
        reference,
        "a journal changes nothing"
    );
    // how many fits the search makes: each is a step
    let steps = {
        let stop = Arc::new(AtomicBool::new(false));
        let ckpt = Checkpointer::new(
            journaled.clone(),
            serde_json::Value::Null,
            Duration::ZERO,
            stop,
        );
        let journal = Journal::new(ckpt, None).unwrap();
        target::search_journaled(
            &dataset(),
            &options(),
            dir.path(),
            &common::hidden(),
            &journal,
        )
        .unwrap();
        let (steps, _) = journal.position().expect("the search fitted files");
        journal.remove().unwrap();
        steps as u64
    };
    assert!(
        steps >= 6 && plain.stats.exit_fits > 0 && !plain.stats.ranks_tried.is_empty(),
        "only {steps} fits ({} with exit terms, {} nmf ranks): the test covers too little",
        plain.stats.exit_fits,
        plain.stats.ranks_tried.len()
    );
    // stopped after each fit, once
    for n in 1..=steps {
        let (got, interrupted) = run_with_stops(dir.path(), &[(n, 0)]);
        assert_eq!(got, reference, "stopped after fit {n} of {steps}");
        assert_eq!(interrupted, 1);
    }
    // stopped part way through passes: in the sweep, in fits, in nmf's
    // iterations, at 9 points spread over the run's rows
    for i in 1..=9 {
        let at = rows * i / 10;
        let (got, interrupted) = run_with_stops(dir.path(), &[(0, at)]);
        assert_eq!(got, reference, "stopped at row {at} of {rows}");
        assert_eq!(interrupted, 1, "no stop at row {at} of {rows}");
    }
    // and again and again: after every second fit, each attempt
    let again: Vec<(u64, u64)> = (0..steps / 2).map(|_| (2, 0)).collect();
    let (got, interrupted) = run_with_stops(dir.path(), &again);
    assert_eq!(got, reference, "stopped every second fit");
    assert_eq!(interrupted, again.len());
}
