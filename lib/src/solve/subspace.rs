//! Randomized block subspace iteration (`--solver subspace`), after Halko,
//! Martinsson and Tropp (2011), for rows too wide for a K x K Gram matrix.
//!
//! A block Z of l = T + `oversampling` orthonormal columns (K x l, seeded
//! Gaussian-like start) is refined by passes: each pass computes Y = A Z row
//! by row, and accumulates W = A^T Y = A^T A Z and M = Y^T Y = Z^T A^T A Z.
//! Rayleigh–Ritz on M gives the current top-T approximations (eigenvalues
//! lambda_j ~ sigma_j^2, vectors H = Z V); the next block is orth(W) (faer
//! QR). It stops when the captured energy sum_{j<=T} lambda_j changes by
//! less than `tolerance` times the energy it leaves out (the factorization
//! error squared), after at least two passes, or at `max_passes`. Memory is
//! O(K l), never O(K^2).

use super::BlockOptions;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use rayon::prelude::*;

use std::borrow::Cow;

use serde_json::json;

use super::rank1::start_vector;
use super::ritz::{self, Ritz};
use super::tiles::TileBuffer;
use super::{AlignedOperator, Factors};
use crate::checkpoint::{Array, Checkpointer, Loaded, Record};
use crate::error::Result;
use crate::stream::Step;

/// Bytes resident for `offsets` columns and `terms` terms.
pub fn resident_bytes(offsets: usize, terms: usize, opts: &BlockOptions) -> u64 {
    let l = (terms + opts.oversampling) as u64;
    let tile = super::tiles::TILE_ROWS as u64;
    (offsets as u64) * l * 8 * 4 + l * l * 8 * 4 + tile * (offsets as u64 + l) * 8
}

fn orthonormalize(m: &Mat<f64>) -> Mat<f64> {
    m.qr().compute_thin_Q()
}

/// Where the iteration stands: the block Z being multiplied.
struct State {
    first_pass: usize,
    /// Passes of this solver, the one in progress included.
    pass: usize,
    prev_energy: Option<f64>,
    z: Mat<f64>,
}

/// The partial sums of the pass in progress, up to `next_row`.
struct PassSums {
    next_row: usize,
    /// W = A^T A Z so far, row-major K x l.
    w: Vec<f64>,
    m: Mat<f64>,
    frob2: f64,
    tile: TileBuffer,
}

impl PassSums {
    fn new(k: usize, l: usize) -> Self {
        PassSums {
            next_row: 0,
            w: vec![0.0; k * l],
            m: Mat::zeros(l, l),
            frob2: 0.0,
            tile: TileBuffer::new(k),
        }
    }
}

fn col_major(m: &Mat<f64>) -> Vec<f64> {
    (0..m.ncols())
        .flat_map(|j| (0..m.nrows()).map(move |i| m[(i, j)]))
        .collect()
}

impl State {
    fn record<'a>(&'a self, s: &'a PassSums) -> Record<'a> {
        let k = self.z.nrows();
        Record {
            stage: crate::checkpoint::Stage::Subspace,
            meta: json!({
                "first_pass": self.first_pass,
                "pass": self.pass,
                "prev_energy": self.prev_energy,
                "next_row": s.next_row,
                "frob2": s.frob2,
                "pending_rows": s.tile.pending().len() / k,
            }),
            arrays: vec![
                ("z", Array::F64(Cow::Owned(col_major(&self.z)))),
                ("w", Array::F64(Cow::Borrowed(&s.w))),
                ("m", Array::F64(Cow::Owned(col_major(&s.m)))),
                ("tile", Array::F64(Cow::Borrowed(s.tile.pending()))),
            ],
        }
    }

    fn load(
        mut r: Loaded,
        op: &AlignedOperator<'_>,
        l: usize,
        max_passes: usize,
    ) -> Result<(Self, PassSums)> {
        let k = op.cols();
        let pass: usize = r.meta("pass")?;
        if pass > max_passes {
            return Err(r.invalid(format!(
                "subspace pass {pass} of a fit of at most {max_passes}"
            )));
        }
        let next_row = r.row("next_row", op.rows(), op.chunk_rows())?;
        let pending: usize = r.meta("pending_rows")?;
        if pending > super::tiles::TILE_ROWS || pending > next_row {
            return Err(r.invalid(format!("{pending} pending rows cannot fill a tile")));
        }
        let z = r.f64s("z", k * l)?;
        let m = r.f64s("m", l * l)?;
        let state = State {
            first_pass: r.pass_no_later_than("first_pass", op.passes())?,
            pass,
            prev_energy: r.meta("prev_energy")?,
            z: Mat::from_fn(k, l, |i, j| z[j * k + i]),
        };
        let sums = PassSums {
            next_row,
            w: r.f64s("w", k * l)?,
            m: Mat::from_fn(l, l, |i, j| m[j * l + i]),
            frob2: r.meta("frob2")?,
            tile: TileBuffer::resume(k, &r.f64s("tile", pending * k)?),
        };
        Ok((state, sums))
    }
}

/// Rows of Y, and of W, each parallel task computes.
const PANEL_ROWS: usize = 64;

/// Adds one tile's contribution to W and M.
fn flush(w: &mut [f64], m: &mut Mat<f64>, z: MatRef<'_, f64>, t: MatRef<'_, f64>) {
    let (n, l) = (t.nrows(), z.ncols());
    // Y = T Z, by fixed panels of rows (the same split for any thread count)
    let mut y_rows = vec![0.0f64; n * l];
    y_rows
        .par_chunks_mut(PANEL_ROWS * l)
        .enumerate()
        .for_each(|(p, panel)| {
            let rows = panel.len() / l;
            faer::linalg::matmul::matmul(
                MatMut::from_row_major_slice_mut(panel, rows, l),
                Accum::Replace,
                t.subrows(p * PANEL_ROWS, rows),
                z,
                1.0,
                Par::Seq,
            );
        });
    let y = MatRef::from_row_major_slice(&y_rows, n, l);
    w.par_chunks_mut(PANEL_ROWS * l)
        .enumerate()
        .for_each(|(p, panel)| {
            let rows = panel.len() / l;
            let out = MatMut::from_row_major_slice_mut(panel, rows, l);
            faer::linalg::matmul::matmul(
                out,
                Accum::Add,
                t.subcols(p * PANEL_ROWS, rows).transpose(),
                y,
                1.0,
                Par::Seq,
            );
        });
    faer::linalg::matmul::matmul(m.as_mut(), Accum::Add, y.transpose(), y, 1.0, Par::Seq);
}

/// Runs the solver for `terms` terms, checkpointing through `ckpt`, from
/// the state `resume` if given (a record of stage `subspace`).
pub fn solve(
    op: &AlignedOperator<'_>,
    terms: usize,
    opts: &BlockOptions,
    ckpt: &Checkpointer,
    resume: Option<Loaded>,
) -> Result<Factors> {
    let k = op.cols();
    let l = (terms + opts.oversampling).min(k).max(1);
    let (mut st, mut sums) = match resume {
        Some(r) => State::load(r, op, l, opts.max_passes)?,
        None => {
            let start = Mat::<f64>::from_fn(k, l, {
                let cols: Vec<Vec<f64>> = (0..l)
                    .map(|j| start_vector(k, opts.seed ^ 0x5EED, j))
                    .collect();
                move |i, j| cols[j][i]
            });
            let state = State {
                first_pass: op.passes(),
                pass: 1,
                prev_energy: None,
                z: orthonormalize(&start),
            };
            (state, PassSums::new(k, l))
        }
    };
    let (values, ritz, frob2, converged) = loop {
        op.progress().stage(&format!("subspace pass {}", st.pass));
        let zr = st.z.as_ref();
        op.pass_from(
            sums.next_row,
            |chunk| {
                let f2: f64 = chunk.aligned.iter().map(|x| x * x).sum();
                Ok((chunk.aligned, f2))
            },
            |step| match step {
                Step::Chunk((aligned, f2)) => {
                    sums.frob2 += f2;
                    let PassSums { w, m, tile, .. } = &mut sums;
                    tile.push(&aligned, &mut |t| flush(w, m, zr, t));
                    Ok(())
                }
                Step::BlockEnd { next_row } => {
                    sums.next_row = next_row;
                    ckpt.unit(op.counts(), || st.record(&sums))
                }
            },
        )?;
        let PassSums {
            mut w,
            mut m,
            frob2,
            mut tile,
            ..
        } = std::mem::replace(&mut sums, PassSums::new(k, l));
        tile.finish(&mut |t| flush(&mut w, &mut m, zr, t));
        let pairs = Ritz::of(&m, "subspace Rayleigh-Ritz")?;
        let energy = pairs.energy(terms);
        let settled = st.pass >= 2 && ritz::settled(st.prev_energy, energy, frob2, opts.tolerance);
        if settled || st.pass >= opts.max_passes || frob2 == 0.0 {
            // Ritz vectors for the largest values first
            let mut ritz = Mat::<f64>::zeros(k, l);
            faer::linalg::matmul::matmul(
                ritz.as_mut(),
                Accum::Replace,
                st.z.as_ref(),
                pairs.top(l).as_ref(),
                1.0,
                Par::Seq,
            );
            break (pairs.values, ritz, frob2, settled || frob2 == 0.0);
        }
        st.prev_energy = Some(energy);
        let w_mat = Mat::<f64>::from_fn(k, l, |i, j| w[i * l + j]);
        st.z = orthonormalize(&w_mat);
        st.pass += 1;
    };
    Ok(ritz::factors(
        "subspace",
        terms,
        op.rows(),
        &values,
        &ritz,
        (st.pass, converged),
        (op.passes() - st.first_pass, frob2),
        opts,
    ))
}
