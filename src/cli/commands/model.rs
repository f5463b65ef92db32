//! `decode`, `eval` and `inspect`: what a `.sssf` file holds and how close
//! it is to its data.

use std::fmt;
use std::path::Path;
use std::time::Instant;

use serde::Serialize;
use serde_json::Value;

use super::files::{file_len, open_input};
use super::summary::{Wrote, emit};
use crate::cli::args::{DecodeArgs, EvalArgs, InspectArgs};
use crate::cli::bars::rows_bar;
use sssfactor::budget::human;
use sssfactor::dataset::Fingerprint;
use sssfactor::dataset::Shape;
use sssfactor::error::Result;
use sssfactor::model::{AnyModel, FitStats, Header, Method, NmfInfo, Representation, SectionSize};
use sssfactor::pipeline::{self, EvalReport};
use sssfactor::preprocess::ShiftMode;
use sssfactor::render::RenderScene;
use sssfactor::render::measure;
use sssfactor::solve::SolverReport;

pub(super) fn decode(a: &DecodeArgs, quiet: bool) -> Result<()> {
    let start = Instant::now();
    let model = AnyModel::open_within(&a.model, a.budget.mem_budget)?;
    let bar = rows_bar(quiet || a.json);
    let bytes = pipeline::decode(&model, &a.output, a.force, a.budget.mem_budget, &bar)?;
    bar.finish_and_clear();
    let summary = Written {
        output: &a.output,
        shape: model.shape(),
        bytes,
        seconds: start.elapsed().as_secs_f64(),
    };
    emit(&summary, a.json)?;
    Ok(())
}

/// What `decode` reports.
#[derive(Serialize)]
struct Written<'a> {
    output: &'a Path,
    #[serde(serialize_with = "super::summary::shape_array")]
    shape: Shape,
    bytes: u64,
    seconds: f64,
}

impl fmt::Display for Written<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} in {:.2} s",
            Wrote {
                path: self.output,
                bytes: self.bytes,
                shape: Some(self.shape),
            },
            self.seconds
        )
    }
}

pub(super) fn eval(a: &EvalArgs, quiet: bool) -> Result<()> {
    let model = AnyModel::open_within(&a.model, a.budget.mem_budget)?;
    let data = open_input(&a.against, &a.input_layout)?;
    let scenes = eval_scenes(a)?;
    let bar = rows_bar(quiet || a.json);
    let report = pipeline::evaluate(
        &model,
        &data,
        file_len(&a.model)?,
        a.budget.mem_budget,
        &scenes,
        &bar,
    )?;
    bar.finish_and_clear();
    let summary = Evaluated {
        report,
        model: &a.model,
        against: &a.against,
    };
    emit(&summary, a.json)?;
    Ok(())
}

/// The scenes `eval` renders: those named by `--render` (a built-in name
/// unless a file of that name exists), both built-ins without it, none with
/// `--no-render`. Scene files are read and checked before the pass.
fn eval_scenes(a: &EvalArgs) -> Result<Vec<(String, RenderScene)>> {
    if a.no_render {
        return Ok(Vec::new());
    }
    measure::scenes(&a.render)
}

/// What `eval` reports: the library's report (the JSON), with the files
/// named in the text.
#[derive(Serialize)]
struct Evaluated<'a> {
    #[serde(flatten)]
    report: EvalReport,
    #[serde(skip)]
    model: &'a Path,
    #[serde(skip)]
    against: &'a Path,
}

impl fmt::Display for Evaluated<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = &self.report;
        writeln!(
            f,
            "{} against {}",
            self.model.display(),
            self.against.display()
        )?;
        writeln!(f, "  RMSE           {:.6e}", r.accuracy.rmse)?;
        writeln!(
            f,
            "  PSNR           {:.2} dB (peak {:.4e})",
            r.accuracy.psnr, r.data_max
        )?;
        writeln!(f, "  relative RMSE  {:.6e}", r.accuracy.relative_rmse)?;
        writeln!(f, "  max abs error  {:.6e}", r.accuracy.max_abs_err)?;
        writeln!(
            f,
            "  compression    {:.1}x ({} -> {})",
            r.size.compression_ratio,
            human(r.size.original_bytes),
            human(r.size.factored_bytes)
        )?;
        for e in &r.renders {
            writeln!(
                f,
                "  render {}: PSNR {:.2} dB, RMSE {:.4e} (peak {:.4e}, max error {:.4e}; {} light points lit)",
                e.scene, e.psnr, e.rmse, e.peak, e.max_abs_err, e.lit_points
            )?;
        }
        Ok(())
    }
}

/// What `inspect` reports of a checkpoint: which run it belongs to and how
/// far it got (values as its verified header holds them).
#[derive(Serialize)]
struct CheckpointView<'a> {
    #[serde(skip)]
    path: &'a Path,
    format: &'a Value,
    version: &'a Value,
    stage: &'a Value,
    sequence: &'a Value,
    passes: &'a Value,
    bytes_read: &'a Value,
    next_row: &'a Value,
    identity: &'a Value,
}

impl<'a> CheckpointView<'a> {
    fn new(path: &'a Path, header: &'a Value) -> Self {
        CheckpointView {
            path,
            format: &header["format"],
            version: &header["version"],
            stage: &header["stage"],
            sequence: &header["sequence"],
            passes: &header["passes"],
            bytes_read: &header["bytes_read"],
            next_row: &header["meta"]["next_row"],
            identity: &header["identity"],
        }
    }
}

impl fmt::Display for CheckpointView<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{}: checkpoint of an interrupted compression",
            self.path.display()
        )?;
        writeln!(
            f,
            "  stage {}, row {} of the pass in progress, {} passes done, checkpoint {}",
            self.stage, self.next_row, self.passes, self.sequence
        )?;
        writeln!(f, "  run: {}", self.identity)
    }
}

pub(super) fn inspect(a: &InspectArgs) -> Result<()> {
    // the header and table only: nothing is decompressed, whatever the
    // header claims
    let (header, sections) = match sssfactor::model::read_header(&a.model) {
        Ok(read) => read,
        Err(e) => {
            // a checkpoint is a container too: say what it is rather than fail
            if let Ok(header) = sssfactor::checkpoint::read_header(&a.model) {
                emit(&CheckpointView::new(&a.model, &header), a.json)?;
                return Ok(());
            }
            return Err(e);
        }
    };
    let summary = Inspected::new(&a.model, &header, file_len(&a.model)?, &sections);
    emit(&summary, a.json)?;
    Ok(())
}

/// What `inspect` reports of a `.sssf` file: its header's fields, the
/// container's version, and the sizes of the file and its sections.
#[derive(Serialize)]
struct Inspected<'a> {
    #[serde(skip)]
    path: &'a Path,
    #[serde(skip)]
    header: &'a Header,
    format: &'a str,
    format_version: String,
    method: Method,
    #[serde(rename = "T")]
    terms: usize,
    #[serde(rename = "P")]
    degree: usize,
    shape: [u64; 5],
    shift: ShiftMode,
    basis: &'a str,
    solver: &'a str,
    passes: usize,
    solver_report: &'a SolverReport,
    fit: &'a FitStats,
    input: Option<&'a Fingerprint>,
    created_by: &'a str,
    file_bytes: u64,
    sections: &'a [SectionSize],
    nmf: Option<&'a NmfInfo>,
    /// How the sections were quantized (null: f32 sections, version 1).
    quantization: Option<&'a sssfactor::model::Quantization>,
    /// S, the exit terms the file holds (0: the paper's model).
    exit_terms: usize,
    /// The correction layer (null: none).
    correction: Option<&'a sssfactor::model::CorrectionInfo>,
}

impl<'a> Inspected<'a> {
    fn new(path: &'a Path, h: &'a Header, file_bytes: u64, sections: &'a [SectionSize]) -> Self {
        Inspected {
            path,
            header: h,
            format: &h.format,
            format_version: format!(
                "{}.{}",
                if h.quantization.is_some() {
                    sssfactor::container::MAJOR_QUANTIZED
                } else {
                    sssfactor::container::MAJOR
                },
                sssfactor::container::MINOR
            ),
            method: h.method,
            terms: h.terms,
            degree: h.degree,
            shape: h.shape,
            shift: h.shift,
            basis: &h.basis,
            solver: &h.solver.name,
            passes: h.passes,
            solver_report: &h.solver,
            fit: &h.fit,
            input: h.input.as_ref(),
            created_by: &h.created_by,
            file_bytes,
            sections,
            nmf: h.nmf.as_ref(),
            quantization: h.quantization.as_ref(),
            exit_terms: h.exit_terms,
            correction: h.correction.as_ref(),
        }
    }
}

impl fmt::Display for Inspected<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let h = self.header;
        writeln!(
            f,
            "{}: {} bytes, format {}, {}",
            self.path.display(),
            self.file_bytes,
            self.format_version,
            h.created_by
        )?;
        if h.nmf.is_some() {
            writeln!(
                f,
                "  method {}  K {} per channel  shape {}",
                h.method,
                h.terms,
                h.shape()
            )?;
        } else {
            writeln!(
                f,
                "  method {}  T {}  P {}  shape {}  shift {}",
                h.method,
                h.terms,
                h.degree,
                h.shape(),
                h.shift
            )?;
        }
        writeln!(
            f,
            "  solver {} (tolerance {:e}, max {} iterations), {} passes, {} effective terms",
            h.solver.name,
            h.solver.tolerance,
            h.solver.max_iterations,
            h.passes,
            h.solver.effective_terms
        )?;
        writeln!(
            f,
            "  fit: RMSE {:.4e}  PSNR {:.2} dB  relative {:.4e}",
            h.fit.rmse, h.fit.psnr, h.fit.relative_rmse
        )?;
        if let Some(n) = &h.nmf {
            writeln!(
                f,
                "  HALS: {} iterations ({}), loss weight profile^{}",
                n.iterations,
                if n.converged {
                    "converged"
                } else {
                    "stopped at --nmf-iterations"
                },
                n.weight_exponent
            )?;
        }
        if let Some(c) = &h.correction {
            writeln!(
                f,
                "  correction layer: every value within {:e} of the data; blocks of {} rows, \
                 {} bytes, {} codes not 0 (the model alone: RMSE {:.4e}, largest error {:.3e})",
                c.max_abs_error,
                c.block_rows,
                c.data_bytes,
                c.nonzero,
                c.model_fit.rmse,
                c.model_fit.max_abs_err
            )?;
        }
        if let Some(q) = &h.quantization {
            writeln!(f, "  {}", super::summary::QuantizedLine(q, h.exit_terms))?;
            let range = |v: &[f64]| {
                (
                    v.iter().copied().fold(f64::INFINITY, f64::min),
                    v.iter().copied().fold(0.0, f64::max),
                )
            };
            let (h0, h1) = range(&q.h_steps);
            if h.nmf.is_some() {
                let (w0, w1) = range(&q.w_steps);
                writeln!(
                    f,
                    "  steps: w {w0:.3e}..{w1:.3e}  h {h0:.3e}..{h1:.3e} (per channel and term)"
                )?;
            } else {
                writeln!(
                    f,
                    "  steps: f {:.3e}  beta {:.3e}  h {h0:.3e}..{h1:.3e} (Rd units; row maxima {} bits)",
                    q.f_step, q.beta_step, q.row_max_bits
                )?;
            }
        }
        writeln!(
            f,
            "  {:<10} {:>12} {:>12}  {:<6} predictor",
            "section", "stored", "raw", "type"
        )?;
        for s in self.sections {
            let predictor = s
                .predictor
                .map_or("-".to_string(), |p| format!("{p:?}").to_lowercase());
            writeln!(
                f,
                "  {:<10} {:>12} {:>12}  {:<6} {predictor}",
                s.name, s.stored_bytes, s.raw_bytes, s.element
            )?;
        }
        Ok(())
    }
}
