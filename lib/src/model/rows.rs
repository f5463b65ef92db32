//! A model's rows as the readers reconstruct them: the paper's model, its
//! exit terms, and a correction layer's blocks, one row or many at a time
//! (the same bits either way).

use super::Model;
use super::reconstruct::{RowScratch, colour_row};

impl Model {
    /// Reconstructs row `row` (iy * W + ix) into `out` (`[dy][dx][c]`).
    pub fn reconstruct_row(&self, row: usize, scratch: &mut RowScratch, out: &mut [f32]) {
        let whole = self.correction.as_ref().is_some_and(|c| c.gives_whole(row));
        if !whole {
            self.paper_row(row, scratch, out);
            if let Some(e) = &self.exit {
                e.add_to_row(row, out);
            }
        }
        if let Some(c) = &self.correction {
            c.add_to_rows(row, out, &mut scratch.corr, &|r, o| self.model_row(r, o));
        }
    }

    /// Row `row` of the model beneath a correction layer: the Tucker terms
    /// and the exit terms.
    pub(super) fn model_row(&self, row: usize, out: &mut [f32]) {
        self.paper_row(row, &mut self.scratch(), out);
        if let Some(e) = &self.exit {
            e.add_to_row(row, out);
        }
    }

    /// Reconstructs consecutive rows `first..` into `out`, one row after
    /// another: the bits of [`Model::reconstruct_row`] on each, with the
    /// exit terms added to several rows at once
    /// ([`ExitTerms::add_to_rows`](super::ExitTerms::add_to_rows)).
    ///
    /// Under a correction layer, the rows of a block that the layer gives
    /// whole (predicted from the block's own rows) skip the model: the
    /// block computes the few model rows it needs itself.
    pub fn reconstruct_rows(&self, first: usize, scratch: &mut RowScratch, out: &mut [f32]) {
        let len = self.shape().row_len();
        let rows = out.len() / len;
        let mut at = 0;
        while at < rows {
            let row = first + at;
            // rows of one block (or all of them without a layer)
            let end = match &self.correction {
                Some(c) => (c.block_end(row) - first).min(rows),
                None => rows,
            };
            let part = &mut out[at * len..end * len];
            if !self.correction.as_ref().is_some_and(|c| c.gives_whole(row)) {
                for (i, r) in part.chunks_exact_mut(len).enumerate() {
                    self.paper_row(row + i, scratch, r);
                }
                if let Some(e) = &self.exit {
                    e.add_to_rows(row, part);
                }
            }
            if let Some(c) = &self.correction {
                c.add_to_rows(row, part, &mut scratch.corr, &|r, o| self.model_row(r, o));
            }
            at = end;
        }
    }

    /// Row `row` of the paper's model: the Tucker mean and the colour
    /// polynomials, without exit terms.
    pub(super) fn paper_row(&self, row: usize, scratch: &mut RowScratch, out: &mut [f32]) {
        let t = self.header.terms;
        let c = self.shape().channels();
        let np = self.header.degree + 1;
        self.terms
            .mean_row(&self.f[row * t..(row + 1) * t], &mut scratch.mean);
        colour_row(
            &self.aligner,
            self.row_align(row),
            &self.beta[row * c * np..(row + 1) * c * np],
            c,
            scratch,
            out,
        );
    }
}
