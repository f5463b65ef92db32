//! What each subcommand does: validated options in, library calls, a summary
//! out (human text, or JSON with `--json`). `main.rs` only parses, runs and
//! maps errors to exit codes.
//!
//! One file a command (or a family): `compress.rs` (tucker), `baseline.rs`
//! (peers, nmf), `compare_methods.rs`, `sweep.rs` (sweep, compress --target-*),
//! `capture.rs` (convert, and the conversion compress does), `model.rs`
//! (decode, eval, inspect), `simulate.rs` (simulate, generate), `demo.rs`,
//! `render.rs` (render, compare, albedo), `export.rs`, `report.rs` (what every HTML report
//! shares). `driver.rs` runs every
//! checkpointed compression: signals, checkpoints, resume, temporary files,
//! the output.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::cli::args::{Cli, Command, InputLayout, NonFinite, SolverArgs};
use sssfactor::dataset::{FullWindow, Layout, NpyDataset, RowSource, ZeroNonFinite};
use sssfactor::error::{Error, Result};
use sssfactor::pipeline::CompressOptions;
use sssfactor::solve::BlockOptions;
use sssfactor::solve::rank1::Rank1Options;

mod baseline;
mod capture;
mod compare_methods;
mod compress;
mod demo;
mod driver;
mod export;
mod model;
mod render;
mod report;
mod simulate;
mod sweep;
mod target;

/// Runs one parsed command line.
pub fn run(cli: &Cli) -> Result<()> {
    // before any output is checked: no output may replace one of these
    for path in inputs(&cli.command) {
        sssfactor::input::record(path);
        sssfactor::input::record(&path.join("capture.json"));
    }
    match &cli.command {
        Command::Compress(a) => compress::compress(a, cli.quiet),
        Command::Convert(a) => capture::convert(a, cli.quiet),
        Command::Simulate(a) => simulate::simulate(a, cli.quiet),
        Command::Decode(a) => model::decode(a, cli.quiet),
        Command::Eval(a) => model::eval(a, cli.quiet),
        Command::Inspect(a) => model::inspect(a),
        Command::Demo(a) => demo::demo(a, cli.quiet),
        Command::Generate(a) => simulate::generate(a, cli.quiet),
        Command::Sweep(a) => sweep::sweep(a, cli.quiet),
        Command::CompareMethods(a) => compare_methods::compare_methods(a, cli.quiet),
        Command::Render(a) => render::render(a),
        Command::Compare(a) => render::compare(a),
        Command::Albedo(a) => render::albedo(a),
        Command::Export(a) => export::export(a, cli.quiet),
    }
}

/// The files and folders a command line names to be read.
fn inputs(command: &Command) -> Vec<&Path> {
    let mut paths: Vec<&Path> = match command {
        Command::Compress(a) => vec![&a.input],
        Command::Convert(a) => vec![&a.input],
        Command::Simulate(a) => a.scene.iter().map(Path::new).collect(),
        Command::Decode(a) => vec![&a.model],
        Command::Eval(a) => {
            let mut v: Vec<&Path> = vec![&a.model, &a.against];
            v.extend(a.render.iter().map(PathBuf::as_path));
            v
        }
        Command::Inspect(a) => vec![&a.model],
        Command::Demo(_) | Command::Generate(_) => vec![],
        Command::Sweep(a) => vec![&a.input],
        Command::CompareMethods(a) => vec![&a.input],
        Command::Render(a) => a
            .scene
            .iter()
            .chain(&a.material)
            .map(PathBuf::as_path)
            .collect(),
        Command::Compare(a) => vec![&a.reference, &a.test],
        Command::Albedo(a) => vec![&a.material],
        Command::Export(a) => vec![&a.material],
    };
    paths.retain(|p| !p.as_os_str().is_empty());
    paths
}

/// An output folder a command makes: removed again when the command ends
/// with it still empty (an option refused after it was made leaves nothing
/// behind); a folder that existed before is left as it was.
pub(super) struct OutputDir {
    path: PathBuf,
    made: Vec<PathBuf>,
}

impl OutputDir {
    pub fn create(path: &Path) -> Result<Self> {
        // the folders this call makes, outermost first
        let mut made = Vec::new();
        let mut p = Some(path);
        while let Some(dir) = p.filter(|d| !d.as_os_str().is_empty() && !d.exists()) {
            made.push(dir.to_path_buf());
            p = dir.parent();
        }
        made.reverse();
        std::fs::create_dir_all(path).map_err(|e| Error::io(path, e))?;
        Ok(OutputDir {
            path: path.to_path_buf(),
            made,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for OutputDir {
    fn drop(&mut self) {
        // innermost first; remove_dir refuses a folder that is not empty
        for dir in self.made.iter().rev() {
            if std::fs::remove_dir(dir).is_err() {
                break;
            }
        }
    }
}

pub(super) fn file_len(path: &Path) -> Result<u64> {
    std::fs::metadata(path)
        .map(|m| m.len())
        .map_err(|e| Error::io(path, e))
}

/// Opens an input dataset in the layout the command line names, reading
/// non-finite values as zero if asked to.
pub(super) fn open_input(path: &Path, layout: &InputLayout) -> Result<ZeroNonFinite<'static>> {
    if path.join("capture.json").is_file() {
        return Err(Error::Npy {
            path: path.into(),
            reason: "a capture folder, not a dataset: convert it first \
                     (sssfactor convert DIR -o DATA.npy --kernel K)"
                .into(),
        });
    }
    let source = open_layout(path, layout)?;
    Ok(ZeroNonFinite::new(
        source,
        layout.nonfinite == NonFinite::Zero,
    ))
}

pub(super) fn open_layout(path: &Path, layout: &InputLayout) -> Result<Box<dyn RowSource>> {
    match (layout.layout, &layout.kernel) {
        (Layout::Offset, None) => Ok(Box::new(NpyDataset::open(path)?)),
        (Layout::Offset, Some(_)) => Err(Error::Option {
            option: "--kernel",
            reason: "applies to --layout full only (an offset dataset has its kernel in its shape)"
                .into(),
        }),
        (Layout::Full, None) => Err(Error::Option {
            option: "--kernel",
            reason: "--layout full needs the window to cut, e.g. --kernel 31".into(),
        }),
        (Layout::Full, Some(kernel)) => Ok(Box::new(FullWindow::new(
            NpyDataset::open_layout(path, Layout::Full)?,
            *kernel,
        )?)),
    }
}

pub(super) fn print_json(value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value).expect("JSON values serialize");
    to_stdout(format_args!("{text}\n"))
}

/// `println!` that returns an error (see [`to_stdout`]) instead of
/// panicking when stdout cannot be written.
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::cli::commands::to_stdout(format_args!("{}\n", format_args!($($arg)*)))
    };
}
pub(super) use outln;

/// Writes to stdout, a failure being an error (a closed pipe or a full
/// disk is the reader's or the system's, never a panic: `main` exits
/// quietly on a closed pipe and reports anything else).
pub(crate) fn to_stdout(text: std::fmt::Arguments<'_>) -> Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    out.write_fmt(text)
        .and_then(|_| out.flush())
        .map_err(|e| Error::io(STDOUT, e))
}

/// The name stdout goes by in errors.
pub const STDOUT: &str = "<stdout>";

/// "wrote PATH (SIZE[, shape S])": how every summary of a written file
/// begins.
pub(super) struct Wrote<'a> {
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

/// compress's -T and -P when not given.
pub(super) const DEFAULT_TERMS: usize = 15;

pub(super) const DEFAULT_DEGREE: usize = 4;

/// The library's options for the command line's -T, -P, budget and solver.
pub(super) fn compress_options(
    terms: usize,
    degree: usize,
    mem_budget: u64,
    s: &SolverArgs,
) -> Result<CompressOptions> {
    Ok(CompressOptions {
        terms,
        degree,
        mem_budget,
        shift: s.shift,
        solver: s.solver,
        rank1: Rank1Options {
            tolerance: s.tolerance,
            max_iterations: s.max_iterations,
            seed: s.seed,
        },
        subspace: BlockOptions {
            oversampling: s.oversampling,
            seed: s.seed,
            ..Default::default()
        },
        quantize: None,
        exit_terms: 0,
    })
}

/// A written model's accuracy and size, in every compression's summary.
#[derive(Serialize)]
pub(super) struct Accuracy {
    pub rmse: f64,
    pub psnr: f64,
    pub relative_rmse: f64,
    pub max_abs_err: f64,
    pub compression_ratio: f64,
    pub original_bytes: u64,
    pub factored_bytes: u64,
}

impl Accuracy {
    /// The accuracy a model's header records, and its file's size against
    /// the data's as float32.
    pub fn of(h: &sssfactor::model::Header, original: u64, factored: u64) -> Self {
        Accuracy {
            rmse: h.fit.rmse,
            psnr: h.fit.psnr,
            relative_rmse: h.fit.relative_rmse,
            max_abs_err: h.fit.max_abs_err,
            compression_ratio: original as f64 / factored as f64,
            original_bytes: original,
            factored_bytes: factored,
        }
    }
}

impl std::fmt::Display for Accuracy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "  RMSE {:.4e}  PSNR {:.2} dB  relative RMSE {:.4e}  compression ratio {:.1}",
            self.rmse, self.psnr, self.relative_rmse, self.compression_ratio
        )
    }
}

/// A shape in a summary: [H, W, KH, KW, C].
pub(super) fn shape_array<S: serde::Serializer>(
    shape: &sssfactor::dataset::Shape,
    s: S,
) -> std::result::Result<S::Ok, S::Error> {
    shape.as_array().serialize(s)
}

/// Prints a command's summary: as JSON on stdout with `--json` (keys in
/// sorted order, as every summary has always printed them), else as the
/// human text of its `Display`. One value behind both, so they agree.
pub(super) fn emit(summary: &(impl Serialize + std::fmt::Display), json: bool) -> Result<()> {
    if json {
        print_json(&serde_json::to_value(summary).expect("summaries serialize"))
    } else {
        to_stdout(format_args!("{summary}"))
    }
}
