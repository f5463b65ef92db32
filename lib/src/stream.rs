//! Streaming row blocks: one reader thread, bounded buffers, parallel chunks.
//!
//! A *pass* reads every row of a [`RowSource`] once, in order. A reader thread
//! copies row blocks into a small pool of buffers (read-ahead hints before,
//! page release after), and hands them to the caller's thread over a bounded
//! crossbeam channel; there, rayon maps every *chunk* of a block in parallel
//! and the results are folded strictly in row order.
//!
//! Chunks have a fixed number of rows that depends only on the row length,
//! and blocks are whole numbers of chunks, so the sequence of chunks, and
//! therefore every floating-point sum folded over them, is the same whatever
//! the memory budget (block size) and the number of threads.

use std::time::Instant;

use crate::progress::Progress;
use crate::timing::PassClock;
use rayon::prelude::*;

use crate::budget;
use crate::dataset::{RowSource, Shape};
use crate::error::{Error, Result};

/// Buffers in flight: one being filled, one queued, one being processed.
pub const BUFFERS: usize = 3;

/// Blocks never exceed this, whatever the budget: a block that stays within
/// the last-level cache between the reader's copy and the workers' pass is
/// about twice as fast per pass as a 300 MB one (measured on the 1.1 GB
/// benchmark dataset, docs/benchmarks.md). The budget bounds memory; it is
/// not a target.
pub const MAX_BLOCK_BYTES: u64 = 8 << 20;

/// How a pass cuts the rows into blocks and chunks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BlockPlan {
    pub rows: usize,
    pub row_len: usize,
    pub chunk_rows: usize,
    pub block_rows: usize,
}

impl BlockPlan {
    /// Rows per chunk for rows of `row_len` values: the largest power of two
    /// keeping a chunk near 256 KiB, between 1 and 256.
    pub fn chunk_rows_for(row_len: usize) -> usize {
        let target = (256 * 1024) / (row_len.max(1) * 4);
        let rows = target.clamp(1, 256);
        1 << (usize::BITS - 1 - rows.leading_zeros())
    }

    /// Bytes a row costs in flight: its copy in each of the [`BUFFERS`]
    /// block buffers, and its share of a chunk's scratch.
    fn bytes_per_row(row_len: usize, scratch_per_row: u64) -> u64 {
        (row_len as u64 * 4) * BUFFERS as u64 + scratch_per_row
    }

    /// The least a pass can stream with: one chunk in every buffer.
    fn least_bytes(row_len: usize, scratch_per_row: u64) -> u64 {
        Self::bytes_per_row(row_len, scratch_per_row) * Self::chunk_rows_for(row_len) as u64
    }

    /// Plans blocks for a stage that keeps `resident` bytes (`what`) beside
    /// them, under `budget` (less the process's [`budget::BASELINE`]). A
    /// budget too small is refused with the total that is enough: the
    /// resident bytes, the baseline and the buffers of one chunk.
    pub fn within(
        shape: &Shape,
        budget: u64,
        resident: u64,
        what: &str,
        scratch_per_row: u64,
    ) -> Result<Self> {
        let reserved = resident + budget::BASELINE;
        let least = reserved + Self::least_bytes(shape.row_len(), scratch_per_row);
        if budget < least {
            return Err(Error::Budget {
                budget,
                needed: least,
                what: format!("{what}, and {BUFFERS} row buffers of one chunk"),
            });
        }
        Self::new(shape, budget - reserved, scratch_per_row)
    }

    /// Plans blocks so that the [`BUFFERS`] block buffers, plus per-chunk
    /// scratch of `scratch_per_row` bytes, fit in `budget` bytes, and no block
    /// is larger than [`MAX_BLOCK_BYTES`] (or one chunk, if rows are wider).
    pub fn new(shape: &Shape, budget: u64, scratch_per_row: u64) -> Result<Self> {
        let row_len = shape.row_len();
        let rows = shape.rows();
        let chunk_rows = Self::chunk_rows_for(row_len);
        let per_row = Self::bytes_per_row(row_len, scratch_per_row);
        let min_bytes = Self::least_bytes(row_len, scratch_per_row);
        if budget < min_bytes {
            return Err(Error::Budget {
                budget,
                needed: min_bytes,
                what: format!("{BUFFERS} row buffers of {chunk_rows} rows of {row_len} values"),
            });
        }
        let cap = (MAX_BLOCK_BYTES / (row_len as u64 * 4)).max(1) as usize;
        let fit = ((budget / per_row) as usize).min(cap);
        let whole_chunks = (fit / chunk_rows).max(1);
        let needed_chunks = rows.div_ceil(chunk_rows);
        let block_rows = whole_chunks.min(needed_chunks) * chunk_rows;
        Ok(BlockPlan {
            rows,
            row_len,
            chunk_rows,
            block_rows,
        })
    }

    /// Bytes the block buffers occupy.
    pub fn buffer_bytes(&self) -> u64 {
        let blocks = self.rows.div_ceil(self.block_rows).min(BUFFERS);
        (blocks * self.block_rows.min(self.rows) * self.row_len * 4) as u64
    }
}

/// Consecutive rows handed to a map function.
pub struct Chunk<'a> {
    /// Index of the first row (iy * W + ix).
    pub first_row: usize,
    /// `rows * row_len` values.
    pub data: &'a [f32],
    pub row_len: usize,
}

impl<'a> Chunk<'a> {
    pub fn rows(&self) -> usize {
        self.data.len() / self.row_len
    }
    /// (row index, row values) for every row.
    pub fn iter(&self) -> impl Iterator<Item = (usize, &'a [f32])> + 'a {
        let first = self.first_row;
        self.data
            .chunks_exact(self.row_len)
            .enumerate()
            .map(move |(i, r)| (first + i, r))
    }
}

/// What a pass's fold receives: each chunk's result, in row order, and a
/// marker after each block, where the fold's state is a consistent summary
/// of rows `..next_row` (a point where a checkpoint can be taken).
pub enum Step<P> {
    Chunk(P),
    BlockEnd { next_row: usize },
}

/// Reads every row of `source` once. `map` runs on chunks in parallel; `fold`
/// receives its results in row order. Returns the bytes read (as f32).
pub fn run_pass<P, M, F>(
    source: &dyn RowSource,
    plan: &BlockPlan,
    progress: &dyn Progress,
    map: M,
    mut fold: F,
) -> Result<u64>
where
    P: Send,
    M: Fn(&Chunk<'_>) -> Result<P> + Sync,
    F: FnMut(P) -> Result<()>,
{
    let clock = PassClock::default();
    run_pass_from(source, plan, 0, progress, &clock, map, |step| match step {
        Step::Chunk(p) => fold(p),
        Step::BlockEnd { .. } => Ok(()),
    })
}

/// [`run_pass`] for rows `start_row..` only, with block markers: the rest
/// of a pass that a checkpoint interrupted. `start_row` must be a multiple
/// of the plan's chunk size (every block end is) or the end, so the chunks, and every
/// sum folded over them, are those of an uninterrupted pass. The reader's
/// time and the time spent waiting for it are added to `clock`.
pub fn run_pass_from<P, M, F>(
    source: &dyn RowSource,
    plan: &BlockPlan,
    start_row: usize,
    progress: &dyn Progress,
    clock: &PassClock,
    map: M,
    mut fold: F,
) -> Result<u64>
where
    P: Send,
    M: Fn(&Chunk<'_>) -> Result<P> + Sync,
    F: FnMut(Step<P>) -> Result<()>,
{
    let rows = plan.rows;
    let row_len = plan.row_len;
    assert!(
        start_row == rows || (start_row < rows && start_row.is_multiple_of(plan.chunk_rows)),
        "a pass resumes at a chunk boundary"
    );
    progress.start(rows as u64, start_row as u64);
    let block_starts: Vec<usize> = (start_row..rows).step_by(plan.block_rows).collect();
    let (free_tx, free_rx) = crossbeam_channel::bounded::<Vec<f32>>(BUFFERS);
    let (full_tx, full_rx) = crossbeam_channel::bounded::<Result<(usize, Vec<f32>)>>(1);
    for _ in 0..BUFFERS.min(block_starts.len()) {
        free_tx
            .send(Vec::new())
            .expect("the pool channel has room for every buffer");
    }
    std::thread::scope(|scope| {
        let reader_blocks = &block_starts;
        scope.spawn(move || {
            for (b, &first) in reader_blocks.iter().enumerate() {
                let Ok(mut buf) = free_rx.recv() else { return };
                let count = plan.block_rows.min(rows - first);
                if let Some(&next) = reader_blocks.get(b + 1) {
                    source.will_need(next, plan.block_rows.min(rows - next));
                }
                let start = Instant::now();
                buf.resize(count * row_len, 0.0);
                let read = source.read_rows(first, &mut buf);
                source.done_with(first, count);
                clock.add_read(start.elapsed());
                let failed = read.is_err();
                if full_tx.send(read.map(|()| (first, buf))).is_err() || failed {
                    return;
                }
            }
        });
        let mut bytes = 0u64;
        let result = (|| {
            for _ in 0..block_starts.len() {
                let waiting = Instant::now();
                let (first, buf) = full_rx
                    .recv()
                    .expect("the reader sends one message per block or an error")?;
                clock.add_stall(waiting.elapsed());
                let results: Vec<Result<P>> = buf
                    .par_chunks(plan.chunk_rows * row_len)
                    .enumerate()
                    .map(|(i, data)| {
                        map(&Chunk {
                            first_row: first + i * plan.chunk_rows,
                            data,
                            row_len,
                        })
                    })
                    .collect();
                for r in results {
                    fold(Step::Chunk(r?))?;
                }
                let count = buf.len() / row_len;
                bytes += buf.len() as u64 * 4;
                // the reader may refill this buffer while the fold marks
                // the block's end (a checkpoint write, say)
                let _ = free_tx.send(buf);
                progress.advance(count as u64);
                fold(Step::BlockEnd {
                    next_row: first + count,
                })?;
            }
            Ok(bytes)
        })();
        // Dropping our ends unblocks the reader if we stopped early.
        drop(full_rx);
        drop(free_tx);
        result
    })
}
