//! Writing datasets: any [`RowSource`] streamed into a float32 `.npy` file,
//! row block by row block, atomically (see [`crate::output`]). Apart from
//! [`crate::dataset`] (which only reads) because writing streams through
//! [`crate::stream`], which reads datasets.

use std::path::Path;

use crate::dataset::{MemoryDataset, RowSource, npy};
use crate::error::{Error, Result};
use crate::progress::Progress;
use crate::stream::{BlockPlan, run_pass};

/// Streams every row of `source` into `path`; `budget` covers the block
/// buffers plus `resident` bytes the caller keeps (e.g. the model a decode
/// reconstructs from).
pub fn write_npy(
    path: &Path,
    source: &dyn RowSource,
    overwrite: bool,
    budget: u64,
    resident: u64,
    progress: &dyn Progress,
) -> Result<u64> {
    let shape = source.shape();
    // each row is held once more as bytes on its way to the file
    let row_bytes = shape.row_len() as u64 * 4;
    let plan = BlockPlan::within(
        &shape,
        budget,
        resident,
        "the rows being written",
        row_bytes,
    )?;
    let header_len = npy::write_header_f32(&shape).len() as u64;
    let size = shape
        .f32_bytes()
        .checked_add(header_len)
        .ok_or_else(|| Error::io(path, std::io::Error::other("its size overflows 64 bits")))?;
    crate::output::check_destination(path, overwrite)?;
    crate::output::check_room(path, size)?;
    let row_len = shape.row_len();
    let mut written = 0u64;
    crate::output::write_atomic(path, overwrite, |w| {
        let io = |e| Error::io(path, e);
        let header = npy::write_header_f32(&shape);
        w.write_all(&header).map_err(io)?;
        written += header.len() as u64;
        run_pass(
            source,
            &plan,
            progress,
            |chunk| {
                // every value written is one a dataset may hold (finite,
                // within ±2^120: the file reads back): a source that
                // computes another (a forged model) is refused, naming where
                let holdable = |v: &f32| v.is_finite() && v.abs() <= crate::dataset::MAX_VALUE;
                if let Some(i) = chunk.data.iter().position(|v| !holdable(v)) {
                    let (row, within) = (i / row_len, i % row_len);
                    let (iy, ix) = shape.row_coords(chunk.first_row + row);
                    return Err(Error::io(
                        path,
                        std::io::Error::other(format!(
                            "{} computes {:e} at light ({iy}, {ix}), offset {} of its window, \
                             channel {}, beyond what a dataset holds (finite, within ±2^120): \
                             nothing is written",
                            source.name(),
                            chunk.data[i],
                            within / shape.c as usize,
                            within % shape.c as usize
                        )),
                    ));
                }
                Ok(chunk
                    .data
                    .iter()
                    .flat_map(|v| v.to_le_bytes())
                    .collect::<Vec<u8>>())
            },
            |bytes| {
                written += bytes.len() as u64;
                w.write_all(&bytes).map_err(io)
            },
        )?;
        Ok(())
    })?;
    Ok(written)
}

impl MemoryDataset {
    /// Writes the dataset as a `.npy` file (atomically).
    pub fn save(&self, path: &Path, overwrite: bool) -> Result<()> {
        write_npy(
            path,
            self,
            overwrite,
            crate::budget::DEFAULT_BUDGET,
            0,
            &crate::progress::Quiet,
        )
        .map(|_| ())
    }
}
