//! `decode`: a model back into an Rd dataset, streamed.

use std::path::Path;

use crate::progress::Progress;
use rayon::prelude::*;

use crate::dataset::{RowSource, Shape};
use crate::error::Result;
use crate::model::Representation;
use crate::npy_out::write_npy;

/// Rows reconstructed by one call: a multiple of the exit terms' group.
const ROWS_TOGETHER: usize = 4 * crate::model::exit::GROUP;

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
        // runs of ROWS_TOGETHER rows (a model may share work between
        // neighbouring rows), in parallel
        let len = self.0.shape().row_len();
        out.par_chunks_mut(len * ROWS_TOGETHER)
            .enumerate()
            .for_each_init(
                || self.0.scratch(),
                |scratch, (i, rows)| {
                    self.0
                        .reconstruct_rows(first + i * ROWS_TOGETHER, scratch, rows)
                },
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
