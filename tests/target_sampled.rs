//! An RMSE target's nmf ranks judged on a sample of rows (the sweep's
//! drawn rows) before one is fitted to every row: on data large enough to
//! sample, the search fits only the rank it chooses to every row, that
//! file meets the target (measured here from its decoded rows), the ranks
//! below it miss the target when fitted to every row as `compress` fits
//! them, and the file is the same for any thread count and after a stop at
//! each of the search's steps.

mod common;

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use sssfactor::Error;
use sssfactor::checkpoint::Checkpointer;
use sssfactor::checkpoint::journal::Journal;
use sssfactor::dataset::RowSource;
use sssfactor::model::{AnyModel, Method, NmfModel, Representation};
use sssfactor::pipeline::CompressOptions;
use sssfactor::pipeline::nmf_fit::{self, Baseline, NmfOptions};
use sssfactor::pipeline::target::{self, Target, TargetOptions};
use sssfactor::synth::{Pattern, Synthetic};

/// 33 856 rows: four per row of the sample (its 8 192 rows at most).
fn dataset() -> Synthetic {
    Synthetic::new((184, 184), (5, 5), 3, Pattern::Veins(3.0))
}

fn nmf_options(rank: usize) -> NmfOptions {
    NmfOptions {
        method: Baseline::Nmf,
        rank,
        quantize: Some(0.02),
        ..Default::default()
    }
}

fn options(rmse: f64) -> TargetOptions {
    let compress = CompressOptions {
        quantize: Some(0.02),
        ..Default::default()
    };
    TargetOptions::new(
        Target::Rmse(rmse),
        Some(Method::Nmf),
        (Some(8), None),
        compress,
        nmf_options(1),
    )
}

/// The RMSE of `model`'s decoded rows against the data's.
fn decoded_rmse(data: &Synthetic, model: &NmfModel) -> f64 {
    let shape = data.shape();
    let (n, row_len) = (shape.rows(), shape.row_len());
    let all = common::read_all(data);
    let mut decoded = vec![0.0f32; n * row_len];
    let mut acc = vec![0.0f64; shape.offsets()];
    for (r, out) in decoded.chunks_exact_mut(row_len).enumerate() {
        model.reconstruct_row(r, &mut acc, out);
    }
    common::rmse(&all, &decoded)
}

fn bytes(found: &target::Found) -> Vec<u8> {
    common::file_bytes(&found.model)
}

/// A journaled search stopped after `steps` of its steps (0: never),
/// resumed from `ckpt_path` where that exists.
fn attempt(dir: &Path, rmse: f64, steps: u64) -> sssfactor::Result<target::Found> {
    let ckpt_path = dir.join("search.ckpt");
    let stop = Arc::new(AtomicBool::new(false));
    let identity = serde_json::json!({"test": "target_sampled", "rmse": rmse});
    let mut ckpt = Checkpointer::new(ckpt_path.clone(), identity, Duration::from_secs(3600), stop);
    if steps > 0 {
        ckpt = ckpt.stop_after(steps);
    }
    let resume = ckpt_path.exists().then(|| ckpt.load().unwrap());
    let journal = Journal::new(ckpt, resume).unwrap();
    let found =
        target::search_journaled(&dataset(), &options(rmse), dir, &common::hidden(), &journal);
    if found.is_ok() {
        journal.remove().unwrap();
    }
    found
}

#[test]
fn only_the_rank_a_sample_puts_near_the_target_is_fitted_to_every_row() {
    let data = dataset();
    let quiet = common::hidden();
    // ranks 2 and 4 fitted to every row as `compress --method nmf` fits
    // them, and a target between their files' errors
    let whole = |k: usize| nmf_fit::fit(&data, &nmf_options(k), &quiet).unwrap().0;
    let (two, four) = (whole(2), whole(4));
    let (r2, r4) = (decoded_rmse(&data, &two), decoded_rmse(&data, &four));
    assert!(
        r4 < r2 * 0.9,
        "ranks 2 and 4 too close to judge: {r2:e}, {r4:e}"
    );
    let rmse = (r2 * r4).sqrt();

    let dir = tempfile::tempdir().unwrap();
    let found = target::search(&data, &options(rmse), dir.path(), &quiet).unwrap();
    let AnyModel::Nmf(model) = &found.model else {
        panic!("an nmf search chose {:?}", found.model.header().method);
    };
    assert_eq!(model.header.terms, 4, "rank chosen at RMSE {rmse:e}");
    let measured = decoded_rmse(&data, model);
    assert!(
        measured <= rmse,
        "the file misses its target: {measured:e} > {rmse:e}"
    );
    assert!(
        (measured - model.header.fit.rmse).abs() <= 1e-6 * measured,
        "the header's RMSE {:e} is not its decoded rows' {measured:e}",
        model.header.fit.rmse
    );
    // within 1% of the whole-data fit of the same rank
    assert!(
        measured <= r4 * 1.01,
        "{measured:e} against compress's {r4:e}"
    );
    // the ranks below were judged on the sample alone, and rank 4 was the
    // only one fitted to every row
    let stats = &found.stats;
    let sampled: Vec<usize> = stats.ranks_sampled.iter().map(|s| s.rank).collect();
    assert!(sampled.contains(&4), "ranks sampled: {sampled:?}");
    assert!(
        stats
            .ranks_sampled
            .iter()
            .all(|s| s.rows == data.shape().rows() / 4)
    );
    let tried: Vec<usize> = stats.ranks_tried.iter().map(|t| t.rank).collect();
    assert_eq!(tried, vec![4], "ranks fitted to every row");
    // the sample's estimate of rank 4's error is within 3% of its file's
    let estimate = stats.ranks_sampled.iter().find(|s| s.rank == 4).unwrap();
    let guess = estimate.rmse_estimate.expect("rank 4 fitted to the sample");
    assert!(
        (guess / measured - 1.0).abs() < 0.03,
        "sample {guess:e}, file {measured:e}"
    );
    // rank 2's sample said it misses, by its floor or its sample file (so
    // it was not fitted to every row, as `tried` says)
    let two = stats.ranks_sampled.iter().find(|s| s.rank == 2).unwrap();
    let said = two.rmse_estimate.or(two.rmse_floor).unwrap();
    assert!(
        said > rmse * 1.03,
        "rank 2's sample {said:e} at target {rmse:e}"
    );
    // the floor under each rank is under its sample file's RMSE
    for s in &stats.ranks_sampled {
        if let (Some(f), Some(e)) = (s.rmse_floor, s.rmse_estimate) {
            assert!(
                f <= e * (1.0 + 1e-9),
                "K = {}: floor {f:e}, file {e:e}",
                s.rank
            );
        }
    }

    // the same bytes for any thread count and budget (the sample's rows
    // are the shape's), and a budget too small for the sample refused
    let reference = bytes(&found);
    for threads in [1, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let again = pool.install(|| target::search(&data, &options(rmse), dir.path(), &quiet));
        assert_eq!(bytes(&again.unwrap()), reference, "{threads} threads");
    }
    let within = |budget: u64| {
        let mut opts = options(rmse);
        opts.compress.mem_budget = budget;
        opts.nmf.mem_budget = budget;
        target::search(&data, &opts, dir.path(), &quiet)
    };
    assert_eq!(
        bytes(&within(64 << 20).unwrap()),
        reference,
        "a 64 MiB budget"
    );
    match within(4 << 20) {
        Err(Error::Budget { needed, what, .. }) => {
            assert!(
                needed > 4 << 20 && what.contains("sample"),
                "{what}: {needed}"
            )
        }
        other => panic!(
            "a 4 MiB budget: {:?}",
            other.map(|f| f.model.header().method)
        ),
    }
    // and after a stop at each of its steps
    for n in 1.. {
        let _ = std::fs::remove_file(dir.path().join("search.ckpt"));
        match attempt(dir.path(), rmse, n) {
            Ok(found) => {
                assert_eq!(bytes(&found), reference, "a journal that never stopped");
                assert!(n > 1, "the search made no step");
                break;
            }
            Err(Error::Interrupted { .. }) => {
                let resumed = attempt(dir.path(), rmse, 0).unwrap();
                assert_eq!(bytes(&resumed), reference, "stopped after step {n}");
            }
            Err(e) => panic!("step {n}: {e}"),
        }
    }
}

/// A PSNR target beside a tucker file (whose header gives the data's peak,
/// so the target's RMSE) judges nmf's ranks on the sample too: the ranks
/// fitted to every row are only those the sample put near the target, and
/// the chosen file, whichever method, meets the PSNR measured here from
/// its decoded rows against the data's own peak.
#[test]
fn a_psnr_target_beside_tucker_judges_nmf_ranks_on_the_sample() {
    let data = dataset();
    let quiet = common::hidden();
    let all = common::read_all(&data);
    let peak = all.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v as f64));
    let psnr = |rmse: f64| 20.0 * (peak / rmse).log10();
    let whole = |k: usize| nmf_fit::fit(&data, &nmf_options(k), &quiet).unwrap().0;
    let (r2, r4) = (
        decoded_rmse(&data, &whole(2)),
        decoded_rmse(&data, &whole(4)),
    );
    let db = (psnr(r2) + psnr(r4)) / 2.0;
    let compress = CompressOptions {
        quantize: Some(0.02),
        ..Default::default()
    };
    let opts = TargetOptions::new(
        Target::Psnr(db),
        None,
        (Some(8), None),
        compress,
        nmf_options(1),
    );
    let dir = tempfile::tempdir().unwrap();
    let found = target::search(&data, &opts, dir.path(), &quiet).unwrap();
    let stats = &found.stats;
    assert!(
        !stats.ranks_sampled.is_empty(),
        "no rank judged on the sample at PSNR {db}"
    );
    // (between ranks 2 and 4 on every row, some rank comes near enough
    // on the sample to be fitted to every row: the loop below checks it)
    assert!(
        !stats.ranks_tried.is_empty(),
        "no rank fitted to every row at PSNR {db}: {:?}",
        stats.ranks_sampled
    );
    for tried in &stats.ranks_tried {
        let s = stats
            .ranks_sampled
            .iter()
            .find(|s| s.rank == tried.rank)
            .unwrap_or_else(|| panic!("rank {} fitted unjudged", tried.rank));
        let e = s
            .rmse_estimate
            .expect("a rank fitted to every row was fitted to the sample");
        assert!(
            psnr(e) >= db - 20.0 * 1.03f64.log10() - 1e-9,
            "rank {} fitted at a sample PSNR of {}",
            tried.rank,
            psnr(e)
        );
    }
    let shape = data.shape();
    let mut decoded = vec![0.0f32; shape.rows() * shape.row_len()];
    let mut scratch = found.model.scratch();
    for (r, out) in decoded.chunks_exact_mut(shape.row_len()).enumerate() {
        found.model.reconstruct_row(r, &mut scratch, out);
    }
    let measured = psnr(common::rmse(&all, &decoded));
    assert!(measured >= db, "the file's PSNR {measured} misses {db}");
}
