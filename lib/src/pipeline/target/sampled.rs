//! A plain NMF rank judged on a sample of rows before it is fitted to
//! every row (issue 34). For an RMSE or PSNR target the ranks are judged
//! upwards on the rows the sweep draws (one of each stratum of consecutive
//! rows, [`RowSample::auto`]), held in memory: past the first rank, the
//! sample's floors (its spectrum, [`floors`]) skip the ranks more than
//! [`MARGIN`] over the target; the others are fitted to the sample until
//! one's sample file comes within [`MARGIN`] of it, and only that rank is
//! fitted to every row, from the sample's Gram matrices where it is 2 or
//! more ([`spectral_start`]: one sketch pass, no profile pass, no floors'
//! pass over the data). Where that file misses the target, the next rank
//! is judged the same way (its fit then makes the range finder's sketch:
//! the Gram matrices went into the first start). The sample's rows are
//! the shape's alone (the sweep's drawn rows, thinned to [`SAMPLE_BYTES`]),
//! so the file is the same for any budget.
//!
//! On the 720 MB benchmark at `--target-rmse 2.5e-4` this replaced the
//! whole-data fits of ranks 1 and 4 and the floors' Gram pass (12.6 s) by
//! the sample's read, floors and rank-4 fit (0.74 s) and one rank-4 fit
//! (4.1 s). A sample file's RMSE estimates the whole file's (the drawn
//! rows' errors, as the sweep's are, to about 1%), so a rank whose
//! estimate misses the target by more than the margin is taken to miss it.

use crate::checkpoint::Checkpointer;
use crate::checkpoint::journal::Journal;
use crate::dataset::{MemoryDataset, RowSource, Shape};
use crate::error::{Error, Result};
use crate::pipeline::nmf_fit::{self, NmfOptions, SpectralStart};
use crate::pipeline::sweep::RowSample;
use crate::progress::{Progress, Quiet};

use super::floors::{self, Floors};
use super::options::RankSampled;

/// How far over the target a sample file's RMSE may be and its rank still
/// be fitted to every row (its estimate's standard error is about 1%).
pub(super) const MARGIN: f64 = 0.03;

/// The most bytes a sample holds (8 192 rows of up to 3 072 values: the
/// 720 MB benchmark's 31 × 31 × 3 rows all).
const SAMPLE_BYTES: u64 = 96 << 20;

/// The fewest rows worth a sample (below it the estimate means too little,
/// and the whole-data fits are the search as before).
const MIN_ROWS: usize = 1024;

/// The rows drawn, held in memory, and what reading them cost.
pub(super) struct Sample {
    pub data: MemoryDataset,
    pub bytes_read: u64,
}

/// The sample of `data` a rank is judged on: the sweep's error sample's
/// rows, thinned to at most [`SAMPLE_BYTES`] (so the same rows for any
/// budget: a budget under twice that is refused, naming what is enough);
/// None where the data is small enough that the sweep measures every row,
/// or too few rows are left.
pub(super) fn sample(
    data: &dyn RowSource,
    mem_budget: u64,
    progress: &dyn Progress,
) -> Result<Option<Sample>> {
    let shape = data.shape();
    let row_len = shape.row_len();
    let Some(picked) = rows_of(&shape) else {
        return Ok(None);
    };
    within(&shape, mem_budget)?;
    progress.stage(&format!("nmf: reading {} sample rows", picked.len()));
    let mut values = vec![0.0f32; picked.len() * row_len];
    for (&r, out) in picked.iter().zip(values.chunks_exact_mut(row_len)) {
        data.read_rows(r, out)?;
    }
    let shape = Shape::new(
        1,
        picked.len(),
        shape.kh as usize,
        shape.kw as usize,
        shape.channels(),
    );
    let bytes_read = (values.len() * 4) as u64;
    Ok(Some(Sample {
        data: MemoryDataset::new(shape, values)?,
        bytes_read,
    }))
}

/// The rows a sample of data of `shape` holds (module docs); None where it
/// takes none.
fn rows_of(shape: &Shape) -> Option<Vec<usize>> {
    let (rows, row_len) = (shape.rows(), shape.row_len());
    let drawn = RowSample::auto(rows);
    if drawn.is_all() {
        return None;
    }
    let picked: Vec<usize> = (0..rows).filter(|&r| drawn.weight(r) > 0).collect();
    let fits = (SAMPLE_BYTES / (row_len as u64 * 4).max(1)) as usize;
    let every = picked.len().div_ceil(fits.max(1)).max(1);
    let picked: Vec<usize> = picked.into_iter().step_by(every).collect();
    (picked.len() >= MIN_ROWS).then_some(picked)
}

/// Whether `mem_budget` holds the sample of data of `shape` and its fits
/// (twice the sample), else the budget error naming what does: a search
/// that may judge nmf's ranks on a sample asks before it does any work.
pub(super) fn within(shape: &Shape, mem_budget: u64) -> Result<()> {
    let Some(rows) = rows_of(shape).map(|r| r.len()) else {
        return Ok(());
    };
    let needed = 2 * (rows * shape.row_len() * 4) as u64;
    if mem_budget < needed {
        return Err(Error::Budget {
            budget: mem_budget,
            needed,
            what: format!("a sample of {rows} rows that nmf's ranks are judged on, and its fits"),
        });
    }
    Ok(())
}

/// One rank's fit to the sample: its file's RMSE there.
pub(super) struct Estimate {
    pub rmse: f64,
}

/// Rank `opts.rank` fitted to `sample` as the file would be (quantized
/// alike), within what of `opts.mem_budget` the sample leaves.
pub(super) fn estimate(
    sample: &Sample,
    opts: &NmfOptions,
    progress: &dyn Progress,
) -> Result<Estimate> {
    progress.stage(&format!(
        "{} rank {} on {} sample rows",
        opts.method.name(),
        opts.rank,
        sample.data.shape().rows()
    ));
    let opts = NmfOptions {
        mem_budget: opts.mem_budget.saturating_sub(sample.bytes_read),
        ..opts.clone()
    };
    let (model, _) = nmf_fit::fit(&sample.data, &opts, &Quiet)?;
    Ok(Estimate {
        rmse: model.header.fit.rmse,
    })
}

/// Whether an RMSE (a sample file's, or a floor under one) is near enough
/// the RMSE a target allows for its rank to be fitted further: within
/// [`MARGIN`] of it.
pub(super) fn near(rmse: f64, allowed: f64) -> bool {
    rmse <= allowed * (1.0 + MARGIN)
}

/// The sample's floors under each of `ranks` ([`floors`]: the sample's
/// spectrum, so estimates of the data's, not bounds on it), with its Gram
/// matrices kept for a [`spectral_start`].
pub(super) fn sample_floors(
    sample: &Sample,
    ranks: &[usize],
    mem_budget: u64,
    stop: &Checkpointer,
) -> Result<Floors> {
    let budget = mem_budget.saturating_sub(sample.bytes_read);
    floors::floors(&sample.data, ranks, true, budget, &Quiet, stop)
}

/// A rank-`rank` fit's [`SpectralStart`] for data of `rows` rows from the
/// sample's Gram matrices (`found`'s, taken): the sample's leading right
/// singular vectors, its singular values and column sums scaled to the
/// data's rows. The sketch M' V V^T it makes is a projection of the data
/// whatever V's accuracy; only Q's scale is approximate.
pub(super) fn spectral_start(
    found: &mut Floors,
    sample: &Sample,
    rows: usize,
    rank: usize,
) -> Result<Option<SpectralStart>> {
    let shape = sample.data.shape();
    let columns = nmf_fit::sketch_columns(rows, shape.offsets(), rank);
    let Some(mut start) = found.start(columns)? else {
        return Ok(None);
    };
    let scale = rows as f64 / shape.rows().max(1) as f64;
    start
        .sigmas
        .iter_mut()
        .flatten()
        .for_each(|s| *s *= scale.sqrt());
    start.sums.iter_mut().for_each(|s| *s *= scale);
    Ok(Some(start))
}

/// What [`search`] judges: the ranks (increasing), the RMSE the target
/// allows ([`allowed`]), each rank's fit options, and the memory budget.
pub(super) struct Judge<'a> {
    pub ranks: &'a [usize],
    pub allowed: f64,
    pub options: &'a dyn Fn(usize) -> NmfOptions,
    pub mem_budget: u64,
}

/// What a sampled search did: the ranks fitted to the sample, with their
/// estimates, and the bytes its reads of the sample took.
pub(super) struct Judged {
    pub sampled: Vec<RankSampled>,
    pub bytes_read: u64,
}

/// The ranks of `judge` judged on a sample of `data` (module docs), each
/// rank that comes near the target handed to `fit` with the start the
/// sample gives it (for ranks of 2 and more), until `fit` says the search
/// ends there; None where `data` is too small to sample (every row is the
/// search's then). The sample is dropped while `fit` fits every row (it
/// takes up to half the budget), and read again if another rank is to be
/// judged.
pub(super) fn search(
    data: &dyn RowSource,
    judge: &Judge<'_>,
    progress: &dyn Progress,
    journal: &Journal,
    fit: &mut dyn FnMut(usize, Option<&SpectralStart>) -> Result<bool>,
) -> Result<Option<Judged>> {
    let Judge {
        ranks,
        allowed,
        options,
        mem_budget,
    } = *judge;
    let Some(first) = sample(data, mem_budget, progress)? else {
        return Ok(None);
    };
    let mut judged = Judged {
        sampled: Vec::new(),
        bytes_read: first.bytes_read,
    };
    let mut held = Some(first);
    // the sample's spectrum, once a rank past the first is judged (the
    // first fit to a sample is cheaper than it): ranks it puts out of
    // reach are not fitted even to the sample, and the first fitted to
    // every row starts from its Gram matrices
    let mut found: Option<Floors> = None;
    let mut at = 0;
    while at < ranks.len() {
        if held.is_none() {
            held = sample(data, mem_budget, progress)?;
            judged.bytes_read += held.as_ref().map_or(0, |s| s.bytes_read);
        }
        let Some(sample) = held.as_ref() else {
            break;
        };
        let rows = sample.data.shape().rows();
        // the lowest rank from `at` whose sample file comes near the target
        let mut chosen = None;
        // the sample's floors, taken once (the first time they are asked for)
        let spectrum = |found: &mut Option<Floors>| -> Result<()> {
            if found.is_none() {
                *found = Some(sample_floors(sample, ranks, mem_budget, &journal.inner())?);
            }
            Ok(())
        };
        for (j, &k) in ranks.iter().enumerate().skip(at) {
            if j > 0 {
                spectrum(&mut found)?;
            }
            let floor = found.as_ref().map(|f| f.floors[j].1.rmse);
            // a floor out of reach rules the rank out without a fit
            let rmse_estimate = match floor.is_some_and(|f| !near(f, allowed)) {
                true => None,
                false => Some(estimate(sample, &options(k), progress)?.rmse),
            };
            judged.sampled.push(RankSampled {
                rank: k,
                rmse_floor: floor,
                rmse_estimate,
                rows,
            });
            if rmse_estimate.is_some_and(|e| near(e, allowed)) {
                chosen = Some(j);
                break;
            }
        }
        let Some(j) = chosen else {
            break;
        };
        let k = ranks[j];
        let spectral = match k >= 2 {
            true => {
                spectrum(&mut found)?;
                let found = found.as_mut().expect("the sample's spectrum");
                spectral_start(found, sample, data.shape().rows(), k)?
            }
            false => None,
        };
        held = None;
        if fit(k, spectral.as_ref())? {
            break;
        }
        at = j + 1;
    }
    Ok(Some(judged))
}
