//! The operator the solvers see: the aligned, normalized mean matrix
//! R''(xi, d), available only as a stream of row chunks.
//!
//! A solver never sees a file. It asks for a *pass*: a map over chunks of
//! aligned rows (run in parallel) and a fold of the results (in row order).
//! The operator counts passes and bytes, so every solver reports them the
//! same way.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Instant;

use crate::progress::Progress;

use crate::checkpoint::Counts;
use crate::dataset::RowSource;
use crate::error::Result;
use crate::preprocess::{Aligner, RowAlign};
use crate::stream::{BlockPlan, Chunk, Step, run_pass_from};
use crate::timing::{PassClock, PassTimes};

/// Aligned rows of one chunk. `aligned` is owned, so a map may keep it.
pub struct AlignedChunk<'a> {
    pub first_row: usize,
    /// `rows * offsets` values: R''(xi, d) for each row, d in aligned order.
    pub aligned: Vec<f64>,
    /// Maximum and shift of each row.
    pub align: &'a [RowAlign],
    /// The raw rows (`rows * offsets * channels`), for stages needing colour.
    pub raw: &'a [f32],
}

impl AlignedChunk<'_> {
    pub fn rows(&self) -> usize {
        self.align.len()
    }
}

/// The streamed matrix R'' with its pass accounting.
pub struct AlignedOperator<'a> {
    source: &'a dyn RowSource,
    plan: BlockPlan,
    aligner: Aligner,
    progress: &'a dyn Progress,
    passes: AtomicUsize,
    bytes: AtomicU64,
    clock: PassClock,
}

impl<'a> AlignedOperator<'a> {
    pub fn new(
        source: &'a dyn RowSource,
        plan: BlockPlan,
        aligner: Aligner,
        progress: &'a dyn Progress,
    ) -> Self {
        AlignedOperator {
            source,
            plan,
            aligner,
            progress,
            passes: AtomicUsize::new(0),
            bytes: AtomicU64::new(0),
            clock: PassClock::default(),
        }
    }

    /// Rows (illuminated points).
    pub fn rows(&self) -> usize {
        self.plan.rows
    }
    /// Columns (offsets, KH * KW).
    pub fn cols(&self) -> usize {
        self.aligner.offsets()
    }
    pub fn aligner(&self) -> &Aligner {
        &self.aligner
    }
    pub fn passes(&self) -> usize {
        self.passes.load(Ordering::Relaxed)
    }
    pub fn bytes_read(&self) -> u64 {
        self.bytes.load(Ordering::Relaxed)
    }
    /// The reader's, the alignment's and the waits' time in this
    /// operator's passes so far.
    pub fn pass_times(&self) -> PassTimes {
        self.clock.times()
    }
    pub fn progress(&self) -> &dyn Progress {
        self.progress
    }
    /// Rows per chunk: where a checkpointed pass may resume.
    pub fn chunk_rows(&self) -> usize {
        self.plan.chunk_rows
    }

    /// Bytes of the block buffers a pass holds (what a stage between
    /// passes may use instead).
    pub fn buffer_bytes(&self) -> u64 {
        self.plan.buffer_bytes()
    }

    /// The counts a checkpoint records.
    pub fn counts(&self) -> Counts {
        Counts {
            passes: self.passes(),
            bytes_read: self.bytes_read(),
        }
    }

    /// Continues the counts of an interrupted run (see [`crate::checkpoint`]).
    pub fn restore_counts(&self, counts: Counts) {
        self.passes.store(counts.passes, Ordering::Relaxed);
        self.bytes.store(counts.bytes_read, Ordering::Relaxed);
    }

    /// Scratch bytes per row a pass needs beyond the block buffers.
    pub fn scratch_per_row(offsets: usize) -> u64 {
        (offsets as u64) * 8 + 16
    }

    /// One pass over R''. `map` gets each chunk's aligned rows.
    pub fn pass<P, M, F>(&self, map: M, mut fold: F) -> Result<()>
    where
        P: Send,
        M: Fn(AlignedChunk<'_>) -> Result<P> + Sync,
        F: FnMut(P) -> Result<()>,
    {
        self.pass_from(0, map, |step| match step {
            Step::Chunk(p) => fold(p),
            Step::BlockEnd { .. } => Ok(()),
        })
    }

    /// The rows `start_row..` of a pass, with block ends (the units of a
    /// checkpoint) shown to `fold`. Bytes are counted block by block, so a
    /// checkpoint taken at a block end records the bytes read so far; the
    /// pass is counted when it completes.
    pub fn pass_from<P, M, F>(&self, start_row: usize, map: M, mut fold: F) -> Result<()>
    where
        P: Send,
        M: Fn(AlignedChunk<'_>) -> Result<P> + Sync,
        F: FnMut(Step<P>) -> Result<()>,
    {
        let k = self.cols();
        let shape = self.source.shape();
        let row_bytes = shape.row_len() as u64 * 4;
        let name = || self.source.name();
        let mut counted = start_row;
        run_pass_from(
            self.source,
            &self.plan,
            start_row,
            self.progress,
            &self.clock,
            |chunk: &Chunk<'_>| {
                let started = Instant::now();
                let n = chunk.rows();
                let mut aligned = vec![0.0f64; n * k];
                let mut mean = vec![0.0f64; k];
                let mut align = Vec::with_capacity(n);
                for ((row, raw), out) in chunk.iter().zip(aligned.chunks_exact_mut(k)) {
                    align.push(self.aligner.align(
                        &name,
                        shape.row_coords(row),
                        raw,
                        &mut mean,
                        out,
                    )?);
                }
                self.clock.add_align(started.elapsed());
                map(AlignedChunk {
                    first_row: chunk.first_row,
                    aligned,
                    align: &align,
                    raw: chunk.data,
                })
            },
            |step| {
                if let Step::BlockEnd { next_row } = step {
                    let read = (next_row - counted) as u64 * row_bytes;
                    self.bytes.fetch_add(read, Ordering::Relaxed);
                    counted = next_row;
                }
                fold(step)
            },
        )?;
        self.passes.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }
}
