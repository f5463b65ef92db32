//! Interrupted compressions resume to the bytes of an uninterrupted run:
//! every solver, interrupted at many units of work, once or repeatedly, and
//! a checkpoint of another run, or a damaged one, is refused.

mod common;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use sssfactor::Error;
use sssfactor::checkpoint::Checkpointer;
use sssfactor::dataset::RowSource;
use sssfactor::pipeline::{self, CompressOptions};
use sssfactor::solve::BlockOptions;
use sssfactor::solve::{Solver, gram, krylov};
use sssfactor::synth::{Pattern, Synthetic};

/// 40 x 40 lights, 15 x 15 window, RGB: with this budget, 9 blocks a pass.
fn dataset() -> Synthetic {
    Synthetic::new((40, 40), (15, 15), 3, Pattern::Veins(3.0))
}

fn options(solver: Solver) -> CompressOptions {
    let mut opts = CompressOptions {
        terms: 6,
        degree: 3,
        solver,
        // krylov keeps the aligned means and its basis: the same room for
        // blocks as gram's (so as many units) on top of them
        mem_budget: if solver == Solver::Krylov {
            (16 << 20) - gram::resident_bytes(15 * 15)
                + krylov::resident_bytes(40 * 40, 15 * 15, 6, &BlockOptions::default())
        } else {
            16 << 20
        },
        ..Default::default()
    };
    // keep the rank1 run short: a few dozen passes
    opts.rank1.max_iterations = 12;
    opts.rank1.tolerance = 1e-4;
    opts
}

fn checkpointer(path: &Path, src: &dyn RowSource, opts: &CompressOptions) -> Checkpointer {
    Checkpointer::new(
        path.to_path_buf(),
        pipeline::identity(src, opts).to_json(),
        Duration::ZERO,
        Arc::new(AtomicBool::new(false)),
    )
}

fn model_bytes(model: &sssfactor::model::Model, dir: &Path, name: &str) -> Vec<u8> {
    let path = dir.join(name);
    model.save(&path, true).unwrap();
    std::fs::read(path).unwrap()
}

/// Runs to completion, stopping after every `stops[i]` units of each
/// successive process-like attempt; returns the file bytes and how many
/// times the run was interrupted.
fn run_with_stops(opts: &CompressOptions, stops: &[u64], dir: &Path) -> (Vec<u8>, usize) {
    let src = dataset();
    let (opts, solver) = (opts.clone(), opts.solver);
    let ckpt_path: PathBuf = dir.join("run.ckpt");
    let _ = std::fs::remove_file(&ckpt_path);
    let mut interruptions = 0;
    let mut attempt = 0;
    loop {
        let mut ckpt = checkpointer(&ckpt_path, &src, &opts);
        if let Some(&n) = stops.get(attempt) {
            ckpt = ckpt.stop_after(n);
        }
        let resume = ckpt_path.exists().then(|| ckpt.load().unwrap());
        attempt += 1;
        match pipeline::compress_resumable(&src, &opts, &common::hidden(), &ckpt, resume) {
            Ok((model, _)) => {
                ckpt.remove().unwrap();
                assert!(!ckpt_path.exists());
                return (model_bytes(&model, dir, "resumed.sssf"), interruptions);
            }
            Err(Error::Interrupted { checkpoint }) => {
                assert_eq!(checkpoint.as_deref(), Some(ckpt_path.as_path()));
                assert!(ckpt_path.exists(), "an interruption leaves a checkpoint");
                interruptions += 1;
            }
            Err(e) => panic!("{solver:?}: {e}"),
        }
    }
}

/// The uninterrupted file, and the number of units the run has.
fn uninterrupted(opts: &CompressOptions, dir: &Path) -> (Vec<u8>, u64) {
    let src = dataset();
    let (opts, solver) = (opts.clone(), opts.solver);
    let ckpt = checkpointer(&dir.join("plain.ckpt"), &src, &opts);
    let (model, _) =
        pipeline::compress_resumable(&src, &opts, &common::hidden(), &ckpt, None).unwrap();
    let (plain, _) = pipeline::compress(&src, &opts, &common::hidden()).unwrap();
    let bytes = model_bytes(&model, dir, "plain.sssf");
    assert_eq!(
        bytes,
        model_bytes(&plain, dir, "plain-no-ckpt.sssf"),
        "{solver:?}: writing checkpoints changes nothing"
    );
    (bytes, ckpt.units())
}

fn check_solver(solver: Solver) {
    check_options(&options(solver));
}

fn check_options(opts: &CompressOptions) {
    let solver = opts.solver;
    let dir = tempfile::tempdir().unwrap();
    let (reference, units) = uninterrupted(opts, dir.path());
    assert!(units >= 15, "{solver:?}: only {units} units");
    // one interruption at each of 12 points spread over the run, first and
    // last unit included
    for i in 0..12u64 {
        let at = 1 + i * (units - 1) / 11;
        let (bytes, interrupted) = run_with_stops(opts, &[at], dir.path());
        assert_eq!(interrupted, 1, "{solver:?}: stop at unit {at}");
        assert!(
            bytes == reference,
            "{solver:?}: resumed at unit {at} differs"
        );
    }
    // interrupted again and again, every few units
    let step = (units / 9).max(1);
    let stops = vec![step; (units / step) as usize];
    let (bytes, interrupted) = run_with_stops(opts, &stops, dir.path());
    assert!(interrupted >= 8, "{solver:?}: {interrupted} interruptions");
    assert!(
        bytes == reference,
        "{solver:?}: repeatedly resumed run differs"
    );
}

#[test]
fn a_quantized_run_with_exit_terms_resumes_to_identical_bytes() {
    // the exit terms' stage follows the last checkpoint of the fitting
    // pass: a resume from any unit refits them to the same bits
    check_options(&CompressOptions {
        quantize: Some(sssfactor::quant::DEFAULT_BUDGET),
        exit_terms: 4,
        ..options(Solver::Krylov)
    });
}

#[test]
fn a_run_with_a_correction_layer_resumes_to_identical_bytes() {
    // the layer's pass (and the small model's run beside it) follows the
    // last checkpoint: a resume from any unit builds the same layer (its
    // blocks of 760 rows need a larger budget than the other runs here,
    // so a pass is fewer units)
    let opts = CompressOptions {
        quantize: Some(sssfactor::quant::DEFAULT_BUDGET),
        exit_terms: 2,
        max_abs_error: Some(1e-4),
        shrink_model: true,
        mem_budget: 64 << 20,
        ..options(Solver::Krylov)
    };
    let dir = tempfile::tempdir().unwrap();
    let (reference, units) = uninterrupted(&opts, dir.path());
    assert!(units >= 3, "only {units} units");
    for at in 1..=units {
        let (bytes, interrupted) = run_with_stops(&opts, &[at], dir.path());
        assert_eq!(interrupted, 1, "stop at unit {at}");
        assert!(bytes == reference, "resumed at unit {at} differs");
    }
}

#[test]
fn gram_resumes_to_identical_bytes() {
    check_solver(Solver::Gram);
}

#[test]
fn rank1_resumes_to_identical_bytes() {
    check_solver(Solver::Rank1);
}

#[test]
fn subspace_resumes_to_identical_bytes() {
    check_solver(Solver::Subspace);
}

/// krylov's factorization is one unit (its checkpoint restarts it), so
/// every interruption inside it starts it again, and still the bits match.
#[test]
fn krylov_resumes_to_identical_bytes() {
    check_solver(Solver::Krylov);
}

#[test]
fn a_resume_may_change_the_budget() {
    let dir = tempfile::tempdir().unwrap();
    let (reference, _) = uninterrupted(&options(Solver::Gram), dir.path());
    let src = dataset();
    let opts = options(Solver::Gram);
    let path = dir.path().join("budget.ckpt");
    let ckpt = checkpointer(&path, &src, &opts).stop_after(5);
    let err = pipeline::compress_resumable(&src, &opts, &common::hidden(), &ckpt, None);
    assert!(matches!(err, Err(Error::Interrupted { .. })));
    // the interrupted run's checkpointer holds its file's lock while it lives
    drop(ckpt);
    let bigger = CompressOptions {
        mem_budget: 64 << 20,
        ..opts.clone()
    };
    let ckpt = checkpointer(&path, &src, &bigger);
    let resume = ckpt.load().unwrap();
    let (model, _) =
        pipeline::compress_resumable(&src, &bigger, &common::hidden(), &ckpt, Some(resume))
            .unwrap();
    assert!(model_bytes(&model, dir.path(), "b.sssf") == reference);
}

fn interrupted_checkpoint(dir: &Path) -> PathBuf {
    let src = dataset();
    let opts = options(Solver::Rank1);
    let path = dir.join("x.ckpt");
    let ckpt = checkpointer(&path, &src, &opts).stop_after(30);
    let r = pipeline::compress_resumable(&src, &opts, &common::hidden(), &ckpt, None);
    assert!(matches!(r, Err(Error::Interrupted { .. })));
    path
}

#[test]
fn a_different_run_is_refused_naming_what_changed() {
    let dir = tempfile::tempdir().unwrap();
    let path = interrupted_checkpoint(dir.path());
    let src = dataset();
    let changed = CompressOptions {
        terms: 5,
        ..options(Solver::Rank1)
    };
    let msg = match checkpointer(&path, &src, &changed).load() {
        Err(e @ Error::CheckpointMismatch { .. }) => e.to_string(),
        other => panic!("expected a mismatch, got {:?}", other.err()),
    };
    assert!(msg.contains("T: was 6, now 5"), "{msg}");
    // another input: the fingerprint differs
    let other = Synthetic::new((40, 40), (15, 15), 3, Pattern::Veins(4.0));
    let opts = options(Solver::Rank1);
    let msg = checkpointer(&path, &other, &opts)
        .load()
        .err()
        .unwrap()
        .to_string();
    assert!(msg.contains("input"), "{msg}");
}

#[test]
fn a_damaged_checkpoint_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = interrupted_checkpoint(dir.path());
    let src = dataset();
    let opts = options(Solver::Rank1);
    let good = std::fs::read(&path).unwrap();
    for at in [10, good.len() / 2, good.len() - 3] {
        let mut bad = good.clone();
        bad[at] ^= 0x40;
        std::fs::write(&path, &bad).unwrap();
        let err = checkpointer(&path, &src, &opts).load().err().unwrap();
        assert!(err.to_string().contains("x.ckpt"), "{err}");
    }
    std::fs::write(&path, &good[..good.len() - 100]).unwrap();
    let err = checkpointer(&path, &src, &opts).load().err().unwrap();
    assert!(err.to_string().contains("truncated"), "{err}");
}

#[test]
fn forged_checkpoints_with_valid_checksums_are_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = interrupted_checkpoint(dir.path());
    let src = dataset();
    let opts = options(Solver::Rank1);
    let good = common::forge::Container::parse(&std::fs::read(&path).unwrap());
    assert!(good.header["meta"]["iteration"].is_u64(), "{}", good.header);
    let resumed = |edit: &dyn Fn(&mut common::forge::Container)| -> String {
        let mut c = common::forge::Container::parse(&std::fs::read(&path).unwrap());
        edit(&mut c);
        let forged = dir.path().join("forged.ckpt");
        std::fs::write(&forged, c.build(true)).unwrap();
        let ckpt = checkpointer(&forged, &src, &opts);
        let err = match ckpt.load() {
            Err(e) => e,
            Ok(resume) => {
                match pipeline::compress_resumable(
                    &src,
                    &opts,
                    &common::hidden(),
                    &ckpt,
                    Some(resume),
                ) {
                    Err(e) => e,
                    Ok(_) => panic!("a forged checkpoint was resumed"),
                }
            }
        };
        let msg = err.to_string();
        assert!(msg.contains("forged.ckpt"), "{msg}");
        msg
    };
    // the forge itself: an unedited rebuild resumes
    let c = common::forge::Container::parse(&std::fs::read(&path).unwrap());
    std::fs::write(dir.path().join("same.ckpt"), c.build(true)).unwrap();
    let ckpt = checkpointer(&dir.path().join("same.ckpt"), &src, &opts);
    let resume = ckpt.load().unwrap();
    pipeline::compress_resumable(&src, &opts, &common::hidden(), &ckpt, Some(resume)).unwrap();
    // compressed sections, which could claim any decoded size
    let c = common::forge::Container::parse(&std::fs::read(&path).unwrap());
    let zipped = dir.path().join("zipped.ckpt");
    std::fs::write(&zipped, c.build(false)).unwrap();
    let err = checkpointer(&zipped, &src, &opts)
        .load()
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("zipped.ckpt") && err.contains("compressed"),
        "{err}"
    );
    // counts no run reaches (u64::MAX would wrap the pass count)
    let msg = resumed(&|c| c.header["passes"] = u64::MAX.into());
    assert!(msg.contains("'passes'"), "{msg}");
    let msg = resumed(&|c| c.header["bytes_read"] = (1u64 << 60).into());
    assert!(msg.contains("'bytes_read'"), "{msg}");
    // an iteration past the cap
    let msg = resumed(&|c| c.header["meta"]["iteration"] = 1_000_000_000u64.into());
    assert!(msg.contains("iteration 1000000000"), "{msg}");
    // a NaN in the solver's state, named before any work
    let msg = resumed(&|c| {
        let h = c.section_mut("h");
        h[8..16].copy_from_slice(&f64::NAN.to_le_bytes());
    });
    assert!(
        msg.contains("section 'h'") && msg.contains("non-finite"),
        "{msg}"
    );
}

/// With exit terms the first round's share of the budget comes from the
/// basis chosen before the fit (from the solver's factors: a resumed run
/// chooses the same); an interruption anywhere, resumed under another
/// budget, writes the uninterrupted file's bytes. The exit terms here gain
/// far more than the old fixed guess (0.5) assumed, which took a second
/// round; the prediction makes it one.
#[test]
fn exit_term_rounds_resume_to_the_same_bytes_under_another_budget() {
    let dir = tempfile::tempdir().unwrap();
    let src = dataset();
    let opts = CompressOptions {
        // one term of degree 0: exit terms gain far more than the first
        // round guesses
        terms: 1,
        degree: 0,
        exit_terms: 8,
        quantize: Some(sssfactor::quant::DEFAULT_BUDGET),
        ..options(Solver::Gram)
    };
    let (reference, _) = pipeline::compress(&src, &opts, &common::hidden()).unwrap();
    let q = reference.header.quantization.clone().unwrap();
    assert_eq!(q.rounds, 1, "the predicted gain makes one round enough");
    assert!(q.added_mse_fraction <= q.budget);
    let reference = model_bytes(&reference, dir.path(), "ref.sssf");
    let other = CompressOptions {
        mem_budget: 64 << 20,
        ..opts.clone()
    };
    let mut stops = 0;
    for after in (1..).step_by(3) {
        let path = dir.path().join(format!("r{after}.ckpt"));
        let ckpt = checkpointer(&path, &src, &opts).stop_after(after);
        match pipeline::compress_resumable(&src, &opts, &common::hidden(), &ckpt, None) {
            Err(Error::Interrupted { .. }) => {}
            Ok(_) => break,
            Err(e) => panic!("stopped after {after} units: {e}"),
        }
        stops += 1;
        drop(ckpt);
        let ckpt = checkpointer(&path, &src, &other);
        let resume = ckpt.load().unwrap();
        let (model, _) =
            pipeline::compress_resumable(&src, &other, &common::hidden(), &ckpt, Some(resume))
                .unwrap();
        assert!(
            model_bytes(&model, dir.path(), "resumed.sssf") == reference,
            "stopped after {after} units"
        );
    }
    assert!(stops >= 4, "{stops} interruptions tried");
}
