//! An RMSE or PSNR target met by a correction layer
//! ([`crate::pipeline::correct`]) over the small model
//! [`crate::pipeline::SMALL_BASE`] (and, where its layers are worth
//! building, the tiny model [`crate::pipeline::TINY_BASE`]): the
//! candidate that reaches errors below every model's floor, and on smooth
//! data the smallest file above it; and
//! for a size target, the layer whose file fills the size, where it is
//! more accurate than every model's file within it.
//!
//! The layer's RMSE is at most about ε/√3 (its codes' errors spread evenly
//! over ±step/2, and values predicted within it are nearer still), so the
//! first bound tried is ε = √3 × the target; each next layer scales ε by
//! target/RMSE (0.99 of it: tighter where the last missed, looser where
//! it was well within), at most [`TRIES`] layers, and the smallest file
//! meeting the target is kept. Each layer is measured on the values a
//! reader decodes.
//!
//! A size B: a layer's bytes fall with ε about as a power of it (the codes'
//! entropy drops by a bit per value where ε doubles), so each next ε
//! follows the line through the last two layers' log bytes against log ε
//! to B (the first step assumes bytes ∝ ε^-1/2), at most [`SIZE_TRIES`]
//! layers; the most accurate file within B is kept where it beats the
//! model search's RMSE (`beat`), and none is built where the small model
//! alone takes more than half of B. The first bound is √3 × `beat`; no
//! bound looser than the one whose RMSE would reach `beat` (the last
//! layer's RMSE scaled with ε) is tried, and where that one is already
//! over B the search ends: a layer that cannot win costs one or two
//! passes.

use crate::checkpoint::journal::Journal;
use crate::dataset::RowSource;
use crate::error::Result;
use crate::model::{Model, Representation};
use crate::pipeline::{CompressOptions, SMALL_BASE, TINY_BASE, compress, correct};
use crate::progress::Progress;

use super::options::Target;

/// Layers built at most before the candidate gives up.
const TRIES: usize = 4;

/// Layers built at most for a size target.
const SIZE_TRIES: usize = 5;

/// The smallest-bound layer's file meeting `target` (an RMSE or PSNR),
/// or None where no layer of [`TRIES`] met it or the target is not one a
/// layer answers, with the passes made either way; for a size target, the most
/// accurate layer's file within it whose RMSE is below `beat`; a step of
/// `journal` (the file's bytes kept for a resumed run).
pub(super) fn candidate(
    data: &dyn RowSource,
    target: Target,
    beat: f64,
    to_beat: Option<u64>,
    base: &CompressOptions,
    progress: &dyn Progress,
    journal: &Journal,
) -> Result<(Option<Model>, usize)> {
    if matches!(target, Target::RenderPsnr(_)) {
        return Ok((None, 0));
    }
    let data_bytes = data.shape().f32_bytes();
    let key = match target {
        Target::MaxBytes(_) => format!("correction layer below RMSE {beat:e}"),
        _ => "correction layer".to_string(),
    };
    let found = crate::pipeline::replay::tucker(journal, &key, data_bytes, || match target {
        Target::MaxBytes(b) => within_size(data, b, beat, base, progress, journal),
        _ => build(data, target, to_beat, base, progress, journal),
    });
    let (model, passes) = found?;
    Ok((model.header.correction.is_some().then_some(model), passes))
}

/// The fit behind [`candidate`]: the small model, then its layers, and
/// where those are worth building, the tiny model [`TINY_BASE`] and its
/// layers too (the smaller file kept: on a path-traced chessboard at
/// RMSE 9.4e-5 a layer over T 1, P 0 takes 141 477 bytes where one over
/// T 2, P 1 took 151 316, as `--max-abs-error` found at its bounds). A
/// model without a layer says no layer met the target (a step must
/// return a file). Where another file meets the target in `to_beat`
/// bytes, no layer is built that the small model's bytes or a sample of
/// the layer's blocks ([`hopeless`]) already put over them, and where the
/// small model's layers are so judged, the tiny model is not built (on
/// the 720 MB benchmark every target's layer was: a second model there
/// would be a second or more of each run for nothing).
fn build(
    data: &dyn RowSource,
    target: Target,
    to_beat: Option<u64>,
    base: &CompressOptions,
    progress: &dyn Progress,
    journal: &Journal,
) -> Result<(Model, usize)> {
    over_bases(data, base, progress, journal, |model, best| {
        // a layer must beat the other file and the last base's layer
        let room = match (to_beat, best) {
            (Some(a), Some((_, b))) => Some(a.min(*b)),
            (a, b) => a.or(b.map(|(_, b)| *b)),
        };
        let mut found = layers(model, data, target, room, base, progress, journal)?;
        if let (Some((_, b)), Some((_, mine))) = (best, &found.best)
            && mine >= b
        {
            found.best = None;
        }
        Ok(found)
    })
}

/// The layer searches `search` makes over each of the models a layer goes
/// over ([`bases`], each built here), given the best layered file so far:
/// the best file any found (each search's is better than the one before),
/// else the first model alone (which says none was), with the passes of
/// all. The next model is tried only where the last one's layers were
/// worth building.
fn over_bases(
    data: &dyn RowSource,
    base: &CompressOptions,
    progress: &dyn Progress,
    journal: &Journal,
    mut search: impl FnMut(&Model, Option<&(Model, u64)>) -> Result<Layers>,
) -> Result<(Model, usize)> {
    let mut passes = 0;
    let (mut best, mut first) = (None, None);
    for shape in bases(base) {
        let (model, made) = small_model(data, shape, base, progress, journal)?;
        passes += made;
        let found = search(&model, best.as_ref())?;
        passes += found.passes;
        if found.best.is_some() {
            best = found.best;
        }
        first.get_or_insert(model);
        if !found.worth {
            break;
        }
    }
    let model = match best {
        Some((m, _)) => m,
        None => first.expect("a model a layer goes over"),
    };
    Ok((model, passes))
}

/// What [`layers`] found over one model.
#[derive(Default)]
struct Layers {
    /// The smallest layered file meeting the target, with its bytes.
    best: Option<(Model, u64)>,
    passes: usize,
    /// Whether layers were worth building (not judged hopeless).
    worth: bool,
}

/// The layers over `model` for an RMSE or PSNR `target` (at most
/// [`TRIES`]), none where `room` bytes are known and the model's own
/// bytes or [`hopeless`] already put every layer over them.
fn layers(
    model: &Model,
    data: &dyn RowSource,
    target: Target,
    room: Option<u64>,
    base: &CompressOptions,
    progress: &dyn Progress,
    journal: &Journal,
) -> Result<Layers> {
    let mut out = Layers::default();
    let peak = model.header.fit.data_max;
    let goal = target
        .allowed_rmse(Some(peak))
        .expect("an RMSE or PSNR target: checked by the caller");
    let meets = |m: &Model| match target {
        Target::Rmse(r) => m.header.fit.rmse <= r,
        Target::Psnr(db) => m.header.fit.psnr >= db,
        _ => false,
    };
    if !(goal.is_finite() && goal > 0.0) {
        return Ok(out);
    }
    let mut eps = goal * 3f64.sqrt();
    let stop = || journal.stop_requested();
    if let Some(theirs) = room {
        let own = model.encoded_len().unwrap_or(u64::MAX);
        if own >= theirs || hopeless(model, data, goal, eps, theirs - own, base, &stop)? {
            return Ok(out);
        }
    }
    out.worth = true;
    for _ in 0..TRIES {
        let Some((layered, layer_passes)) = layer(model, data, eps, base, progress, &stop)? else {
            break;
        };
        out.passes += layer_passes;
        let rmse = layered.header.fit.rmse;
        if meets(&layered) {
            let bytes = layered.encoded_len().unwrap_or(u64::MAX);
            if out.best.as_ref().is_none_or(|(_, b)| bytes < *b) {
                out.best = Some((layered, bytes));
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
    Ok(out)
}

/// `model` with its layer for bound `eps`, and the layer's passes; None
/// for a bound float32 cannot keep near the data's peak (no finer layer
/// exists, so a search ends there).
fn layer(
    model: &Model,
    data: &dyn RowSource,
    eps: f64,
    base: &CompressOptions,
    progress: &dyn Progress,
    stop: &dyn Fn() -> Result<()>,
) -> Result<Option<(Model, usize)>> {
    match correct::correct(model.clone(), data, eps, base.mem_budget, progress, stop) {
        Ok((layered, s)) => Ok(Some((layered, s.passes))),
        Err(crate::Error::Option { .. }) => Ok(None),
        Err(e) => Err(e),
    }
}

/// A sampled layer's bytes may be this much over the whole layer's (the
/// sample's blocks are a spread eighth of them; on the presets and the
/// benchmark the estimates were within 3%).
const ESTIMATE_SLACK: f64 = 0.8;

/// Whether no layer over `model` can meet `goal` (an RMSE) in `room` bytes,
/// judged from a sample of its blocks ([`correct::estimate`]): the layer at
/// the first bound `eps`, and where its sample's RMSE is under the goal,
/// at the looser bound the search would take next (`eps` scaled by the
/// goal over that RMSE, as [`build`] scales it). A layer of a few blocks
/// is built rather than estimated (its estimate would code every block).
/// One eighth of a pass per estimate, where the layers cost up to
/// [`TRIES`] passes: on the 720 MB benchmark, 13 s of a 21-31 s target
/// run whose file was 5-45 KB.
fn hopeless(
    model: &Model,
    data: &dyn RowSource,
    goal: f64,
    eps: f64,
    room: u64,
    base: &CompressOptions,
    stop: &dyn Fn() -> Result<()>,
) -> Result<bool> {
    if !correct::estimate::samples_a_part(&data.shape()) {
        return Ok(false);
    }
    let at = |eps: f64| match correct::estimate::estimate(model, data, eps, base.mem_budget, stop) {
        Ok(e) => Ok(Some(e)),
        // a bound float32 cannot hold: the search finds out itself
        Err(crate::Error::Option { .. }) => Ok(None),
        Err(e) => Err(e),
    };
    let Some(first) = at(eps)? else {
        return Ok(false);
    };
    let over = |bytes: f64| ESTIMATE_SLACK * bytes >= room as f64;
    if !over(first.bytes) {
        return Ok(false);
    }
    let rmse = first.rmse();
    if rmse > 0.0 && rmse < goal {
        let looser = eps * 0.99 * goal / rmse;
        return Ok(match at(looser)? {
            Some(e) => over(e.bytes),
            None => false,
        });
    }
    Ok(true)
}

/// The models a layer goes over, in turn: [`SMALL_BASE`] and
/// [`TINY_BASE`], each within the run's T and P (one, where those make
/// them the same).
fn bases(base: &CompressOptions) -> Vec<(usize, usize)> {
    let within = |(t, p): (usize, usize)| (t.min(base.terms), p.min(base.degree));
    let mut out = vec![within(SMALL_BASE)];
    if within(TINY_BASE) != out[0] {
        out.push(within(TINY_BASE));
    }
    out
}

/// The options of the model of `(T, P)` a layer goes over: `base`'s,
/// within its T and P, without exit terms or a layer of its own.
pub(super) fn base_options((t, p): (usize, usize), base: &CompressOptions) -> CompressOptions {
    CompressOptions {
        terms: t.min(base.terms),
        degree: p.min(base.degree),
        exit_terms: 0,
        max_abs_error: None,
        shrink_model: false,
        ..base.clone()
    }
}

/// The model of `(T, P)` a layer goes over ([`base_options`]), and its
/// passes.
fn small_model(
    data: &dyn RowSource,
    shape: (usize, usize),
    base: &CompressOptions,
    progress: &dyn Progress,
    journal: &Journal,
) -> Result<(Model, usize)> {
    let opts = base_options(shape, base);
    progress.stage("target: a correction layer");
    let (model, stats) = compress(data, &opts, progress)?;
    journal.stop_requested()?;
    Ok((model, stats.passes))
}

/// The fit behind [`candidate`] for a size of `max_bytes`: the most
/// accurate layer's file within it below RMSE `beat`, over the small model
/// and, where its layers were worth building, over the tiny model
/// [`TINY_BASE`] too (its fewer bytes leave the layer more); else the
/// small model alone, which says none was.
fn within_size(
    data: &dyn RowSource,
    max_bytes: u64,
    beat: f64,
    base: &CompressOptions,
    progress: &dyn Progress,
    journal: &Journal,
) -> Result<(Model, usize)> {
    over_bases(data, base, progress, journal, |model, best| {
        // more accurate than the model search's file and the last layer
        let to_beat = best.map_or(beat, |(b, _)| b.header.fit.rmse.min(beat));
        layers_within(model, data, max_bytes, to_beat, base, progress, journal)
    })
}

/// The most accurate layer over `model` within `max_bytes` below RMSE
/// `beat` (at most [`SIZE_TRIES`]), none where the model alone takes more
/// than half the size (not worth it).
fn layers_within(
    model: &Model,
    data: &dyn RowSource,
    max_bytes: u64,
    beat: f64,
    base: &CompressOptions,
    progress: &dyn Progress,
    journal: &Journal,
) -> Result<Layers> {
    let mut out = Layers::default();
    let own = model.encoded_len().unwrap_or(u64::MAX);
    let own_rmse = model.header.fit.rmse;
    // a layer worth its bytes needs room beside the model, and an error
    // to beat that the model alone leaves
    if own.saturating_mul(2) > max_bytes || !(beat.is_finite() && beat > 0.0 && own_rmse > 0.0) {
        return Ok(out);
    }
    out.worth = true;
    let stop = || journal.stop_requested();
    let goal = (max_bytes as f64).ln();
    // the first bound: the error to beat, as the layer's RMSE (about ε/√3)
    // (no finer than float32 allows near the peak)
    let least = correct::least_bound(correct::peak_of(model)) * (1.0 + 1e-9);
    let mut eps = (beat * 3f64.sqrt()).max(least);
    let mut last: Option<(f64, f64)> = None;
    let mut best: Option<(Model, u64)> = None;
    for _ in 0..SIZE_TRIES {
        let Some((layered, layer_passes)) = layer(model, data, eps, base, progress, &stop)? else {
            break;
        };
        out.passes += layer_passes;
        let bytes = layered.encoded_len().unwrap_or(u64::MAX);
        let fits = bytes <= max_bytes;
        // the bound whose layer would just reach the error to beat (its RMSE
        // grows about as ε): a looser one cannot win, and where even that
        // one is over the size, no layer is worth another pass
        let rmse = layered.header.fit.rmse;
        let loosest = match rmse > 0.0 {
            true => beat * eps / rmse,
            false => f64::INFINITY,
        };
        let better = |m: &Model| {
            best.as_ref()
                .is_none_or(|(b, _)| m.header.fit.rmse < b.header.fit.rmse)
        };
        if fits && rmse < beat && better(&layered) {
            best = Some((layered, bytes));
        }
        if !fits && eps >= 0.999 * loosest {
            break;
        }
        // within 3% below the size: a tighter bound would not fit
        if fits && bytes as f64 >= 0.97 * max_bytes as f64 {
            break;
        }
        let here = (eps.ln(), (bytes.max(1) as f64).ln());
        // the slope of log bytes in log ε: the last two layers', else −1/2
        let slope = match last {
            Some((le, lb)) if (here.0 - le).abs() > 1e-9 => {
                ((here.1 - lb) / (here.0 - le)).clamp(-4.0, -0.05)
            }
            _ => -0.5,
        };
        last = Some(here);
        // aim 1.5% under the size, so the next may fit; the finest bound
        // tried and still within the size: nothing finer to try
        if fits && eps <= least {
            break;
        }
        let next = here.0 + (goal + (0.985f64).ln() - here.1) / slope;
        eps = next.exp().min(loosest).max(least);
        if !(eps.is_finite() && eps > 0.0) {
            break;
        }
    }
    out.best = best;
    Ok(out)
}
