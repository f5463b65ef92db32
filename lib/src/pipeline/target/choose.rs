//! Choosing among a sweep's (T, P) for a target: the smallest file meeting an RMSE or PSNR,
//! or the most accurate one within a size.
//!
//! A sweep gives every candidate's error; sizes are measured by encoding,
//! which costs a model's worth of compression each, so only the candidates
//! that can win are encoded. That relies on one fact: at a fixed P a file
//! grows with T (each term adds a column of f and a row of h, and nothing
//! shrinks), so among the candidates of one P that meet an error target
//! only the one with the fewest terms can be the smallest, and the ones that
//! fit a size are those below a threshold T, found by bisection.

use super::options::Target;
use crate::error::{Error, Result};
use crate::pipeline::sweep::Sweep;

/// The choice, and how many candidates' files were encoded to make it.
#[derive(Clone, Debug)]
pub struct Choice {
    pub index: usize,
    pub encoded: usize,
}

/// Chooses among the sweep's candidates but `excluded`, encoding up to
/// `parallel` at once. A render target needs `renders`, each candidate's
/// render PSNR.
pub fn choose(
    sweep: &Sweep,
    target: Target,
    renders: Option<&[f64]>,
    parallel: usize,
    excluded: &[usize],
) -> Result<Choice> {
    let fail = |reason: String| Error::Option {
        option: target.setting(),
        reason,
    };
    // candidates by P, each list in increasing T
    let mut by_degree: Vec<(usize, Vec<usize>)> = Vec::new();
    for i in (0..sweep.len()).filter(|i| !excluded.contains(i)) {
        let (_, p) = sweep.params(i);
        match by_degree.iter_mut().find(|(q, _)| *q == p) {
            Some((_, list)) => list.push(i),
            None => by_degree.push((p, vec![i])),
        }
    }
    for (_, list) in &mut by_degree {
        list.sort_by_key(|&i| sweep.params(i).0);
    }
    let largest = |i: usize| {
        let (t, p) = sweep.params(i);
        format!("T = {t}, P = {p}")
    };
    match target {
        Target::Rmse(_) | Target::Psnr(_) | Target::RenderPsnr(_) => {
            let render = |i: usize| renders.expect("a render target's renders")[i];
            let meets = |i: usize| {
                let fit = sweep.fit(i);
                match target {
                    Target::Rmse(x) => fit.rmse <= x,
                    Target::Psnr(db) => fit.psnr >= db,
                    Target::RenderPsnr(db) => render(i) >= db,
                    Target::MaxBytes(_) => unreachable!(),
                }
            };
            if by_degree.is_empty() {
                return Err(fail("no candidate left to try".into()));
            }
            let firsts: Vec<usize> = by_degree
                .iter()
                .filter_map(|(_, list)| list.iter().copied().find(|&i| meets(i)))
                .collect();
            if firsts.is_empty() && matches!(target, Target::RenderPsnr(_)) {
                let best = (0..sweep.len())
                    .filter(|i| !excluded.contains(i))
                    .max_by(|&a, &b| render(a).total_cmp(&render(b)))
                    .expect("a sweep has candidates");
                return Err(fail(format!(
                    "no candidate reaches it: the best-rendering one, {}, renders at \
                     {:.2} dB; raise -T or -P",
                    largest(best),
                    render(best)
                )));
            }
            if firsts.is_empty() {
                let best = (0..sweep.len())
                    .filter(|i| !excluded.contains(i))
                    .min_by(|&a, &b| sweep.fit(a).rmse.total_cmp(&sweep.fit(b).rmse))
                    .expect("a sweep has candidates");
                let fit = sweep.fit(best);
                return Err(fail(format!(
                    "no candidate reaches it: the most accurate, {}, has RMSE about {:.4e} \
                     (PSNR {:.2} dB); raise -T or -P",
                    largest(best),
                    fit.rmse,
                    fit.psnr
                )));
            }
            sweep.measure_bytes(&firsts, parallel)?;
            let mut best = firsts[0];
            for &i in &firsts[1..] {
                let (b, bb) = (sweep.bytes(i)?, sweep.bytes(best)?);
                if b < bb || (b == bb && sweep.fit(i).rmse < sweep.fit(best).rmse) {
                    best = i;
                }
            }
            Ok(Choice {
                index: best,
                encoded: firsts.len(),
            })
        }
        Target::MaxBytes(limit) => {
            let mut encoded = 0;
            let mut best: Option<usize> = None;
            for (_, list) in &by_degree {
                // the longest prefix of `list` (increasing T) whose files fit
                let (mut lo, mut hi) = (0usize, list.len());
                while lo < hi {
                    let mid = (lo + hi) / 2;
                    encoded += 1;
                    if sweep.bytes(list[mid])? <= limit {
                        lo = mid + 1;
                    } else {
                        hi = mid;
                    }
                }
                for &i in &list[..lo] {
                    // equal RMSE: the one with fewer parameters (no
                    // encoding needed to decide)
                    let size = |i: usize| {
                        let (t, p) = sweep.params(i);
                        t + p
                    };
                    let better = best.is_none_or(|b| {
                        let (e, eb) = (sweep.fit(i).rmse, sweep.fit(b).rmse);
                        e < eb || (e == eb && size(i) < size(b))
                    });
                    if better {
                        best = Some(i);
                    }
                }
            }
            match best {
                Some(index) => Ok(Choice { index, encoded }),
                None => {
                    let smallest = by_degree
                        .iter()
                        .map(|(_, l)| l[0])
                        .min_by_key(|&i| sweep.bytes(i).unwrap_or(u64::MAX))
                        .expect("a sweep has candidates");
                    Err(fail(format!(
                        "no candidate fits in {limit} bytes: the smallest, {}, takes {} bytes",
                        largest(smallest),
                        sweep.bytes(smallest)?
                    )))
                }
            }
        }
    }
}
