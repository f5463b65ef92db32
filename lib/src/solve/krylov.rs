//! Block Krylov iteration over the aligned means kept in memory
//! (`--solver krylov`): one pass over the input, whatever T.
//!
//! The pass aligns every row, as every solver does, and keeps R'' in f32
//! (a third of an RGB input). Products with G = R''^T R'' then run over that
//! copy, in memory, at about 4 K l flops per row and product (l = T +
//! oversampling), against the K^2 of a Gram matrix: for a 31 x 31 kernel
//! at T = 15, a tenth.
//!
//! The iteration is block Lanczos with full reorthogonalization. The basis
//! Q = [Q_0 | Q_1 | ...] is orthonormal, and every block's image W_i = G Q_i
//! is kept, so the Rayleigh quotient M = Q^T G Q = Q^T W costs no product.
//! Q_0 spans the top right singular vectors of a sample of rows (see
//! `start_block`); Q_{i+1} is W_i with
//! the basis projected out (twice) and the directions already in it dropped
//! (column-pivoted QR), so after s products the basis spans the Krylov space
//! of G of degree s - 1, which holds the top singular vectors far more
//! accurately than s steps of subspace iteration. Rayleigh–Ritz on M gives
//! the terms. The iteration stops under the subspace solver's rule (the
//! captured energy of the top T changes by less than `tolerance` times the
//! energy left out), when the space stops growing (then it is invariant and
//! the terms exact), at K columns, or after `max_passes` products.
//!
//! Each product sums fixed slabs of rows (the same for any thread count), a
//! slab tile by tile with sequential kernels, the slabs in row order, so the
//! result is the same bit for bit for any block size and thread count. The
//! copy in memory cannot be checkpointed cheaply, so the factorization is
//! one unit: a run interrupted during the products stops before the next
//! one, and its resume starts the factorization again (its checkpoint says
//! so) and reaches the same bits.

use std::sync::Mutex;

use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;
use serde_json::json;

use super::BlockOptions;
use super::rank1::start_vector;
use super::ritz::{self, Ritz};
use super::{AlignedOperator, Factors};
use crate::checkpoint::{Checkpointer, Loaded, Record};
use crate::error::{Error, Result};
use crate::stream::Step;

/// Row slabs a product is split into (a fixed number, so the sums are the
/// same for any thread count).
const SLABS: usize = 16;

/// Rows widened to f64 at a time in a product.
const TILE_ROWS: usize = 64;

/// A new direction whose norm, after the basis is projected out, is below
/// this fraction of the largest image's norm (the sigma^2 scale) is taken
/// to lie in the basis already: a little above the rounding of the two
/// projections (about 1e-15), so that directions down to sigma ~ 3e-7
/// sigma_1 are still refined (the rank floor zeroes terms below 1e-7).
const DROP: f64 = 1e-13;

/// Rows sampled for the start block, per column of the block.
const SAMPLE: usize = 8;

/// The block size l for `terms` terms of rows of `offsets` values.
fn block(offsets: usize, terms: usize, opts: &BlockOptions) -> usize {
    (terms + opts.oversampling).min(offsets).max(1)
}

/// Bytes of the aligned means kept in memory.
pub fn cache_bytes(rows: usize, offsets: usize) -> u64 {
    rows as u64 * offsets as u64 * 4
}

/// Bytes resident: the aligned means; the basis and its images (at most K
/// columns each), twice while a block is appended; the Rayleigh quotient,
/// its eigenvectors and the Ritz vectors; the start block's row sample and
/// its SVD; a new block's temporaries; and each slab's partial product and
/// widened tile (all slabs, whatever the number of threads, so that what
/// `auto` picks never depends on it).
pub fn resident_bytes(rows: usize, offsets: usize, terms: usize, opts: &BlockOptions) -> u64 {
    let k = offsets as u64;
    let l = block(offsets, terms, opts) as u64;
    let dim = (l * (opts.max_passes as u64 + 1)).min(k);
    let sample = (rows as u64).min(SAMPLE as u64 * l);
    cache_bytes(rows, offsets)
        + 4 * k * dim * 8
        + 5 * dim * dim * 8
        + (3 * sample * k + sample * sample) * 8
        + 6 * k * l * 8
        + SLABS as u64 * k * l * 8
        + SLABS as u64 * (TILE_ROWS as u64 * (k + l) * 8)
}

/// G q = A^T (A q) for the aligned means `cache` (rows x k, row-major).
fn apply(cache: &[f32], k: usize, q: MatRef<'_, f64>) -> Mat<f64> {
    let n = cache.len() / k;
    let b = q.ncols();
    let slab_rows = n.div_ceil(SLABS).max(1);
    let partials: Vec<Mat<f64>> = (0..SLABS)
        .into_par_iter()
        .map(|s| {
            let (start, end) = ((s * slab_rows).min(n), ((s + 1) * slab_rows).min(n));
            let mut w = Mat::<f64>::zeros(k, b);
            let mut tile = vec![0.0f64; TILE_ROWS.min(end - start) * k];
            let mut y = Mat::<f64>::zeros(TILE_ROWS, b);
            for t0 in (start..end).step_by(TILE_ROWS) {
                let m = TILE_ROWS.min(end - t0);
                let rows = &mut tile[..m * k];
                for (d, &x) in rows.iter_mut().zip(&cache[t0 * k..(t0 + m) * k]) {
                    *d = x as f64;
                }
                let a = MatRef::from_row_major_slice(rows, m, k);
                faer::linalg::matmul::matmul(
                    y.as_mut().subrows_mut(0, m),
                    Accum::Replace,
                    a,
                    q,
                    1.0,
                    Par::Seq,
                );
                faer::linalg::matmul::matmul(
                    w.as_mut(),
                    Accum::Add,
                    a.transpose(),
                    y.as_ref().subrows(0, m),
                    1.0,
                    Par::Seq,
                );
            }
            w
        })
        .collect();
    let mut sum = Mat::<f64>::zeros(k, b);
    for p in &partials {
        sum += p;
    }
    sum
}

/// `v` with the columns of the orthonormal `basis` projected out, twice
/// ("twice is enough" for orthogonality to working precision).
fn project_out(basis: MatRef<'_, f64>, v: &Mat<f64>) -> Mat<f64> {
    let mut r = v.clone();
    for _ in 0..2 {
        let c = basis.transpose() * &r;
        r -= basis * &c;
    }
    r
}

/// The next block: the directions of `images` (the newest block's images)
/// that are not in `basis`, orthonormal and orthogonal to it, at most
/// `room` of them (none when the Krylov space has stopped growing).
fn next_block(basis: MatRef<'_, f64>, images: MatRef<'_, f64>, room: usize) -> Mat<f64> {
    let k = basis.nrows();
    let scale = (0..images.ncols())
        .map(|j| images.col(j).norm_l2())
        .fold(0.0, f64::max);
    let r = project_out(basis, &images.to_owned());
    if scale == 0.0 || room == 0 {
        return Mat::zeros(k, 0);
    }
    let qr = r.col_piv_qr();
    let rf = qr.R();
    let rank = (0..rf.nrows().min(rf.ncols()))
        .take_while(|&i| rf[(i, i)].abs() > DROP * scale)
        .count()
        .min(room);
    if rank == 0 {
        return Mat::zeros(k, 0);
    }
    let q = qr.compute_thin_Q();
    let fresh = project_out(basis, &q.subcols(0, rank).to_owned());
    fresh.qr().compute_thin_Q()
}

/// The start block Q_0 (k x l, orthonormal): the top right singular
/// vectors of [`SAMPLE`] l rows spread evenly over the matrix (they lie in
/// its row space, so the first Rayleigh–Ritz step already captures most of
/// the energy: one product fewer than a random start on the benchmark
/// data), or, with fewer than l rows, the subspace solver's seeded start.
fn start_block(cache: &[f32], k: usize, l: usize, seed: u64) -> Result<Mat<f64>> {
    let n = cache.len() / k;
    let m = n.min(SAMPLE * l);
    if m < l {
        let start = Mat::<f64>::from_fn(k, l, {
            let cols: Vec<Vec<f64>> = (0..l).map(|j| start_vector(k, seed ^ 0x5EED, j)).collect();
            move |i, j| cols[j][i]
        });
        return Ok(start.qr().compute_thin_Q());
    }
    let sample = Mat::<f64>::from_fn(m, k, |i, d| cache[(i * n / m) * k + d] as f64);
    let svd = sample.thin_svd().map_err(|e| Error::Numeric {
        stage: "krylov start block",
        detail: format!("{e:?}"),
    })?;
    Ok(svd.V().subcols(0, l).to_owned())
}

/// `[a | b]`.
fn hcat(a: &Mat<f64>, b: &Mat<f64>) -> Mat<f64> {
    Mat::from_fn(a.nrows(), a.ncols() + b.ncols(), |i, j| {
        if j < a.ncols() {
            a[(i, j)]
        } else {
            b[(i, j - a.ncols())]
        }
    })
}

/// Runs the solver for `terms` terms. A checkpoint of stage `krylov`
/// (`resume`) only says that the factorization had started: it starts
/// again from the counts it records.
pub fn solve(
    op: &AlignedOperator<'_>,
    terms: usize,
    opts: &BlockOptions,
    ckpt: &Checkpointer,
    resume: Option<Loaded>,
) -> Result<Factors> {
    let (n, k) = (op.rows(), op.cols());
    let first_pass = match resume {
        Some(r) => r.pass_no_later_than("first_pass", op.passes())?,
        None => op.passes(),
    };
    let start_counts = op.counts();
    let record = || Record {
        stage: crate::checkpoint::Stage::Krylov,
        meta: json!({ "first_pass": first_pass }),
        arrays: Vec::new(),
    };
    let mut cache: Vec<f32> = Vec::new();
    cache.try_reserve_exact(n * k).map_err(|_| Error::Budget {
        budget: cache_bytes(n, k),
        needed: cache_bytes(n, k),
        what: "the aligned means of the krylov solver (could not allocate them)".into(),
    })?;
    // touched first by every thread at once, not by the fold's copy: on a
    // virtual machine that hands free memory back to its host, the first
    // touch of a page is the costly part of this copy (252 MB: 0.6-0.8 s
    // on one thread, 0.3 s on two; 0.02 s for memory touched before:
    // docs/benchmarks.md, "Fresh memory")
    cache.par_extend(rayon::iter::repeat_n(0.0f32, n * k));
    let mut frob2 = 0.0f64;
    op.progress().stage("krylov: aligning rows into memory");
    let chunk_rows = op.chunk_rows();
    // each chunk's rows of the copy, behind an uncontended lock (a pass
    // maps every chunk once), so the maps write them in parallel
    let slots: Vec<Mutex<&mut [f32]>> = cache.chunks_mut(chunk_rows * k).map(Mutex::new).collect();
    op.pass_from(
        0,
        |chunk| {
            let mut slot = slots[chunk.first_row / chunk_rows]
                .lock()
                .expect("a chunk's rows are written by its map alone");
            let mut f2 = 0.0f64;
            for (d, &x) in slot.iter_mut().zip(&chunk.aligned) {
                *d = x as f32;
                f2 += (*d as f64) * (*d as f64);
            }
            Ok(f2)
        },
        |step| match step {
            Step::Chunk(f2) => {
                frob2 += f2;
                Ok(())
            }
            Step::BlockEnd { .. } => ckpt.unit(start_counts, record),
        },
    )?;
    drop(slots);

    let l = block(k, terms, opts);
    let mut basis = start_block(&cache, k, l, opts.seed)?;
    op.progress().stage("krylov: products in memory");
    // a stop requested during the products ends the run before the next
    // one (each may take seconds on a large input); the resume redoes the
    // factorization from the last checkpoint of the aligning pass
    let product = |q: MatRef<'_, f64>| -> Result<Mat<f64>> {
        crate::pause::at("krylov", "product");
        ckpt.interrupted()?;
        Ok(apply(&cache, k, q))
    };
    let mut images = product(basis.as_ref())?;

    let mut newest = l;
    let mut products = 1;
    let mut prev_energy: Option<f64> = None;
    let (values, ritz, converged) = loop {
        let dim = basis.ncols();
        let q = basis.transpose() * &images;
        let m = Mat::<f64>::from_fn(dim, dim, |i, j| 0.5 * (q[(i, j)] + q[(j, i)]));
        let ritz = Ritz::of(&m, "krylov Rayleigh-Ritz")?;
        let energy = ritz.energy(terms);
        let settled = ritz::settled(prev_energy, energy, frob2, opts.tolerance);
        let fresh = if settled || products >= opts.max_passes || frob2 == 0.0 {
            Mat::zeros(k, 0)
        } else {
            next_block(
                basis.as_ref(),
                images.subcols(dim - newest, newest),
                (k - dim).min(l),
            )
        };
        if fresh.ncols() == 0 {
            let top = terms.min(dim);
            let exhausted = !settled && products < opts.max_passes;
            break (
                ritz.values[..top].to_vec(),
                &basis * ritz.top(top),
                settled || exhausted || frob2 == 0.0,
            );
        }
        prev_energy = Some(energy);
        let fresh_images = product(fresh.as_ref())?;
        products += 1;
        newest = fresh.ncols();
        basis = hcat(&basis, &fresh);
        images = hcat(&images, &fresh_images);
    };
    drop(cache);
    Ok(ritz::factors(
        "krylov",
        terms,
        n,
        &values,
        &ritz,
        (products, converged),
        (op.passes() - first_pass, frob2),
        opts,
    ))
}
