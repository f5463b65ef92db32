//! `decode`: a model back into an Rd dataset, streamed.

use std::path::Path;

use crate::progress::Progress;
use rayon::prelude::*;

use crate::dataset::{RowSource, Shape};
use crate::error::Result;
use crate::model::Representation;
use crate::npy_out::write_npy;

/// A model seen as a source of rows: rows are reconstructed on demand, in
/// parallel, so that anything that reads datasets can read a model.
pub struct ModelRows<'a, M: Representation>(pub &'a M);

impl<M: Representation> RowSource for ModelRows<'_, M> {
    fn shape(&self) -> Shape {
        self.0.shape()
    }
    fn name(&self) -> String {
        "<decoded model>".into()
    }
    fn read_rows(&self, first: usize, out: &mut [f32]) -> Result<()> {
        let shape = self.0.shape();
        out.par_chunks_mut(shape.row_len())
            .enumerate()
            .for_each_init(
                || self.0.scratch(),
                |scratch, (i, row)| self.0.reconstruct_row(first + i, scratch, row),
            );
        Ok(())
    }
}

/// Writes the decoded dataset to `path`; returns the bytes written.
pub fn decode<M: Representation>(
    model: &M,
    path: &Path,
    overwrite: bool,
    mem_budget: u64,
    progress: &dyn Progress,
) -> Result<u64> {
    progress.stage("decode");
    write_npy(
        path,
        &ModelRows(model),
        overwrite,
        mem_budget,
        model.resident_bytes(),
        progress,
    )
}
