//! Small numeric kernels shared by the stages: reductions with four
//! independent f64 accumulators. A plain `iter().sum()` of f64 cannot be
//! vectorized (the compiler may not reassociate); four fixed lanes, combined
//! in a fixed order, vectorize and stay deterministic.

/// a . b in f64.
#[inline]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut tail = 0.0;
    for (x, y) in ra.iter().zip(rb) {
        tail += x * y;
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// ||a||^2 in f64.
#[inline]
pub fn sum_sq(a: &[f64]) -> f64 {
    dot(a, a)
}

/// y += alpha x.
#[inline]
pub fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

/// ||v||.
#[inline]
pub fn norm(v: &[f64]) -> f64 {
    sum_sq(v).sqrt()
}

/// A row stride of at least `n` elements of `size` bytes for arrays whose
/// rows are read side by side (one term of many at a time): rows a
/// multiple of 4 KiB apart fall in the same sets of an 8-way L1 cache, so
/// sixteen of them evict each other on every access; this stride puts
/// consecutive rows 64 bytes (one cache line) further along the sets.
pub fn spread_stride(n: usize, size: usize) -> usize {
    let page = 4096 / size;
    n.div_ceil(page) * page + 64 / size
}

/// The clone that the runtime dispatch of the per-row kernels (the
/// functions marked `multiversion` with these same targets: the colour
/// fit's QR, mean reconstruction, colour evaluation, exit terms and the
/// exit fit's scatter, error sums, channel means) takes on this CPU: `avx512`, `avx2+fma` or `baseline` (plain
/// x86-64, SSE2). Every clone performs the same operations in the same
/// order, so their results are the same bits (tests/portable.rs runs the
/// baseline under an emulated CPU without AVX).
pub fn dispatched() -> &'static str {
    ["avx512", "avx2+fma", "baseline"][clone_index()]
}

/// The index of the clone taken, in [`dispatched`]'s order (an index: the
/// macro cannot return a `&'static` value).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn clone_index() -> usize {
    multiversion::target::match_target! {
        "x86_64+avx512f+avx512vl+avx2+fma" => 0,
        "x86_64+avx2+fma" => 1,
        _ => 2,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dot_matches_a_plain_sum() {
        let a: Vec<f64> = (0..37).map(|i| i as f64 * 0.5 - 3.0).collect();
        let b: Vec<f64> = (0..37).map(|i| (i as f64).sin()).collect();
        let plain: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        assert!((dot(&a, &b) - plain).abs() < 1e-12);
    }
}
