//! Where a HALS fit stands after an iteration: exactly what its checkpoint
//! holds, saved and resumed.

use std::borrow::Cow;

use serde_json::json;

use super::options::{Dims, NmfOptions};
use crate::checkpoint::{Array, Record, Resume, Stage};
use crate::error::Result;

/// Where a fit stands after an iteration: exactly what a checkpoint holds.
pub(super) struct State {
    pub passes: usize,
    pub iterations: usize,
    /// The loss after each iteration, relative to `first_loss`.
    pub history: Vec<f64>,
    pub first_loss: Option<f64>,
    /// s(d) per channel and offset, H (K x KD per channel), W (rows x K per
    /// channel).
    pub s: Vec<f64>,
    pub h: Vec<f64>,
    pub w: Vec<f32>,
}

impl State {
    /// The state a checkpoint holds, checked against this fit's sizes.
    pub fn resumed(r: Resume, opts: &NmfOptions, Dims { n, kd, c, k }: Dims) -> Result<State> {
        let mut rec = r.record;
        if rec.stage != Stage::Hals {
            return Err(rec.invalid(format!("stage '{}' is not a HALS fit's", rec.stage)));
        }
        let iterations: usize = rec.meta("iteration")?;
        let history: Vec<f64> = rec.meta("loss_history")?;
        let first_loss = rec.meta("first_loss")?;
        if iterations == 0 || iterations > opts.max_iterations || history.len() != iterations {
            return Err(rec.invalid(format!(
                "iteration {iterations} of a fit of at most {}",
                opts.max_iterations
            )));
        }
        Ok(State {
            passes: r.counts.passes,
            iterations,
            history,
            first_loss,
            s: rec.f64s("scale", c * kd)?,
            h: rec.f64s("h", c * k * kd)?,
            w: rec.f32s("w", c * n * k)?,
        })
    }

    /// Whether the fit had stopped when this state was saved: its last
    /// iteration lowered the loss by less than `tolerance` of the one
    /// before, or reached an exact fit (loss 0). (From the saved ratios;
    /// a running fit decides on its exact loss.)
    pub fn resumed_converged(&self, tolerance: f64) -> bool {
        let (Some(&last), Some(base)) = (self.history.last(), self.first_loss) else {
            return false;
        };
        let prev = self
            .history
            .len()
            .checked_sub(2)
            .map(|i| self.history[i] * base);
        let loss = last * base;
        loss == 0.0 || prev.is_some_and(|p: f64| p > 0.0 && (p - loss) / p < tolerance)
    }

    pub fn record(&self) -> Record<'_> {
        Record {
            stage: Stage::Hals,
            meta: json!({
                "iteration": self.iterations,
                "loss_history": self.history,
                "first_loss": self.first_loss,
                "next_row": 0,
            }),
            arrays: vec![
                ("scale", Array::F64(Cow::Borrowed(&self.s))),
                ("h", Array::F64(Cow::Borrowed(&self.h))),
                ("w", Array::F32(Cow::Borrowed(&self.w))),
            ],
        }
    }
}
