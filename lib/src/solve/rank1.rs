//! The paper's error-modelling Tucker solver (§4.2): T rank-1 terms fitted one
//! after another to the residual E = R'' - F G H^T by power iteration.
//!
//! The residual is never formed. One pass over the data gives both products
//! of an iteration: for each row i, u_i = (E h)_i = a_i . h - sum_l f_il g_l
//! (h_l . h), and in the same loop v += u_i a_i, w_l += f_il u_i, so that
//! after the pass v - sum_l g_l w_l h_l = E^T E h. Sums are in f64, per chunk,
//! folded in row order (deterministic for any thread count and block size).
//!
//! Stopping: ||h_new - h|| <= tolerance, or `max_iterations` passes, reported
//! per term. A term whose singular value falls below
//! `RANK_FLOOR * ||R''||_F` is not fitted: the data's rank is exhausted, and
//! it and all later terms are stored as zeros.

use std::borrow::Cow;

use serde_json::json;

use super::{AlignedOperator, Factors, RowCoefficients, SolverReport, TermReport};
use crate::checkpoint::{Array, Checkpointer, Loaded, Record};
use crate::error::Result;
use crate::kernels::{axpy, dot, norm, sum_sq};
use crate::stream::Step;

pub use super::factors::RANK_FLOOR;

/// Options of the rank-1 solver, with their defaults in [`Default`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rank1Options {
    /// Stop a term when successive unit h vectors differ by at most this.
    pub tolerance: f64,
    /// Cap on power iterations (= passes) per term.
    pub max_iterations: usize,
    /// Seed of the starting vectors.
    pub seed: u64,
}

impl Default for Rank1Options {
    fn default() -> Self {
        Rank1Options {
            tolerance: 1e-6,
            max_iterations: 300,
            seed: 0,
        }
    }
}

/// A deterministic unit start vector (splitmix64).
pub fn start_vector(len: usize, seed: u64, term: usize) -> Vec<f64> {
    use crate::rng::{GOLDEN, SplitMix64};
    let mut stream = SplitMix64(seed ^ (term as u64).wrapping_mul(GOLDEN) ^ 0xD1B5_4A32_D192_ED03);
    let mut v: Vec<f64> = (0..len).map(|_| stream.next_unit() * 2.0 - 1.0).collect();
    let n = norm(&v);
    v.iter_mut().for_each(|x| *x /= n);
    v
}

struct ChunkSums {
    first_row: usize,
    u: Vec<f64>,
    v: Vec<f64>,
    w: Vec<f64>,
    frob2: f64,
}

/// The partial sums of one power iteration's pass, up to `next_row`.
struct PassSums {
    next_row: usize,
    /// (E h)_i for rows before `next_row` (all rows once the pass is done).
    u: Vec<f64>,
    v: Vec<f64>,
    w: Vec<f64>,
    frob2: f64,
}

/// Everything the solver knows between two blocks.
struct State {
    first_pass: usize,
    f: Vec<f64>,
    g: Vec<f64>,
    h: Vec<f64>,
    reports: Vec<TermReport>,
    /// ||R''||_F, known after the first pass.
    frob: Option<f64>,
    /// The term being fitted, its iteration (1-based) and current vector.
    term: usize,
    iteration: usize,
    hj: Vec<f64>,
    sums: PassSums,
}

impl State {
    fn fresh(n: usize, k: usize, terms: usize, first_pass: usize, seed: u64) -> Self {
        State {
            first_pass,
            f: vec![0.0; n * terms],
            g: vec![0.0; terms],
            h: vec![0.0; terms * k],
            reports: Vec::with_capacity(terms),
            frob: None,
            term: 0,
            iteration: 1,
            hj: start_vector(k, seed, 0),
            sums: PassSums::new(n, k, 0),
        }
    }

    /// The record of this state, `s` being the pass in progress.
    fn record<'a>(&'a self, s: &'a PassSums, next_row: usize) -> Record<'a> {
        Record {
            stage: crate::checkpoint::Stage::Rank1,
            meta: json!({
                "first_pass": self.first_pass,
                "term": self.term,
                "iteration": self.iteration,
                "frob": self.frob,
                "reports": self.reports,
                "next_row": next_row,
                "frob2": s.frob2,
            }),
            arrays: vec![
                ("f", Array::F64(Cow::Borrowed(&self.f))),
                ("g", Array::F64(Cow::Borrowed(&self.g))),
                ("h", Array::F64(Cow::Borrowed(&self.h))),
                ("hj", Array::F64(Cow::Borrowed(&self.hj))),
                ("u", Array::F64(Cow::Borrowed(&s.u[..next_row]))),
                ("v", Array::F64(Cow::Borrowed(&s.v))),
                ("w", Array::F64(Cow::Borrowed(&s.w))),
            ],
        }
    }

    fn load(
        mut r: Loaded,
        op: &AlignedOperator<'_>,
        terms: usize,
        max_iterations: usize,
    ) -> Result<Self> {
        let (n, k) = (op.rows(), op.cols());
        let term: usize = r.meta("term")?;
        let reports: Vec<TermReport> = r.meta("reports")?;
        if term >= terms || reports.len() != term {
            return Err(r.invalid(format!(
                "term {term} with {} reports does not fit {terms} terms",
                reports.len()
            )));
        }
        let iteration: usize = r.meta("iteration")?;
        if iteration == 0 || iteration > max_iterations {
            return Err(r.invalid(format!(
                "iteration {iteration} of a term of at most {max_iterations}"
            )));
        }
        let next_row = r.row("next_row", n, op.chunk_rows())?;
        let mut u = r.f64s("u", next_row)?;
        u.resize(n, 0.0);
        Ok(State {
            first_pass: r.pass_no_later_than("first_pass", op.passes())?,
            frob: r.meta("frob")?,
            iteration,
            sums: PassSums {
                next_row,
                u,
                v: r.f64s("v", k)?,
                w: r.f64s("w", term)?,
                frob2: r.meta("frob2")?,
            },
            f: r.f64s("f", n * terms)?,
            g: r.f64s("g", terms)?,
            h: r.f64s("h", terms * k)?,
            hj: r.f64s("hj", k)?,
            reports,
            term,
        })
    }

    /// Ends the fit at term `self.term`: the data's rank is exhausted, it
    /// and all later terms are zero.
    fn exhausted(&mut self, report: TermReport, terms: usize) {
        self.reports.push(report);
        while self.reports.len() < terms {
            self.reports.push(TermReport {
                converged: true,
                ..Default::default()
            });
        }
    }
}

impl PassSums {
    fn new(n: usize, k: usize, term: usize) -> Self {
        PassSums {
            next_row: 0,
            u: vec![0.0; n],
            v: vec![0.0; k],
            w: vec![0.0; term],
            frob2: 0.0,
        }
    }
}

/// Runs the solver for `terms` terms, checkpointing through `ckpt`, from
/// the state `resume` if given (a record of stage `rank1`).
pub fn solve(
    op: &AlignedOperator<'_>,
    terms: usize,
    opts: &Rank1Options,
    ckpt: &Checkpointer,
    resume: Option<Loaded>,
) -> Result<Factors> {
    let (n, k) = (op.rows(), op.cols());
    let mut st = match resume {
        None => State::fresh(n, k, terms, op.passes(), opts.seed),
        Some(r) => State::load(r, op, terms, opts.max_iterations)?,
    };
    while st.term < terms {
        let j = st.term;
        op.progress().stage(&format!(
            "term {}/{terms}, iteration {} (at most {})",
            j + 1,
            st.iteration,
            opts.max_iterations
        ));
        // c_l = g_l (h_l . h): the residual's correction for term l.
        let c: Vec<f64> = (0..j)
            .map(|l| st.g[l] * dot(&st.h[l * k..(l + 1) * k], &st.hj))
            .collect();
        let sums = std::mem::replace(&mut st.sums, PassSums::new(0, 0, 0));
        let sums = power_pass(op, &st, &c, terms, ckpt, sums)?;
        let PassSums {
            u, mut v, w, frob2, ..
        } = sums;
        let frob = *st.frob.get_or_insert(frob2.sqrt());
        for l in 0..j {
            let coef = st.g[l] * w[l];
            for (vk, hk) in v.iter_mut().zip(&st.h[l * k..(l + 1) * k]) {
                *vk -= coef * hk;
            }
        }
        let floor = RANK_FLOOR * frob;
        let norm_v = norm(&v);
        let it = st.iteration;
        if norm_v == 0.0 || (it >= 3 && norm_v.sqrt() <= floor) {
            st.exhausted(
                TermReport {
                    iterations: it,
                    converged: true,
                    sigma: 0.0,
                    last_change: 0.0,
                },
                terms,
            );
            break;
        }
        let h_new: Vec<f64> = v.iter().map(|x| x / norm_v).collect();
        let change = h_new
            .iter()
            .zip(&st.hj)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt();
        let converged = change <= opts.tolerance;
        if converged || it >= opts.max_iterations {
            // u = E h for the h of this pass: the best f_j g_j for it.
            let sigma = norm(&u);
            if sigma <= floor {
                st.exhausted(
                    TermReport {
                        iterations: it,
                        converged,
                        sigma: 0.0,
                        last_change: change,
                    },
                    terms,
                );
                break;
            }
            st.g[j] = sigma;
            for i in 0..n {
                st.f[i * terms + j] = u[i] / sigma;
            }
            st.h[j * k..(j + 1) * k].copy_from_slice(&st.hj);
            st.reports.push(TermReport {
                iterations: it,
                converged,
                sigma,
                last_change: change,
            });
            st.term += 1;
            st.iteration = 1;
            st.hj = start_vector(k, opts.seed, st.term);
        } else {
            st.iteration += 1;
            st.hj = h_new;
        }
        st.sums = PassSums::new(n, k, st.term);
    }
    let effective_terms = st.g.iter().filter(|&&x| x > 0.0).count();
    Ok(Factors {
        terms,
        rows: n,
        offsets: k,
        coefficients: RowCoefficients::Stored(st.f),
        g: st.g,
        h: st.h,
        report: SolverReport {
            name: "rank1".into(),
            tolerance: opts.tolerance,
            max_iterations: opts.max_iterations,
            seed: opts.seed,
            passes: op.passes() - st.first_pass,
            effective_terms,
            frobenius_norm: st.frob.unwrap_or(0.0),
            terms: st.reports,
        },
    })
}

/// One power-iteration pass for term j = `st.term`, continuing `sums` from
/// its `next_row`: u = E h_j and v = E^T u over the aligned rows, with the
/// sums w that correct both for the earlier terms (`c`), and the data's
/// squared norm; checkpointed at every block's end.
fn power_pass(
    op: &AlignedOperator<'_>,
    st: &State,
    c: &[f64],
    terms: usize,
    ckpt: &Checkpointer,
    mut sums: PassSums,
) -> Result<PassSums> {
    let (j, k) = (st.term, op.cols());
    let (f_ref, hj_ref) = (&st.f, &st.hj);
    let map = |chunk: crate::solve::AlignedChunk<'_>| {
        let rows = chunk.rows();
        let mut s = ChunkSums {
            first_row: chunk.first_row,
            u: vec![0.0; rows],
            v: vec![0.0; k],
            w: vec![0.0; j],
            frob2: 0.0,
        };
        for r in 0..rows {
            if chunk.align[r].is_zero() {
                continue;
            }
            let a = &chunk.aligned[r * k..(r + 1) * k];
            let fi = &f_ref[(chunk.first_row + r) * terms..][..j];
            let mut ui = dot(a, hj_ref);
            for l in 0..j {
                ui -= fi[l] * c[l];
            }
            s.u[r] = ui;
            axpy(ui, a, &mut s.v);
            for l in 0..j {
                s.w[l] += fi[l] * ui;
            }
            s.frob2 += sum_sq(a);
        }
        Ok(s)
    };
    op.pass_from(sums.next_row, map, |step| match step {
        Step::Chunk(s) => {
            sums.u[s.first_row..s.first_row + s.u.len()].copy_from_slice(&s.u);
            sums.v.iter_mut().zip(&s.v).for_each(|(a, b)| *a += b);
            sums.w.iter_mut().zip(&s.w).for_each(|(a, b)| *a += b);
            sums.frob2 += s.frob2;
            Ok(())
        }
        Step::BlockEnd { next_row } => {
            sums.next_row = next_row;
            ckpt.unit(op.counts(), || st.record(&sums, next_row))
        }
    })?;
    Ok(sums)
}
