//! Exit terms for a size target: near the paper's choice within the
//! bytes, candidates of fewer Tucker terms (and of P = 1, with more terms
//! where the lower P leaves room) with as many exit terms as keep the file
//! within the size, the most accurate kept.

use super::exit::{EXIT_GAIN_AT_MOST, Stairs, bases, fitted, within};
use super::options::Target;
use super::stage::{Chosen, Ctx, TARGET_EXIT_TERMS};
use crate::error::Result;

/// How far a size target's search trusts exit terms to lower a base's
/// RMSE: a base whose own RMSE (the sweep's) is this many times the best
/// file's is not fitted (measured on the presets: 16 exit terms lower it
/// 1.3–1.8×, 64 at most 3.1×).
const SIZE_GAIN_AT_MOST: f64 = 4.0;

/// How much of the fewest bytes an exit term has added a size target's
/// search counts on when it skips a count its bytes would put over the
/// size (measured on veined-marble 64²: 2.7–3.4 KB a term, not monotone
/// in S).
const PER_TERM_SLACK: f64 = 0.8;

/// The paper's choice for a size target, or a more accurate file within
/// the same bytes with exit terms: the candidates near the choice, each
/// with the most exit terms of [`TARGET_EXIT_TERMS`] that keep the file
/// within the bytes (a compression's fit each). Exit terms lower the
/// error, so of one base's files within the size the one with the most is
/// the most accurate; a base of fewer Tucker terms leaves room for at
/// least as many as one of more, so each base starts where the one before
/// it (of the same P) last fitted.
pub(super) fn more_accurate(cx: &Ctx<'_>, budget: f64, chosen: Chosen) -> Result<Chosen> {
    let Target::MaxBytes(max_bytes) = cx.goal else {
        unreachable!("a size target")
    };
    let (t0, p0) = (chosen.model.header.terms, chosen.model.header.degree);
    let sw = cx.sweep;
    // at a P below the choice's, more Tucker terms than its fit the size:
    // those whose file is estimated within it (the sweep's f32 size over
    // the choice's f32-to-quantized ratio)
    let mut near = bases(cx, t0, p0, EXIT_GAIN_AT_MOST);
    let at = (0..sw.len()).find(|&i| sw.params(i) == (t0, p0));
    if let Some(at) = at {
        let ratio = sw.bytes(at)? as f64 / cx.size(&chosen.model)?.max(1) as f64;
        let degrees: Vec<usize> = near.iter().map(|&j| sw.params(j).1).collect();
        for i in 0..sw.len() {
            let (t, p) = sw.params(i);
            let more = p < p0 && t > t0 && degrees.contains(&p);
            if more && sw.bytes(i)? as f64 / ratio <= max_bytes as f64 {
                near.push(i);
            }
        }
    }
    // per P in the order the bases came, most terms first (the stairs)
    let order: Vec<usize> = near.iter().fold(Vec::new(), |mut o, &i| {
        let p = sw.params(i).1;
        if !o.contains(&p) {
            o.push(p);
        }
        o
    });
    near.sort_by_key(|&i| {
        let (t, p) = sw.params(i);
        (order.iter().position(|&q| q == p), std::cmp::Reverse(t))
    });
    let mut best = chosen;
    let mut stairs = Stairs::default();
    // the fewest bytes one more exit term has added to a file so far
    let mut per_term: Option<f64> = None;
    for index in near {
        let p = cx.sweep.params(index).1;
        // a base whose own error exit terms would have to lower more than
        // [`SIZE_GAIN_AT_MOST`] times to beat the best file is not fitted
        if cx.sweep.fit(index).rmse >= SIZE_GAIN_AT_MOST * best.model.header.fit.rmse {
            continue;
        }
        let from = *stairs.at(p);
        let mut last: Option<(usize, u64)> = None;
        for (k, &terms) in TARGET_EXIT_TERMS.iter().enumerate().skip(from) {
            // where this base's last file and the fewest bytes an exit term
            // has added put this count over the size, it is not fitted
            if let (Some((s, bytes)), Some(per)) = (last, per_term)
                && bytes as f64 + (terms - s) as f64 * per * PER_TERM_SLACK > max_bytes as f64
            {
                break;
            }
            let (model, passes, _) = fitted(cx, index, terms, budget)?;
            best.measured += passes;
            best.exit_fits += 1;
            best.exit_measured += 1;
            let bytes = cx.size(&model)?;
            if let Some((s, before)) = last {
                let per = bytes.saturating_sub(before) as f64 / (terms - s) as f64;
                per_term = Some(per_term.map_or(per, |q: f64| q.min(per)));
            }
            if bytes > max_bytes {
                break;
            }
            last = Some((terms, bytes));
            *stairs.at(p) = k;
            if model.header.exit_terms > 0
                && within(budget, &model)
                && model.header.fit.rmse < best.model.header.fit.rmse
            {
                best.model = model;
            }
        }
    }
    Ok(best)
}
