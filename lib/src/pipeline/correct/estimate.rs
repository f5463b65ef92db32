//! A layer's bytes from a sample of its blocks: blocks are coded apart
//! (each its own predictor and frame, predicted from its own rows or the
//! model), so the frames of a few blocks, coded exactly as the pass codes
//! them, estimate the whole layer's without a pass. `compress
//! --max-abs-error` chooses the model beneath the layer by it, then builds
//! the chosen layer alone.

use super::{Coding, block_rows_for, code_block, peak_of, plan, step_for};
use crate::dataset::RowSource;
use crate::error::Result;
use crate::model::Model;
use crate::model::correction::{Correction, Predictor};
use rayon::prelude::*;

/// Layers of at most this many blocks are coded whole (the estimate is
/// then their size).
pub const WHOLE_UP_TO: usize = 16;

/// Of a larger layer, one block in this many (evenly spread, at least
/// [`WHOLE_UP_TO`]).
pub const ONE_IN: usize = 8;

/// The blocks an estimate codes, of `count`: every one up to
/// [`WHOLE_UP_TO`], else about one in [`ONE_IN`], spread evenly.
pub fn sampled(count: usize) -> Vec<usize> {
    if count <= WHOLE_UP_TO {
        return (0..count).collect();
    }
    let m = (count / ONE_IN).max(WHOLE_UP_TO);
    (0..m).map(|i| i * count / m).collect()
}

/// A layer's estimated frame bytes: what the sampled blocks' frames take,
/// scaled by values to the whole layer; the blocks coded, the values read,
/// and the squared error of those values as the layer decodes them.
#[derive(Clone, Copy, Debug)]
pub struct Estimate {
    pub bytes: f64,
    pub blocks: usize,
    pub values: u64,
    pub sse: f64,
    /// The frame bytes of the blocks coded, and whether those were all the
    /// estimate's blocks (not where it stopped at a limit of bytes:
    /// [`estimate_whole`]).
    pub coded: u64,
    pub complete: bool,
}

impl Estimate {
    /// The sampled values' RMSE: the layer's, estimated.
    pub fn rmse(&self) -> f64 {
        (self.sse / self.values.max(1) as f64).sqrt()
    }
}

/// Whether an estimate of a layer on data of `shape` codes a part of its
/// blocks (more than [`WHOLE_UP_TO`] of them), so that it costs less than
/// the layer itself.
pub fn samples_a_part(shape: &crate::dataset::Shape) -> bool {
    let count = layer_blocks(shape);
    sampled(count).len() < count
}

/// The blocks of a layer on data of `shape`, of [`block_rows_for`] rows.
fn layer_blocks(shape: &crate::dataset::Shape) -> usize {
    let rows = shape.rows();
    Correction::block_count(rows, block_rows_for(shape).clamp(1, rows.max(1)))
}

/// [`Estimate`] of the layer [`super::correct`] would build for bound
/// `eps` over `model` on `source`, within `mem_budget` (as many blocks at
/// once as the pass would hold). Deterministic: the same blocks and codes
/// for any threads and budget.
pub fn estimate(
    model: &Model,
    source: &dyn RowSource,
    eps: f64,
    mem_budget: u64,
    stop: &dyn Fn() -> Result<()>,
) -> Result<Estimate> {
    let mut one = estimate_each(&[model], source, eps, mem_budget, stop)?;
    Ok(one.pop().expect("one model, one estimate"))
}

/// A sampled block: its values, and per model its frame's bytes and its
/// decoded values' squared error.
type Sampled = (u64, Vec<(u64, f64)>);

/// The rows of the blocks an estimate codes on data of `shape`, as
/// (first row, rows), where they are fewer than the layer's and each of
/// whole light-grid rows (so that they make a dataset of their own:
/// [`crate::dataset::RowRanges`], whose layer's blocks are these); else
/// None.
pub fn sampled_rows(shape: &crate::dataset::Shape) -> Option<Vec<(usize, usize)>> {
    let rows = shape.rows();
    let block_rows = block_rows_for(shape).clamp(1, rows.max(1));
    if !samples_a_part(shape) || !block_rows.is_multiple_of(shape.w as usize) {
        return None;
    }
    let ranges = sampled(layer_blocks(shape))
        .into_iter()
        .map(|b| (b * block_rows, block_rows.min(rows - b * block_rows)))
        .collect::<Vec<_>>();
    // a last, shorter block is of whole grid rows too (the rows are)
    ranges
        .iter()
        .all(|&(_, n)| n.is_multiple_of(shape.w as usize))
        .then_some(ranges)
}

/// [`estimate`] of each of `models`' layers, every sampled block read once
/// and coded over each model in turn (the values read are counted once).
pub fn estimate_each(
    models: &[&Model],
    source: &dyn RowSource,
    eps: f64,
    mem_budget: u64,
    stop: &dyn Fn() -> Result<()>,
) -> Result<Vec<Estimate>> {
    let blocks = sampled(layer_blocks(&source.shape()));
    estimate_blocks(models, source, eps, mem_budget, stop, &blocks, None)
}

/// [`estimate`] of a layer over `model` from every block of it: its
/// frames' bytes exactly (a layer's on a dataset of sampled blocks, whose
/// values stand for a larger one's). The blocks are coded in an order
/// spread over the layer (`quantize::spread_order`: block i·s mod n, s
/// near n/φ and prime to n),
/// and with `until`, only up to the first block at which their frames
/// reach `until` bytes (the whole layer's are then at least that): the
/// same blocks for any threads and budget.
pub fn estimate_whole(
    model: &Model,
    source: &dyn RowSource,
    eps: f64,
    mem_budget: u64,
    stop: &dyn Fn() -> Result<()>,
    until: Option<u64>,
) -> Result<Estimate> {
    let count = layer_blocks(&source.shape());
    let blocks = crate::pipeline::quantize::spread_order(count, count);
    let mut one = estimate_blocks(&[model], source, eps, mem_budget, stop, &blocks, until)?;
    Ok(one.pop().expect("one model, one estimate"))
}

/// [`estimate_each`] from the blocks `blocks` of each layer, in that order;
/// with `until`, up to the first block at which the first model's frames
/// reach that many bytes.
fn estimate_blocks(
    models: &[&Model],
    source: &dyn RowSource,
    eps: f64,
    mem_budget: u64,
    stop: &dyn Fn() -> Result<()>,
    blocks: &[usize],
    until: Option<u64>,
) -> Result<Vec<Estimate>> {
    let shape = source.shape();
    let rows = shape.rows();
    let row_len = shape.row_len();
    let block_rows = block_rows_for(&shape).clamp(1, rows);
    let codings = models
        .iter()
        .map(|m| {
            Ok(Coding {
                row_len,
                width: shape.w as usize,
                step: step_for(eps, peak_of(m))?,
                eps,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let resident = models.iter().map(|m| m.resident_bytes()).sum();
    let at_once = plan(&shape, block_rows, mem_budget, resident)?;
    let at_once = (at_once.block_rows / block_rows).max(1);
    let mut bytes = vec![0u64; models.len()];
    let mut sse = vec![0.0f64; models.len()];
    let mut values = 0u64;
    let (mut coded, mut complete) = (0usize, true);
    'groups: for group in blocks.chunks(at_once) {
        stop()?;
        let sizes: Vec<Result<Sampled>> = group
            .par_iter()
            .map(|&b| {
                let first = b * block_rows;
                let n = block_rows.min(rows - first);
                let mut data = vec![0.0f32; n * row_len];
                source.read_rows(first, &mut data)?;
                let each = models
                    .iter()
                    .zip(&codings)
                    .map(|(m, &coding)| {
                        let coded = code_block(m, &data, first, &Predictor::ALL, coding)?;
                        Ok((coded.frame.len() as u64, coded.corrected.sse))
                    })
                    .collect::<Result<Vec<_>>>()?;
                Ok((data.len() as u64, each))
            })
            .collect();
        for s in sizes {
            let (v, each) = s?;
            values += v;
            coded += 1;
            for (i, (b, e)) in each.into_iter().enumerate() {
                bytes[i] += b;
                sse[i] += e;
            }
            // (the rest of the group, coded alongside, is left out)
            if until.is_some_and(|u| bytes[0] >= u) && coded < blocks.len() {
                complete = false;
                break 'groups;
            }
        }
    }
    let total = (rows * row_len) as f64;
    Ok(bytes
        .into_iter()
        .zip(sse)
        .map(|(b, sse)| Estimate {
            bytes: b as f64 * total / values.max(1) as f64,
            blocks: coded,
            values,
            sse,
            coded: b,
            complete,
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_spread_over_the_layer() {
        assert_eq!(sampled(5), vec![0, 1, 2, 3, 4]);
        let s = sampled(343);
        assert_eq!(s.len(), 42);
        assert_eq!(s[0], 0);
        assert!(s.windows(2).all(|w| w[1] > w[0]) && *s.last().unwrap() < 343);
        // the last within one spacing of the end
        assert!(*s.last().unwrap() + 343 / 42 + 1 >= 343);
    }
}
