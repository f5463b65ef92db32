//! `eval`: one pass over the data beside the model's reconstruction, and
//! the render error under each scene asked for (each render reads only the
//! rows its lights reach).

use std::time::Instant;

use crate::progress::Progress;
use serde::Serialize;

use crate::dataset::RowSource;
use crate::error::{Error, Result};
use crate::metrics::ErrorSums;
use crate::model::{Accuracy, FileSize, Representation};
use crate::render::RenderScene;
use crate::render::measure::{RenderError, render_error};
use crate::stream::{BlockPlan, run_pass};

/// Accuracy of a model against a dataset (the JSON of `eval`).
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    #[serde(flatten)]
    pub accuracy: Accuracy,
    /// The file's bytes against the data's as float32.
    #[serde(flatten)]
    pub size: FileSize,
    pub data_max: f64,
    pub data_rms: f64,
    pub entries: u64,
    pub passes: usize,
    pub seconds: f64,
    /// Each scene's render of the model against the same render of the
    /// data ([`crate::render::measure`]), in the order asked.
    pub renders: Vec<RenderError>,
}

/// Measures `model` against `data`, and its render under each of `scenes`
/// (name, scene) against the data's; `factored_bytes` is the model file's
/// size.
pub fn evaluate<M: Representation>(
    model: &M,
    data: &dyn RowSource,
    factored_bytes: u64,
    mem_budget: u64,
    scenes: &[(String, RenderScene)],
    progress: &dyn Progress,
) -> Result<EvalReport> {
    let start = Instant::now();
    let shape = data.shape();
    if shape != model.shape() {
        return Err(Error::Mismatch {
            what: "eval: dataset and model shapes",
            left: format!("dataset {shape} ({})", data.name()),
            right: format!("model {}", model.shape()),
        });
    }
    let row_len = shape.row_len();
    let plan = BlockPlan::within(
        &shape,
        mem_budget,
        model.resident_bytes(),
        "the model being evaluated",
        row_len as u64 * 4 + shape.offsets() as u64 * 8,
    )?;
    let mut acc = ErrorSums::default();
    progress.stage("eval");
    run_pass(
        data,
        &plan,
        progress,
        |chunk| {
            let mut s = ErrorSums::default();
            let mut scratch = model.scratch();
            let mut recon = vec![0.0f32; chunk.data.len()];
            model.reconstruct_rows(chunk.first_row, &mut scratch, &mut recon);
            for (raw, recon) in chunk
                .data
                .chunks_exact(row_len)
                .zip(recon.chunks_exact(row_len))
            {
                s.add_row(raw, recon);
            }
            Ok(s)
        },
        |s| {
            acc.merge(&s);
            Ok(())
        },
    )?;
    let entries = shape.element_count().unwrap_or(0);
    let stats = acc.stats(entries, 0);
    if !scenes.is_empty() {
        progress.stage("render error");
    }
    let renders = scenes
        .iter()
        .map(|(name, scene)| render_error(model, data, name, scene))
        .collect::<Result<_>>()?;
    let original_bytes = shape.f32_bytes();
    Ok(EvalReport {
        accuracy: stats.accuracy(),
        size: FileSize::new(original_bytes, factored_bytes),
        data_max: stats.data_max,
        data_rms: stats.data_rms,
        entries,
        passes: 1,
        seconds: start.elapsed().as_secs_f64(),
        renders,
    })
}
