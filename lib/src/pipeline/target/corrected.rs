//! An RMSE or PSNR target met by a correction layer
//! ([`crate::pipeline::correct`]) over the small model
//! [`crate::pipeline::SMALL_BASE`]: the candidate that reaches errors below
//! every model's floor, and on smooth data the smallest file above it.
//!
//! The layer's RMSE is at most about ε/√3 (its codes' errors spread evenly
//! over ±step/2, and values predicted within it are nearer still), so the
//! first bound tried is ε = √3 × the target; each next layer scales ε by
//! target/RMSE (0.99 of it: tighter where the last missed, looser where
//! it was well within), at most [`TRIES`] layers, and the smallest file
//! meeting the target is kept. Each layer is measured on the values a
//! reader decodes.

use crate::checkpoint::journal::Journal;
use crate::dataset::RowSource;
use crate::error::Result;
use crate::model::{Model, Representation};
use crate::pipeline::{CompressOptions, SMALL_BASE, compress, correct};
use crate::progress::Progress;

use super::options::Target;

/// Layers built at most before the candidate gives up.
const TRIES: usize = 4;

/// The smallest-bound layer's file meeting `target` (an RMSE or PSNR),
/// with the passes it made, or None where no layer of [`TRIES`] met it or
/// the target is not one a layer answers; a step of `journal` (the file's
/// bytes kept for a resumed run).
pub(super) fn candidate(
    data: &dyn RowSource,
    target: Target,
    base: &CompressOptions,
    progress: &dyn Progress,
    journal: &Journal,
) -> Result<Option<(Model, usize)>> {
    if !matches!(target, Target::Rmse(_) | Target::Psnr(_)) {
        return Ok(None);
    }
    let data_bytes = data.shape().f32_bytes();
    let key = "correction layer";
    let found = crate::pipeline::replay::tucker(journal, key, data_bytes, || {
        build(data, target, base, progress, journal)
    });
    match found {
        Ok((model, passes)) if model.header.correction.is_some() => Ok(Some((model, passes))),
        Ok(_) => Ok(None),
        Err(e) => Err(e),
    }
}

/// The fit behind [`candidate`]: the small model, then its layers. A
/// model without a layer says no layer met the target (a step must
/// return a file).
fn build(
    data: &dyn RowSource,
    target: Target,
    base: &CompressOptions,
    progress: &dyn Progress,
    journal: &Journal,
) -> Result<(Model, usize)> {
    let (t, p) = SMALL_BASE;
    let opts = CompressOptions {
        terms: t.min(base.terms),
        degree: p.min(base.degree),
        exit_terms: 0,
        max_abs_error: None,
        shrink_model: false,
        ..base.clone()
    };
    progress.stage("target: a correction layer");
    let (model, stats) = compress(data, &opts, progress)?;
    journal.stop_requested()?;
    let mut passes = stats.passes;
    let peak = model.header.fit.data_max;
    let goal = match target {
        Target::Rmse(r) => r,
        Target::Psnr(db) => peak * 10f64.powf(-db / 20.0),
        _ => unreachable!("checked by the caller"),
    };
    let meets = |m: &Model| match target {
        Target::Rmse(r) => m.header.fit.rmse <= r,
        Target::Psnr(db) => m.header.fit.psnr >= db,
        _ => false,
    };
    if !(goal.is_finite() && goal > 0.0) {
        return Ok((model, passes));
    }
    let mut eps = goal * 3f64.sqrt();
    let stop = || journal.stop_requested();
    let mut best: Option<(Model, u64)> = None;
    for _ in 0..TRIES {
        let built = correct::correct(model.clone(), data, eps, base.mem_budget, progress, &stop);
        let (layered, s) = match built {
            Ok(done) => done,
            // a bound float32 cannot keep: no layer meets the target
            Err(crate::Error::Option { .. }) => break,
            Err(e) => return Err(e),
        };
        passes += s.passes;
        let rmse = layered.header.fit.rmse;
        if meets(&layered) {
            let bytes = layered.encoded_len().unwrap_or(u64::MAX);
            if best.as_ref().is_none_or(|(_, b)| bytes < *b) {
                best = Some((layered, bytes));
            }
            // within 2% of the target: a looser bound gains little
            if rmse >= 0.98 * goal {
                break;
            }
        }
        if rmse.is_nan() || rmse <= 0.0 {
            break;
        }
        eps *= 0.99 * goal / rmse;
    }
    Ok((best.map_or(model, |(m, _)| m), passes))
}
