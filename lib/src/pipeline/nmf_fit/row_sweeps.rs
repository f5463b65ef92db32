//! HALS sweeps over many rows' coefficients at once (issue 34): each
//! row's update is a chain of K dependent steps (w_j's new value feeds
//! w_{j+1}'s), so one row at a time waits on that chain; rows are
//! independent, so [`LANES`] of them go side by side, one per vector
//! lane, each lane doing exactly what the row alone would (the same
//! operations in the same order: the same bits as [`sweep_row`]).

use multiversion::multiversion;

/// Rows updated side by side.
const LANES: usize = 8;

/// `inner` HALS sweeps of every row of `w` (rows x K, row-major) against
/// its `b` (rows x K) and G (K x K), `inv` holding 1 / G's diagonal (0
/// where that is not positive: the coefficient then stays as it was, but
/// for the clamp at zero).
pub(super) fn sweep_rows(w: &mut [f64], b: &[f64], g: &[f64], inv: &[f64], inner: usize) {
    let k = inv.len();
    match k {
        1 => lanes::<1>(w, b, g, inv, inner),
        2 => lanes::<2>(w, b, g, inv, inner),
        3 => lanes::<3>(w, b, g, inv, inner),
        4 => lanes::<4>(w, b, g, inv, inner),
        5 => lanes::<5>(w, b, g, inv, inner),
        6 => lanes::<6>(w, b, g, inv, inner),
        8 => lanes::<8>(w, b, g, inv, inner),
        _ => {
            for (wr, br) in w.chunks_exact_mut(k).zip(b.chunks_exact(k)) {
                sweep_row(wr, br, g, inv, inner);
            }
        }
    }
}

/// One row's sweeps: w_j ← max(0, w_j + (b_j − Σ_i G_ji w_i) / G_jj),
/// j = 0 .. K−1, `inner` times.
#[inline(always)]
fn sweep_row(w: &mut [f64], b: &[f64], g: &[f64], inv: &[f64], inner: usize) {
    let k = w.len();
    for _ in 0..inner {
        for j in 0..k {
            let gw: f64 = (0..k).map(|i| g[j * k + i] * w[i]).sum();
            w[j] = (w[j] + (b[j] - gw) * inv[j]).max(0.0);
        }
    }
}

/// [`sweep_rows`] for K = `K`: rows in groups of [`LANES`], the rest one
/// by one. Compiled for wide registers where the CPU has them (the same
/// operations).
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn lanes<const K: usize>(w: &mut [f64], b: &[f64], g: &[f64], inv: &[f64], inner: usize) {
    let (g, inv) = (&g[..K * K], &inv[..K]);
    let mut wl = [[0.0f64; LANES]; K];
    let mut bl = [[0.0f64; LANES]; K];
    let groups = w.len() / (K * LANES);
    let (wg, wt) = w.split_at_mut(groups * K * LANES);
    let (bg, bt) = b.split_at(groups * K * LANES);
    for (wgrp, bgrp) in wg
        .chunks_exact_mut(K * LANES)
        .zip(bg.chunks_exact(K * LANES))
    {
        for lane in 0..LANES {
            for j in 0..K {
                wl[j][lane] = wgrp[lane * K + j];
                bl[j][lane] = bgrp[lane * K + j];
            }
        }
        for _ in 0..inner {
            for j in 0..K {
                // (a sum of f64 starts at -0.0: as `sweep_row`'s)
                let mut gw = [-0.0f64; LANES];
                for i in 0..K {
                    for lane in 0..LANES {
                        gw[lane] += g[j * K + i] * wl[i][lane];
                    }
                }
                for lane in 0..LANES {
                    wl[j][lane] = (wl[j][lane] + (bl[j][lane] - gw[lane]) * inv[j]).max(0.0);
                }
            }
        }
        for lane in 0..LANES {
            for j in 0..K {
                wgrp[lane * K + j] = wl[j][lane];
            }
        }
    }
    for (wr, br) in wt.chunks_exact_mut(K).zip(bt.chunks_exact(K)) {
        sweep_row(wr, br, g, inv, inner);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_side_by_side_are_the_rows_alone() {
        let mut rng = crate::rng::SplitMix64(11);
        for k in [1, 2, 3, 4, 5, 6, 7, 8] {
            // a positive definite G (H H^T of a random H), rows of b that
            // leave some coefficients at zero
            let h: Vec<f64> = (0..k * 9).map(|_| rng.next_unit()).collect();
            let g: Vec<f64> = (0..k * k)
                .map(|e| {
                    (0..9)
                        .map(|d| h[(e / k) * 9 + d] * h[(e % k) * 9 + d])
                        .sum()
                })
                .collect();
            // the last term's reciprocal 0, as for a row of H at zero
            let inv: Vec<f64> = (0..k)
                .map(|j| match j + 1 == k && k > 1 {
                    true => 0.0,
                    false => 1.0 / g[j * k + j],
                })
                .collect();
            let rows = 3 * LANES + 5;
            let b: Vec<f64> = (0..rows * k).map(|_| rng.next_unit() - 0.3).collect();
            let w0: Vec<f64> = (0..rows * k).map(|_| rng.next_unit()).collect();
            let mut fast = w0.clone();
            sweep_rows(&mut fast, &b, &g, &inv, 3);
            let mut alone = w0.clone();
            for (wr, br) in alone.chunks_exact_mut(k).zip(b.chunks_exact(k)) {
                sweep_row(wr, br, &g, &inv, 3);
            }
            let same = fast
                .iter()
                .zip(&alone)
                .all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(same, "K = {k}: the lanes differ from the rows alone");
            assert_ne!(fast, w0, "K = {k}: the sweeps changed nothing");
            assert!(fast.contains(&0.0), "K = {k}: no coefficient clipped");
        }
    }
}
