//! The Gram matrix of a row's colour design [phi_0(t) .. phi_{np-1}(t) |
//! Y] without its columns: Chebyshev polynomials multiply as phi_i phi_j
//! = (phi_{i+j} + phi_{|i-j|}) / 2, so the design's own block is read off
//! the 2np - 1 moments sum_k phi_n(t_k), and the design-target block is
//! np sums per channel. One sweep of the offsets for the moments and one
//! per channel, each with its sums in registers where the CPU has enough
//! of them, against one dot product per entry over columns built first:
//! at the sweep's P = 7 and RGB, 15 + 24 + 3 sums of the 63 dot
//! products, and no design column written or read back.
//!
//! Each sum runs in [`LANES`] fixed lanes (offset k into lane k mod
//! LANES) added pairwise in a fixed order, and the polynomials come from
//! the recursion as `RowFitter`'s QR builds them (t = 2x - 1, phi_n =
//! (2t) phi_{n-1} - phi_{n-2}), multiplies and adds apart: the same bits
//! on any CPU and at any vector width.

use multiversion::multiversion;

/// The fixed lanes each sum runs in.
pub const LANES: usize = 8;

/// The Gram matrix (cols x cols, row-major, cols = np + c) of the
/// Chebyshev design of `x` beside `targets` (K x c, row-major) into
/// `out`; of the products of two different target columns none is made
/// (the factor reads none), and they are left NaN. `column` is scratch
/// (the target channels, each contiguous). Compiled for wide registers where the
/// CPU has them: the same operations.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
pub fn design_gram(
    x: &[f64],
    targets: &[f64],
    (np, c): (usize, usize),
    column: &mut Vec<f64>,
    out: &mut [f64],
) {
    let cols = np + c;
    debug_assert_eq!(targets.len(), x.len() * c);
    debug_assert_eq!(out.len(), cols * cols);
    let mut m = [0.0f64; 2 * MOST_DESIGN - 1];
    let moments = &mut m[..2 * np - 1];
    chebyshev_moments(x, moments);
    for i in 0..np {
        for j in i..np {
            let v = (moments[i + j] + moments[j - i]) * 0.5;
            out[i * cols + j] = v;
            out[j * cols + i] = v;
        }
    }
    if c == 0 {
        return;
    }
    let k = x.len();
    column.resize(k * c, 0.0);
    split_channels(targets, c, column);
    let mut d = [0.0f64; MOST_DESIGN];
    for ch in 0..c {
        let norm2 = target_sums(x, &column[ch * k..(ch + 1) * k], &mut d[..np]);
        let j = np + ch;
        for (i, &v) in d[..np].iter().enumerate() {
            out[i * cols + j] = v;
            out[j * cols + i] = v;
        }
        for l in np..cols {
            out[j * cols + l] = f64::NAN;
        }
        out[j * cols + j] = norm2;
    }
}

/// `targets` (K x c, row-major) as c contiguous columns of K in `out`,
/// in one sweep (the common channel counts with fixed-size pixels).
#[inline(always)]
fn split_channels(targets: &[f64], c: usize, out: &mut [f64]) {
    match c {
        1 => out.copy_from_slice(targets),
        2 => split_n::<2>(targets, out),
        3 => split_n::<3>(targets, out),
        4 => split_n::<4>(targets, out),
        _ => {
            let k = out.len() / c.max(1);
            for (i, px) in targets.chunks_exact(c).enumerate() {
                for (ch, &v) in px.iter().enumerate() {
                    out[ch * k + i] = v;
                }
            }
        }
    }
}

#[inline(always)]
fn split_n<const C: usize>(targets: &[f64], out: &mut [f64]) {
    let (pixels, _) = targets.as_chunks::<C>();
    let k = pixels.len();
    let columns: [&mut [f64]; C] = {
        let mut rest = &mut out[..C * k];
        std::array::from_fn(|_| {
            let (column, tail) = std::mem::take(&mut rest).split_at_mut(k);
            rest = tail;
            column
        })
    };
    for (i, px) in pixels.iter().enumerate() {
        for ch in 0..C {
            columns[ch][i] = px[ch];
        }
    }
}

/// The most design columns (np) a Gram matrix here holds (`gram.rs`
/// sends no wider design here: it checks its own limit against this one).
pub const MOST_DESIGN: usize = 16;

/// `out[n]` = sum_k phi_n(2 x_k - 1), for n below `out.len()`.
#[inline(always)]
fn chebyshev_moments(x: &[f64], out: &mut [f64]) {
    // the common counts with their sums in registers
    match out.len() {
        1 => moments_n::<1>(x, out),
        3 => moments_n::<3>(x, out),
        5 => moments_n::<5>(x, out),
        7 => moments_n::<7>(x, out),
        9 => moments_n::<9>(x, out),
        11 => moments_n::<11>(x, out),
        13 => moments_n::<13>(x, out),
        15 => moments_n::<15>(x, out),
        _ => moments_n::<{ 2 * MOST_DESIGN - 1 }>(x, out),
    }
}

/// The moments into `out`, their sums in an array of `N` (`out.len()`
/// of them used): N = `out.len()` keeps them in registers, a larger N
/// serves any count (the same sums either way).
#[inline(always)]
fn moments_n<const N: usize>(x: &[f64], out: &mut [f64]) {
    let mut all = [[0.0f64; LANES]; N];
    let acc = &mut all[..out.len()];
    let (head, tail) = x.as_chunks::<LANES>();
    for xs in head {
        add_moments(xs, acc, LANES);
    }
    if !tail.is_empty() {
        let mut xs = [0.0f64; LANES];
        xs[..tail.len()].copy_from_slice(tail);
        add_moments(&xs, acc, tail.len());
    }
    for (o, a) in out.iter_mut().zip(acc.iter()) {
        *o = reduce(a);
    }
}

/// phi_n of the first `live` of `xs` added into lane l of `acc[n]` (lanes
/// past `live` untouched: a short tail adds nothing there).
#[inline(always)]
fn add_moments(xs: &[f64; LANES], acc: &mut [[f64; LANES]], live: usize) {
    let n = acc.len();
    let mut t = [0.0f64; LANES];
    for l in 0..LANES {
        t[l] = 2.0 * xs[l] - 1.0;
    }
    let (mut prev2, mut prev) = ([1.0f64; LANES], t);
    for l in 0..live {
        acc[0][l] += 1.0;
    }
    if n > 1 {
        for l in 0..live {
            acc[1][l] += t[l];
        }
    }
    for a in acc.iter_mut().skip(2) {
        let mut next = [0.0f64; LANES];
        for l in 0..LANES {
            next[l] = 2.0 * t[l] * prev[l] - prev2[l];
        }
        for l in 0..live {
            a[l] += next[l];
        }
        (prev2, prev) = (prev, next);
    }
}

/// `out[i]` = sum_k phi_i(2 x_k - 1) y_k for i below `out.len()`, and
/// returns sum_k y_k^2.
#[inline(always)]
fn target_sums(x: &[f64], y: &[f64], out: &mut [f64]) -> f64 {
    match out.len() {
        1 => target_sums_n::<1>(x, y, out),
        2 => target_sums_n::<2>(x, y, out),
        3 => target_sums_n::<3>(x, y, out),
        4 => target_sums_n::<4>(x, y, out),
        5 => target_sums_n::<5>(x, y, out),
        6 => target_sums_n::<6>(x, y, out),
        7 => target_sums_n::<7>(x, y, out),
        8 => target_sums_n::<8>(x, y, out),
        _ => target_sums_n::<MOST_DESIGN>(x, y, out),
    }
}

/// The target sums into `out` and sum y^2, their sums in an array of
/// `N` (`out.len()` of them used), as [`moments_n`]'s.
#[inline(always)]
fn target_sums_n<const N: usize>(x: &[f64], y: &[f64], out: &mut [f64]) -> f64 {
    let mut all = [[0.0f64; LANES]; N];
    let acc = &mut all[..out.len()];
    let mut sq = [0.0f64; LANES];
    let (xh, xt) = x.as_chunks::<LANES>();
    let (yh, yt) = y.as_chunks::<LANES>();
    for (xs, ys) in xh.iter().zip(yh) {
        add_target(xs, ys, acc, &mut sq, LANES);
    }
    if !xt.is_empty() {
        let (mut xs, mut ys) = ([0.0f64; LANES], [0.0f64; LANES]);
        xs[..xt.len()].copy_from_slice(xt);
        ys[..yt.len()].copy_from_slice(yt);
        add_target(&xs, &ys, acc, &mut sq, xt.len());
    }
    for (o, a) in out.iter_mut().zip(acc.iter()) {
        *o = reduce(a);
    }
    reduce(&sq)
}

/// phi_i(t) y of the first `live` lanes into `acc[i]`, y^2 into `sq`.
#[inline(always)]
fn add_target(
    xs: &[f64; LANES],
    ys: &[f64; LANES],
    acc: &mut [[f64; LANES]],
    sq: &mut [f64; LANES],
    live: usize,
) {
    let n = acc.len();
    let mut t = [0.0f64; LANES];
    for l in 0..LANES {
        t[l] = 2.0 * xs[l] - 1.0;
    }
    for l in 0..live {
        sq[l] += ys[l] * ys[l];
        acc[0][l] += ys[l];
    }
    if n > 1 {
        for l in 0..live {
            acc[1][l] += t[l] * ys[l];
        }
    }
    let (mut prev2, mut prev) = ([1.0f64; LANES], t);
    for a in acc.iter_mut().skip(2) {
        let mut next = [0.0f64; LANES];
        for l in 0..LANES {
            next[l] = 2.0 * t[l] * prev[l] - prev2[l];
        }
        for l in 0..live {
            a[l] += next[l] * ys[l];
        }
        (prev2, prev) = (prev, next);
    }
}

/// The lanes of one sum added pairwise, in a fixed order.
#[inline(always)]
fn reduce(a: &[f64; LANES]) -> f64 {
    let mut v = *a;
    let mut width = LANES;
    while width > 1 {
        width /= 2;
        for l in 0..width {
            v[l] += v[l + width];
        }
    }
    v[0]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The design's columns by the recursion and every entry as a plain
    /// dot product of two of them, in f64 with the sum in order.
    fn by_columns(x: &[f64], targets: &[f64], np: usize, c: usize) -> Vec<f64> {
        let k = x.len();
        let mut columns: Vec<Vec<f64>> = Vec::new();
        for p in 0..np {
            let col: Vec<f64> = (0..k)
                .map(|i| {
                    let t = 2.0 * x[i] - 1.0;
                    match p {
                        0 => 1.0,
                        1 => t,
                        _ => 2.0 * t * columns[p - 1][i] - columns[p - 2][i],
                    }
                })
                .collect();
            columns.push(col);
        }
        for ch in 0..c {
            columns.push((0..k).map(|i| targets[i * c + ch]).collect());
        }
        let cols = np + c;
        let mut g = vec![0.0; cols * cols];
        for j in 0..cols {
            for l in 0..cols {
                g[j * cols + l] = (0..k).map(|i| columns[j][i] * columns[l][i]).sum();
            }
        }
        g
    }

    #[test]
    fn the_moments_give_the_columns_dot_products() {
        let mut rng = crate::rng::SplitMix64(21);
        let mut column = Vec::new();
        // the sweep's shape, the default's, odd tails, a count past the
        // registered ones, t beyond [-1, 1] (a reconstruction can leave it)
        for (k, np, c, spread) in [
            (961, 8, 3, 1.0),
            (961, 3, 3, 1.0),
            (225, 5, 1, 1.0),
            (13, 2, 4, 1.0),
            (7, 1, 2, 1.0),
            (300, 12, 2, 1.0),
            (500, 6, 3, 1.6),
        ] {
            let x: Vec<f64> = (0..k)
                .map(|_| (rng.next_unit() - 0.5) * spread + 0.5)
                .collect();
            let targets: Vec<f64> = (0..k * c).map(|_| rng.next_unit() * 0.2).collect();
            let cols = np + c;
            let mut out = vec![0.0; cols * cols];
            design_gram(&x, &targets, (np, c), &mut column, &mut out);
            let want = by_columns(&x, &targets, np, c);
            for j in 0..cols {
                for l in 0..cols {
                    let (got, w) = (out[j * cols + l], want[j * cols + l]);
                    if j >= np && l >= np && j != l {
                        assert!(got.is_nan(), "({j}, {l}) made: {got}");
                        continue;
                    }
                    // each entry against its own terms' size: sums of k
                    // products of values of about that size
                    let scale = (want[j * cols + j] * want[l * cols + l]).sqrt().max(1e-300);
                    assert!(
                        (got - w).abs() <= 1e-12 * scale,
                        "K {k}, np {np}, c {c}, entry ({j}, {l}): {got} vs {w}"
                    );
                }
            }
        }
    }

    #[test]
    fn a_registered_count_and_the_general_loop_give_the_same_bits() {
        let mut rng = crate::rng::SplitMix64(5);
        let x: Vec<f64> = (0..203).map(|_| rng.next_unit()).collect();
        let y: Vec<f64> = (0..203).map(|_| rng.next_unit() - 0.5).collect();
        let (mut a, mut b) = ([0.0; 7], [0.0; 7]);
        moments_n::<7>(&x, &mut a);
        moments_n::<{ 2 * MOST_DESIGN - 1 }>(&x, &mut b);
        assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits));
        let (mut a, mut b) = ([0.0; 5], [0.0; 5]);
        let (sa, sb) = (
            target_sums_n::<5>(&x, &y, &mut a),
            target_sums_n::<MOST_DESIGN>(&x, &y, &mut b),
        );
        assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits));
        assert_eq!(sa.to_bits(), sb.to_bits());
    }
}
