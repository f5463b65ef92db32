//! What every command's summary shares: one value printed as human text or
//! as JSON (`--json`), stdout whose failures are errors, the "wrote PATH"
//! line, a model's accuracy and quantization, and the compress family's
//! HTML report.

use std::fmt;
use std::path::Path;

use serde::Serialize;

use super::job::Job;
use sssfactor::dataset::RowSource;
use sssfactor::error::{Error, Result};
use sssfactor::model::{Accuracy, FileSize, Header, Method, Quantization};
use sssfactor::render::image::FloatImage;
use sssfactor::render::measure::{self, RenderError};

pub(crate) fn print_json(value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value).expect("JSON values serialize");
    to_stdout(format_args!("{text}\n"))
}

/// `println!` that returns an error (see [`to_stdout`]) instead of
/// panicking when stdout cannot be written.
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::cli::commands::summary::to_stdout(format_args!("{}\n", format_args!($($arg)*)))
    };
}
pub(crate) use outln;

/// Writes to stdout, a failure being an error (a closed pipe or a full
/// disk is the reader's or the system's, never a panic: `main` exits
/// quietly on a closed pipe and reports anything else).
///
/// Every text goes out printable ([`crate::cli::words::printable`]): a name
/// from an untrusted file cannot send a control sequence to the terminal.
pub(crate) fn to_stdout(text: std::fmt::Arguments<'_>) -> Result<()> {
    use std::io::Write;
    let text = crate::cli::words::printable(&text.to_string());
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())
        .and_then(|_| out.flush())
        .map_err(|e| Error::io(STDOUT, e))
}

/// The name stdout goes by in errors.
pub const STDOUT: &str = "<stdout>";

/// "wrote PATH (SIZE[, shape S])": how every summary of a written file
/// begins.
pub(crate) struct Wrote<'a> {
    pub path: &'a Path,
    pub bytes: u64,
    pub shape: Option<sssfactor::dataset::Shape>,
}

impl std::fmt::Display for Wrote<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let size = sssfactor::budget::human(self.bytes);
        write!(f, "wrote {} ({size}", self.path.display())?;
        if let Some(shape) = self.shape {
            write!(f, ", shape {shape}")?;
        }
        f.write_str(")")
    }
}

/// What every compression's summary holds (compress, its baselines and its
/// target runs; each adds its own keys beside these): the files, the
/// model's shape, T and method, what the run cost, the file's accuracy and
/// size, its checkpoint.
#[derive(Serialize)]
pub(crate) struct Compressed<'a> {
    pub input: &'a Path,
    pub output: &'a Path,
    pub shape: [u64; 5],
    #[serde(rename = "T")]
    pub terms: usize,
    pub method: Method,
    pub solver: &'a str,
    pub passes: usize,
    pub seconds: f64,
    pub bytes_read: u64,
    #[serde(flatten)]
    pub accuracy: Accuracy,
    #[serde(flatten)]
    pub size: FileSize,
    pub checkpoint: Option<&'a Path>,
}

/// What a run cost: passes over the data, seconds, bytes read.
pub(crate) struct Cost {
    pub passes: usize,
    pub seconds: f64,
    pub bytes_read: u64,
}

impl<'a> Compressed<'a> {
    /// A job's file of header `h` (`factored` bytes; the data `original`
    /// bytes as float32), fitted by `solver` at `cost`.
    pub fn new(
        job: &'a Job,
        h: &Header,
        solver: &'a str,
        (original, factored): (u64, u64),
        cost: Cost,
        checkpoint: Option<&'a Path>,
    ) -> Self {
        Compressed {
            input: &job.input,
            output: &job.paths.output,
            shape: h.shape,
            terms: h.terms,
            method: h.method,
            solver,
            passes: cost.passes,
            seconds: cost.seconds,
            bytes_read: cost.bytes_read,
            accuracy: h.fit.accuracy(),
            size: FileSize::new(original, factored),
            checkpoint,
        }
    }

    /// "wrote PATH (SIZE)".
    pub fn wrote(&self) -> Wrote<'_> {
        Wrote {
            path: self.output,
            bytes: self.size.factored_bytes,
            shape: None,
        }
    }

    /// The accuracy line.
    pub fn accuracy_line(&self) -> AccuracyLine<'_> {
        AccuracyLine(&self.accuracy, &self.size)
    }

    /// GB/s read over the run.
    pub fn throughput_gb_s(&self) -> f64 {
        self.bytes_read as f64 / self.seconds.max(1e-9) / 1e9
    }
}

/// The line every compression's summary gives of its file: accuracy and
/// compression ratio.
pub(crate) struct AccuracyLine<'a>(pub &'a Accuracy, pub &'a FileSize);

impl fmt::Display for AccuracyLine<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let AccuracyLine(a, size) = self;
        writeln!(
            f,
            "  RMSE {:.4e}  PSNR {:.2} dB  relative RMSE {:.4e}  compression ratio {:.1}",
            a.rmse, a.psnr, a.relative_rmse, size.compression_ratio
        )
    }
}

/// A shape in a summary: [H, W, KH, KW, C].
pub(crate) fn shape_array<S: serde::Serializer>(
    shape: &sssfactor::dataset::Shape,
    s: S,
) -> std::result::Result<S::Ok, S::Error> {
    shape.as_array().serialize(s)
}

/// Prints a command's summary: as JSON on stdout with `--json` (keys in
/// sorted order, as every summary has always printed them), else as the
/// human text of its `Display`. One value behind both, so they agree.
pub(crate) fn emit(summary: &(impl Serialize + std::fmt::Display), json: bool) -> Result<()> {
    if json {
        print_json(&serde_json::to_value(summary).expect("summaries serialize"))
    } else {
        to_stdout(format_args!("{summary}"))
    }
}

/// A file's quantization in one line: "quantized: +0.9% MSE (budget 2%),
/// unquantized RMSE 3.8479e-4 ..."; with the number of exit terms the file
/// holds (an older file's unquantized error is measured before them).
pub(crate) struct QuantizedLine<'a>(pub &'a Quantization, pub usize);

impl fmt::Display for QuantizedLine<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let q = self.0;
        write!(
            f,
            "quantized: {:+.2}% MSE (budget {}%), unquantized RMSE {:.4e}",
            q.added_mse_fraction * 100.0,
            q.budget * 100.0,
            q.unquantized.rmse,
        )?;
        match q.tucker_added_mse_fraction {
            // a file of this build: the whole model's figures
            Some(tucker) => write!(
                f,
                " (the whole model; the Tucker terms alone {:+.2}%)",
                tucker * 100.0
            )?,
            None if self.1 > 0 => f.write_str(" (the Tucker terms, before exit terms)")?,
            None => {}
        }
        if q.limited_by == sssfactor::model::LimitedBy::Precision {
            f.write_str(", steps at f32 precision (the model is exact to rounding)")?;
        }
        if q.attempts > 1 {
            write!(f, ", {} fitting passes", q.attempts)?;
        }
        if q.rounds > 1 {
            write!(f, ", {} rounds (the exit terms' gain measured)", q.rounds)?;
        }
        if q.refined_rows > 0 {
            write!(f, ", {} rows with finer steps of their own", q.refined_rows)?;
        }
        Ok(())
    }
}

/// `--report`: the page of a compression, its summary and the file's
/// spot render beside the data's; `rendered` holds both where the run
/// made them already (a target run measures its choice's render error).
pub(crate) fn write_report<M: sssfactor::model::Representation>(
    job: &Job,
    summary: &dyn fmt::Display,
    data: &dyn RowSource,
    model: &M,
    label: &str,
    rendered: Option<(&measure::Reference, RenderError, FloatImage)>,
) -> Result<()> {
    let Some(path) = &job.paths.report else {
        return Ok(());
    };
    let made;
    let (reference, error, image) = match rendered {
        Some(r) => r,
        None => {
            let spot = measure::builtin("spot").expect("a built-in scene");
            made = measure::Reference::new(data, "spot", &spot)?;
            let (error, image) = made.render(model)?;
            (&made, error, image)
        }
    };
    let shown = super::report::Shown {
        label: label.to_string(),
        image,
        psnr: error.psnr,
    };
    let title = format!("sssfactor compress: {}", job.paths.output.display());
    super::report::compressed(&title, summary, &job.input, data.shape(), reference, shown)?
        .write(path, job.force)
}
