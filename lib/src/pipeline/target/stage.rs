//! What the stages of the tucker search share: the data, the sweep and the
//! target they work on, and a choice with what it cost.

use std::path::Path;

use super::judge::Judge;
use super::options::{Target, size_of};
use crate::checkpoint::journal::Journal;
use crate::dataset::RowSource;
use crate::error::Result;
use crate::model::Model;
use crate::pipeline::sweep::Sweep;
use crate::progress::Progress;

/// Exit terms a search tries on a candidate, in turn (the fewest that
/// meet an error target; as many as fit a size target).
pub const TARGET_EXIT_TERMS: [usize; 9] = [4, 6, 8, 12, 16, 24, 32, 48, 64];

/// A choice: its model, and how many candidates were measured (one pass
/// each) and encoded to make it.
pub(super) struct Chosen {
    pub model: Model,
    pub measured: usize,
    pub encoded: usize,
    /// Files with exit terms fitted in the search (each a fitting pass and,
    /// unless the prediction decided, a measuring pass).
    pub exit_fits: usize,
    /// Those of `exit_fits` not left pending (judged by measured figures,
    /// or by the prediction over their budget; the others by the
    /// prediction alone: `exit_fit::Pending`), with the choice settled.
    pub exit_measured: usize,
}

/// What each stage of the tucker search works on: the data, the sweep,
/// the target and its judge, where errors point and the progress sink.
pub(super) struct Ctx<'a> {
    pub data: &'a dyn RowSource,
    pub sweep: &'a Sweep,
    pub goal: Target,
    pub judge: &'a Judge,
    /// For a render target, the render PSNR of each of the sweep's
    /// candidates (as f32 files).
    pub renders: Option<&'a [f64]>,
    pub mem_budget: u64,
    pub spill: &'a Path,
    pub progress: &'a dyn Progress,
    /// The search's journal: each fit is one of its steps.
    pub journal: &'a Journal,
}

impl Ctx<'_> {
    pub fn size(&self, model: &Model) -> Result<u64> {
        size_of(self.spill, model)
    }
}
