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

use super::{AlignedOperator, Factors, RowCoefficients, SolverReport, TermReport};
use crate::error::Result;
use crate::kernels::{axpy, dot, norm, sum_sq};

/// Relative singular-value floor below which the residual is treated as zero.
pub const RANK_FLOOR: f64 = 1e-7;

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
    let mut state =
        seed ^ (term as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03;
    let mut next = || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let mut v: Vec<f64> = (0..len).map(|_| next()).collect();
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

/// Runs the solver for `terms` terms.
pub fn solve(op: &AlignedOperator<'_>, terms: usize, opts: &Rank1Options) -> Result<Factors> {
    let (n, k) = (op.rows(), op.cols());
    let mut f = vec![0.0f64; n * terms];
    let mut g = vec![0.0f64; terms];
    let mut h = vec![0.0f64; terms * k];
    let mut reports = Vec::with_capacity(terms);
    let mut frob = f64::NAN;
    let mut u = vec![0.0f64; n];
    let start_passes = op.passes();

    'terms: for j in 0..terms {
        let mut hj = start_vector(k, opts.seed, j);
        let mut it = 0;
        loop {
            it += 1;
            op.progress()
                .set_message(format!("term {}/{terms}, iteration {it}", j + 1));
            // c_l = g_l (h_l . h): the residual's correction for term l.
            let c: Vec<f64> = (0..j)
                .map(|l| g[l] * dot(&h[l * k..(l + 1) * k], &hj))
                .collect();
            let mut v = vec![0.0f64; k];
            let mut w = vec![0.0f64; j];
            let mut frob2 = 0.0f64;
            let (f_ref, hj_ref, c_ref) = (&f, &hj, &c);
            op.pass(
                |chunk| {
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
                            ui -= fi[l] * c_ref[l];
                        }
                        s.u[r] = ui;
                        axpy(ui, a, &mut s.v);
                        for l in 0..j {
                            s.w[l] += fi[l] * ui;
                        }
                        s.frob2 += sum_sq(a);
                    }
                    Ok(s)
                },
                |s| {
                    u[s.first_row..s.first_row + s.u.len()].copy_from_slice(&s.u);
                    v.iter_mut().zip(&s.v).for_each(|(a, b)| *a += b);
                    w.iter_mut().zip(&s.w).for_each(|(a, b)| *a += b);
                    frob2 += s.frob2;
                    Ok(())
                },
            )?;
            if frob.is_nan() {
                frob = frob2.sqrt();
            }
            for l in 0..j {
                let coef = g[l] * w[l];
                for (vk, hk) in v.iter_mut().zip(&h[l * k..(l + 1) * k]) {
                    *vk -= coef * hk;
                }
            }
            let floor = RANK_FLOOR * frob;
            let norm_v = norm(&v);
            let exhausted = norm_v == 0.0 || (it >= 3 && norm_v.sqrt() <= floor);
            if exhausted {
                reports.push(TermReport {
                    iterations: it,
                    converged: true,
                    sigma: 0.0,
                    last_change: 0.0,
                });
                for _ in j + 1..terms {
                    reports.push(TermReport {
                        converged: true,
                        ..Default::default()
                    });
                }
                break 'terms;
            }
            let h_new: Vec<f64> = v.iter().map(|x| x / norm_v).collect();
            let change = h_new
                .iter()
                .zip(&hj)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt();
            let converged = change <= opts.tolerance;
            if converged || it >= opts.max_iterations {
                // u = E h for the h of this pass: the best f_j g_j for it.
                let sigma = norm(&u);
                if sigma <= floor {
                    reports.push(TermReport {
                        iterations: it,
                        converged,
                        sigma: 0.0,
                        last_change: change,
                    });
                    for _ in j + 1..terms {
                        reports.push(TermReport {
                            converged: true,
                            ..Default::default()
                        });
                    }
                    break 'terms;
                }
                g[j] = sigma;
                for i in 0..n {
                    f[i * terms + j] = u[i] / sigma;
                }
                h[j * k..(j + 1) * k].copy_from_slice(&hj);
                reports.push(TermReport {
                    iterations: it,
                    converged,
                    sigma,
                    last_change: change,
                });
                break;
            }
            hj = h_new;
        }
    }
    let effective_terms = g.iter().filter(|&&x| x > 0.0).count();
    Ok(Factors {
        terms,
        rows: n,
        offsets: k,
        coefficients: RowCoefficients::Stored(f),
        g,
        h,
        report: SolverReport {
            name: "rank1".into(),
            tolerance: opts.tolerance,
            max_iterations: opts.max_iterations,
            seed: opts.seed,
            passes: op.passes() - start_passes,
            effective_terms,
            frobenius_norm: if frob.is_nan() { 0.0 } else { frob },
            terms: reports,
        },
    })
}
