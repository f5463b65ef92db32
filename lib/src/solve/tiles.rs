//! Tiles of aligned rows for blocked (GEMM) updates, in a fixed order.
//!
//! Solvers that multiply whole blocks (the Gram matrix, the subspace
//! iteration) collect aligned rows, in row order, into tiles of [`TILE_ROWS`]
//! rows aligned to global row indices, and update their accumulators one
//! tile at a time. Tiles do not depend on how the pass cut the data into
//! blocks, and each update is split over disjoint column panels of the
//! output, each computed by a sequential kernel, so the result is the same
//! bit for bit for any block size and any number of threads.

use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

/// Rows per tile: enough for GEMM kernels to run near peak.
pub const TILE_ROWS: usize = 256;
/// Columns of the output each parallel task owns.
const PANEL: usize = 32;

/// Collects aligned rows into tiles and hands full tiles to `flush`.
pub struct TileBuffer {
    cols: usize,
    rows: Vec<f64>,
    filled: usize,
}

impl TileBuffer {
    pub fn new(cols: usize) -> Self {
        TileBuffer {
            cols,
            rows: vec![0.0; TILE_ROWS * cols],
            filled: 0,
        }
    }

    /// A buffer already holding `pending` rows (from [`TileBuffer::pending`]
    /// of a checkpointed pass).
    pub fn resume(cols: usize, pending: &[f64]) -> Self {
        let mut tile = TileBuffer::new(cols);
        tile.push(pending, &mut |_| unreachable!("a pending tile is partial"));
        tile
    }

    /// The rows collected but not yet flushed.
    pub fn pending(&self) -> &[f64] {
        &self.rows[..self.filled * self.cols]
    }

    /// Appends `aligned` (whole rows), calling `flush` on every full tile.
    pub fn push(&mut self, mut aligned: &[f64], flush: &mut dyn FnMut(MatRef<'_, f64>)) {
        while !aligned.is_empty() {
            let take = (TILE_ROWS - self.filled).min(aligned.len() / self.cols);
            let n = take * self.cols;
            self.rows[self.filled * self.cols..self.filled * self.cols + n]
                .copy_from_slice(&aligned[..n]);
            self.filled += take;
            aligned = &aligned[n..];
            if self.filled == TILE_ROWS {
                self.finish(flush);
            }
        }
    }

    /// Flushes a partial last tile.
    pub fn finish(&mut self, flush: &mut dyn FnMut(MatRef<'_, f64>)) {
        if self.filled > 0 {
            flush(MatRef::from_row_major_slice(
                &self.rows[..self.filled * self.cols],
                self.filled,
                self.cols,
            ));
            self.filled = 0;
        }
    }
}

/// `dst += lhs^T rhs` for a column-major `dst` (`rows x cols` as a slice),
/// parallel over column panels of `dst`, each with a sequential kernel.
/// With `lower_only`, each panel only computes rows from its first column
/// down (the lower triangle of a symmetric result, plus the diagonal blocks).
pub fn add_transpose_product(
    dst: &mut [f64],
    rows: usize,
    lhs: MatRef<'_, f64>,
    rhs: MatRef<'_, f64>,
    lower_only: bool,
) {
    dst.par_chunks_mut(PANEL * rows)
        .enumerate()
        .for_each(|(p, panel)| {
            let c0 = p * PANEL;
            let width = panel.len() / rows;
            let r0 = if lower_only { c0 } else { 0 };
            let out = MatMut::from_column_major_slice_mut(panel, rows, width);
            let out = out.subrows_mut(r0, rows - r0);
            faer::linalg::matmul::matmul(
                out,
                Accum::Add,
                lhs.subcols(r0, rows - r0).transpose(),
                rhs.subcols(c0, width),
                1.0,
                Par::Seq,
            );
        });
}
