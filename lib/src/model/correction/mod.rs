//! The correction layer: what the factored model leaves of the data,
//! quantized with a step under 2ε so that every decoded value lies within ε
//! of the data (`compress --max-abs-error`).
//!
//! The codes are cut into blocks of `block_rows` consecutive rows, each
//! block one zstd frame of its own (docs/format.md, *The correction
//! layer*): random access decodes one block, and a block whose codes are
//! all 0 takes no byte at all. A decoded value is
//! f32(model value + code · step), the sum in f64, so a code of 0 leaves
//! the model's bits.

use std::collections::VecDeque;
use std::path::Path;
use std::sync::{Arc, Mutex, RwLock};

use super::Header;
use super::header::CorrectionInfo;
use crate::container::{ElemType, ReadSection, Section};
use crate::dataset::Shape;
use crate::error::{Error, Result};

mod frame;
pub use frame::{Layout, MAX_CODE, Predictor, decode_frame, encode_frame, trial_len};

/// A file's correction layer: the blocks' frames, decoded on demand.
#[derive(Debug)]
pub struct Correction {
    pub step: f64,
    pub block_rows: usize,
    rows: usize,
    row_len: usize,
    /// W, the light grid's width (a row's neighbour above is W rows back).
    width: usize,
    /// Byte offset of each block's frame in `data`, and the end.
    starts: Vec<usize>,
    /// Each block's predictor (known when the layer is built or checked):
    /// a block predicted from its own rows needs no model row but those
    /// without a neighbour in it.
    predictors: Vec<Predictor>,
    data: Vec<u8>,
    /// Blocks [`Correction::value`] decoded, kept for the next queries: at
    /// most [`RANDOM`] at once (`kept`, oldest first, says which).
    cache: Vec<RwLock<Option<Arc<BlockValues>>>>,
    kept: Mutex<VecDeque<usize>>,
    /// The blocks the streaming readers (decode, albedo, eval) decoded
    /// last, shared by their threads (each thread's scratch holds one
    /// for its next call): at most [`RECENT`].
    recent: Mutex<Vec<(usize, Arc<BlockValues>)>>,
}

/// Blocks the streaming readers share: enough for every thread's block
/// and the next (decode's threads work on neighbouring rows).
const RECENT: usize = 8;

/// Blocks random access keeps decoded at most (about 2^19 values each: 64
/// MiB of 4-byte values); the first decoded is the first dropped. Before,
/// every block queried stayed, so queries all over a large file held its
/// whole layer decoded, four bytes a value.
pub const RANDOM: usize = 32;

/// Room for every block's kept values, none held.
fn empty_cache(blocks: usize) -> Vec<RwLock<Option<Arc<BlockValues>>>> {
    (0..blocks).map(|_| RwLock::new(None)).collect()
}

impl Clone for Correction {
    fn clone(&self) -> Self {
        Correction {
            step: self.step,
            block_rows: self.block_rows,
            rows: self.rows,
            row_len: self.row_len,
            width: self.width,
            cache: empty_cache(self.blocks()),
            kept: Mutex::new(VecDeque::new()),
            recent: Mutex::new(Vec::new()),
            data: self.data.clone(),
            starts: self.starts.clone(),
            predictors: self.predictors.clone(),
        }
    }
}

impl Correction {
    /// Blocks of `block_rows` rows for `rows` rows.
    pub fn block_count(rows: usize, block_rows: usize) -> usize {
        rows.div_ceil(block_rows.max(1))
    }

    /// A layer from its blocks' frames and their predictors (in block
    /// order; an empty frame for a block of zeros), as the correction pass
    /// builds it.
    pub fn from_frames(
        step: f64,
        block_rows: usize,
        shape: &Shape,
        frames: Vec<(Vec<u8>, Predictor)>,
    ) -> Self {
        let (rows, row_len, width) = (shape.rows(), shape.row_len(), shape.w as usize);
        debug_assert_eq!(frames.len(), Self::block_count(rows, block_rows));
        let mut starts = Vec::with_capacity(frames.len() + 1);
        let mut data = Vec::with_capacity(frames.iter().map(|f| f.0.len()).sum());
        for (f, _) in &frames {
            starts.push(data.len());
            data.extend_from_slice(f);
        }
        let predictors = frames.iter().map(|f| f.1).collect();
        starts.push(data.len());
        Correction {
            step,
            block_rows,
            rows,
            row_len,
            width,
            cache: empty_cache(frames.len()),
            kept: Mutex::new(VecDeque::new()),
            recent: Mutex::new(Vec::new()),
            starts,
            data,
            predictors,
        }
    }

    /// The layer of a file's `corr_index` (each block's frame length,
    /// u64) and `corr_data` sections, every block decoded once to check it:
    /// a forged frame is an error naming its block, not a panic later.
    pub fn from_sections(
        path: &Path,
        info: &CorrectionInfo,
        shape: &Shape,
        index: &[u8],
        data: Vec<u8>,
    ) -> Result<Self> {
        let bad = |reason: String| Error::Format {
            path: path.into(),
            reason,
        };
        let (rows, row_len, width) = (shape.rows(), shape.row_len(), shape.w as usize);
        let block_rows = info.block_rows as usize;
        let count = Self::block_count(rows, block_rows);
        if index.len() != count * 8 {
            return Err(bad(format!(
                "section 'corr_index' holds {} bytes, not 8 for each of {count} blocks",
                index.len()
            )));
        }
        let mut starts = Vec::with_capacity(count + 1);
        let mut at = 0u64;
        for c in index.chunks_exact(8) {
            starts.push(at as usize);
            let len = u64::from_le_bytes(c.try_into().expect("8"));
            at = at
                .checked_add(len)
                .filter(|&a| a <= data.len() as u64)
                .ok_or_else(|| {
                    bad(format!(
                        "section 'corr_index': block {} ends past corr_data's {} bytes",
                        starts.len() - 1,
                        data.len()
                    ))
                })?;
        }
        if at != data.len() as u64 {
            return Err(bad(format!(
                "section 'corr_index' covers {at} bytes of corr_data's {}",
                data.len()
            )));
        }
        starts.push(at as usize);
        let mut layer = Correction {
            step: info.step,
            block_rows,
            rows,
            row_len,
            width,
            cache: empty_cache(count),
            kept: Mutex::new(VecDeque::new()),
            recent: Mutex::new(Vec::new()),
            starts,
            data,
            predictors: Vec::with_capacity(count),
        };
        for b in 0..count {
            let (pred, _) = layer
                .decode_block(b)
                .map_err(|e| bad(format!("section 'corr_data', block {b}: {e}")))?;
            layer.predictors.push(pred);
        }
        Ok(layer)
    }

    /// Whether row `row`'s block predicts from its own decoded rows: the
    /// layer then gives the row whole ([`Correction::add_to_rows`] writes
    /// it over whatever `out` holds), and the model's value of it need not
    /// be computed.
    pub fn gives_whole(&self, row: usize) -> bool {
        self.predictors[row / self.block_rows] != Predictor::Model
    }

    /// The first row after row `row`'s block.
    pub fn block_end(&self, row: usize) -> usize {
        ((row / self.block_rows + 1) * self.block_rows).min(self.rows)
    }

    /// Blocks in the layer.
    pub fn blocks(&self) -> usize {
        self.starts.len() - 1
    }

    /// The `corr_index` section's bytes: each block's frame length.
    pub fn index_bytes(&self) -> Vec<u8> {
        self.starts
            .windows(2)
            .flat_map(|w| ((w[1] - w[0]) as u64).to_le_bytes())
            .collect()
    }

    /// The `corr_data` section's bytes.
    pub fn data(&self) -> &[u8] {
        &self.data
    }

    /// Bytes the layer holds in memory.
    ///
    /// The streaming readers' shared blocks are counted at their most
    /// (the eight blocks they share, of 4-byte values, and one more being
    /// decoded per thread); the blocks random access keeps
    /// ([`Correction::value`], at most [`RANDOM`]) are not: a stream does
    /// not query values one by one.
    pub fn resident_bytes(&self) -> u64 {
        let block = (self.block_rows.min(self.rows) * self.row_len * 4) as u64;
        let threads = rayon::current_num_threads() as u64;
        (self.data.len() + self.starts.len() * 8 + self.cache.len() * 24) as u64
            + block * (RECENT as u64 + 2 * threads)
    }

    /// Blocks random access holds decoded now (at most [`RANDOM`]).
    pub fn kept_blocks(&self) -> usize {
        self.kept.lock().unwrap_or_else(|e| e.into_inner()).len()
    }

    /// Values in block `b`: `rows_in_block x row_len`.
    fn block_len(&self, b: usize) -> usize {
        self.block_span(b).1 * self.row_len
    }

    /// Block `b`'s first row and its number of rows.
    fn block_span(&self, b: usize) -> (usize, usize) {
        let first = b * self.block_rows;
        (first, self.block_rows.min(self.rows - first))
    }

    /// Decodes block `b`'s frame: its predictor and codes.
    pub fn decode_block(&self, b: usize) -> std::result::Result<(Predictor, Vec<i32>), String> {
        decode_frame(
            &self.data[self.starts[b]..self.starts[b + 1]],
            self.block_len(b),
            self.row_len,
        )
    }

    /// Block `b` as a reader uses it: codes over the model's values, or
    /// (a block predicted from its own decoded rows) the decoded values,
    /// computed with `model` (the model's value of a row, `(row, out)`)
    /// where a row has no neighbour in the block.
    fn block_values(&self, b: usize, model: &dyn Fn(usize, &mut [f32])) -> BlockValues {
        let (pred, codes) = self
            .decode_block(b)
            .expect("every block is checked when the file is read");
        if pred == Predictor::Model {
            return BlockValues::Codes(codes);
        }
        let (first, rows) = self.block_span(b);
        let n = self.row_len;
        let mut dec = vec![0.0f32; rows * n];
        let mut own = vec![0.0f32; n];
        let mut p = vec![0.0f64; n];
        for i in 0..rows {
            let neighbours = Neighbours::of(first, i, self.width);
            if neighbours.none() {
                model(first + i, &mut own);
            }
            predict_row(pred, i, neighbours, n, &dec, &own, &mut p);
            let row = &mut dec[i * n..(i + 1) * n];
            for ((d, &q), &pv) in row.iter_mut().zip(&codes[i * n..(i + 1) * n]).zip(&p) {
                *d = decoded(pv, q, self.step);
            }
        }
        BlockValues::Values(dec)
    }

    /// Adds the layer to rows `first..` of `out` (whole rows, one after
    /// another, holding the model's values), each block decoded once;
    /// `cache` holds the last block decoded, for the next call on the same
    /// thread; `model` computes a row the block needs that `out` lacks.
    pub fn add_to_rows(
        &self,
        first: usize,
        out: &mut [f32],
        cache: &mut BlockCache,
        model: &dyn Fn(usize, &mut [f32]),
    ) {
        let rows = out.len() / self.row_len;
        let mut row = first;
        while row < first + rows {
            let b = row / self.block_rows;
            let block_first = b * self.block_rows;
            let end = (block_first + self.block_rows).min(first + rows);
            let values = cache.get(self, b, model);
            let from = (row - block_first) * self.row_len;
            let span = (end - row) * self.row_len;
            let o = &mut out[(row - first) * self.row_len..][..span];
            match values {
                BlockValues::Codes(codes) => {
                    for (o, &q) in o.iter_mut().zip(&codes[from..from + span]) {
                        *o = corrected(*o, q, self.step);
                    }
                }
                BlockValues::Values(v) => o.copy_from_slice(&v[from..from + span]),
            }
            row = end;
        }
    }

    /// The corrected value of element `at` (offset · C + channel) of row
    /// `row`, whose model value is `base` (random access: a renderer's
    /// queries). The block is decoded once and kept for the next queries,
    /// at most [`RANDOM`] blocks at once, the first decoded dropped first;
    /// two threads may decode the same block at once (the same values).
    pub fn value(
        &self,
        row: usize,
        at: usize,
        base: f32,
        model: &dyn Fn(usize, &mut [f32]),
    ) -> f32 {
        let b = row / self.block_rows;
        let i = (row - b * self.block_rows) * self.row_len + at;
        let of = |values: &BlockValues| match values {
            BlockValues::Codes(codes) => corrected(base, codes[i], self.step),
            BlockValues::Values(v) => v[i],
        };
        let read = |b: usize| self.cache[b].read().unwrap_or_else(|e| e.into_inner());
        let write = |b: usize| self.cache[b].write().unwrap_or_else(|e| e.into_inner());
        if let Some(values) = read(b).as_ref() {
            return of(values);
        }
        let values = Arc::new(self.block_values(b, model));
        let value = of(&values);
        let mut kept = self.kept.lock().unwrap_or_else(|e| e.into_inner());
        let mut slot = write(b);
        if slot.is_none() {
            *slot = Some(values);
            kept.push_back(b);
        }
        drop(slot);
        while kept.len() > RANDOM {
            let oldest = kept.pop_front().expect("more than RANDOM");
            *write(oldest) = None;
        }
        value
    }
}

/// A block decoded: codes to add to the model's values, or the values.
#[derive(Clone, Debug)]
enum BlockValues {
    Codes(Vec<i32>),
    Values(Vec<f32>),
}

/// The last block a thread used (part of a model's row scratch).
#[derive(Clone, Debug, Default)]
pub struct BlockCache {
    block: Option<(usize, Arc<BlockValues>)>,
}

impl BlockCache {
    fn get(
        &mut self,
        layer: &Correction,
        b: usize,
        model: &dyn Fn(usize, &mut [f32]),
    ) -> &BlockValues {
        if self.block.as_ref().is_none_or(|(at, _)| *at != b) {
            self.block = Some((b, layer.shared_block(b, model)));
        }
        &self.block.as_ref().expect("just set").1
    }
}

impl Correction {
    /// Block `b` from the blocks the streaming readers share, decoded
    /// (outside the lock) where none holds it; the oldest dropped past
    /// [`RECENT`]. Two threads may decode the same block at once: both get
    /// the same values.
    fn shared_block(&self, b: usize, model: &dyn Fn(usize, &mut [f32])) -> Arc<BlockValues> {
        let lock = || self.recent.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((_, v)) = lock().iter().find(|(at, _)| *at == b) {
            return v.clone();
        }
        let values = Arc::new(self.block_values(b, model));
        let mut recent = lock();
        recent.insert(0, (b, values.clone()));
        recent.truncate(RECENT);
        values
    }
}

/// Which neighbours of a block's row `i` lie in the block: the row to the
/// left (same light-grid row) and the row above.
#[derive(Clone, Copy, Debug)]
pub struct Neighbours {
    left: bool,
    up: Option<usize>,
    /// The row above-left (r − W − 1) is in the block too.
    up_left: bool,
}

impl Neighbours {
    /// Row `i` of a block starting at row `first`, on a light grid `width`
    /// wide.
    pub fn of(first: usize, i: usize, width: usize) -> Neighbours {
        let r = first + i;
        let left = i >= 1 && !r.is_multiple_of(width);
        Neighbours {
            left,
            up: (i >= width).then_some(width),
            up_left: left && i > width,
        }
    }

    /// Neither neighbour: the row is predicted from the model.
    pub fn none(self) -> bool {
        !self.left && self.up.is_none()
    }
}

/// The prediction of block row `i`'s `n` values into `p`, from the rows
/// decoded before it (`dec`, the block's rows) or the model's row `model`
/// (read only where the row has no neighbour).
pub fn predict_row(
    pred: Predictor,
    i: usize,
    nb: Neighbours,
    n: usize,
    dec: &[f32],
    model: &[f32],
    p: &mut [f64],
) {
    let left = nb.left.then(|| &dec[(i - 1) * n..i * n]);
    let up = nb.up.map(|w| &dec[(i - w) * n..(i - w + 1) * n]);
    match (pred, left, up) {
        (Predictor::Model, _, _) | (_, None, None) => {
            for (p, &m) in p.iter_mut().zip(model) {
                *p = m as f64;
            }
        }
        (Predictor::Lorenzo, Some(l), Some(u)) if nb.up_left => {
            let w = nb.up.expect("above");
            let ul = &dec[(i - w - 1) * n..(i - w) * n];
            for (((p, &l), &u), &ul) in p.iter_mut().zip(l).zip(u).zip(ul) {
                *p = (u as f64 + l as f64) - ul as f64;
            }
        }
        (Predictor::Average, Some(l), Some(u)) => {
            for ((p, &l), &u) in p.iter_mut().zip(l).zip(u) {
                *p = (u as f64 + l as f64) * 0.5;
            }
        }
        (_, Some(one), _) | (_, None, Some(one)) => {
            for (p, &v) in p.iter_mut().zip(one) {
                *p = v as f64;
            }
        }
    }
}

/// f32(base + code · step), the sum in f64: docs/format.md's formula.
#[inline]
pub fn corrected(base: f32, code: i32, step: f64) -> f32 {
    if code == 0 {
        base
    } else {
        (base as f64 + code as f64 * step) as f32
    }
}

/// f32(prediction + code · step), the sum in f64.
#[inline]
pub fn decoded(prediction: f64, code: i32, step: f64) -> f32 {
    (prediction + code as f64 * step) as f32
}

/// A correction layer's sections: `corr_index` (each block's frame
/// length, u64) and `corr_data` (the frames, stored as they are).
pub(crate) fn correction_sections(c: &Correction) -> Vec<Section<'_>> {
    vec![
        Section {
            name: "corr_index",
            elem: ElemType::U64,
            filter: 0,
            precoded: false,
            raw: Box::new(|| c.index_bytes()),
        },
        Section {
            name: "corr_data",
            elem: ElemType::U8,
            filter: 0,
            precoded: true,
            raw: Box::new(|| c.data().to_vec()),
        },
    ]
}

/// Takes a file's correction sections (the last two, where the header has
/// `correction`) off `sections` and decodes them.
pub(crate) fn correction_of(
    path: &Path,
    header: &Header,
    sections: &mut Vec<ReadSection>,
) -> Result<Option<Correction>> {
    let Some(info) = &header.correction else {
        return Ok(None);
    };
    let data = sections.pop().expect("section count checked");
    let index = sections.pop().expect("section count checked");
    let s = header.shape();
    Correction::from_sections(path, info, &s, &index.raw, data.raw).map(Some)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_access_keeps_a_bounded_number_of_blocks() {
        // 80 blocks of two one-value rows, each row's code its row index
        let shape = Shape::new(40, 4, 1, 1, 1);
        let frames: Vec<(Vec<u8>, Predictor)> = (0..80i32)
            .map(|b| {
                let codes = [2 * b, 2 * b + 1];
                (
                    encode_frame(Predictor::Model, &codes, 1, None),
                    Predictor::Model,
                )
            })
            .collect();
        let layer = Correction::from_frames(0.5, 2, &shape, frames);
        let model = |_: usize, out: &mut [f32]| out.fill(0.0);
        let mut most = 0;
        // every row forwards, then backwards (blocks dropped are decoded
        // again), each value the model's (1.0) plus its code times the step
        for row in (0..160).chain((0..160).rev()) {
            let v = layer.value(row, 0, 1.0, &model);
            assert_eq!(v, 1.0 + 0.5 * row as f32, "row {row}");
            most = most.max(layer.kept_blocks());
        }
        assert_eq!(most, RANDOM);
    }

    #[test]
    fn a_code_of_zero_keeps_the_model_bits() {
        for base in [0.0f32, -0.0, 1e-30, 0.3, f32::MAX] {
            assert_eq!(corrected(base, 0, 1e-3).to_bits(), base.to_bits());
        }
        assert_eq!(corrected(0.5, 2, 0.25), 1.0);
    }
}
