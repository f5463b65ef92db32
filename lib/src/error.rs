//! The library's error type: every variant names the file, row, key or option
//! it is about, so that a message is enough to find the problem.

use std::path::PathBuf;

/// Everything that can go wrong in the library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An operating-system error on a named file.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    /// An output that is one of the command's own inputs (the same file,
    /// through any path or link).
    #[error(
        "{}: {}: an output never replaces a file the command reads, even with \
         --force; choose another output",
        output.display(), same_file(output, input)
    )]
    InputAsOutput { output: PathBuf, input: PathBuf },

    /// One file named as two of a command's outputs (one would replace the
    /// other): refused before anything is written.
    #[error(
        "{}: named as two outputs ({first} and {second}): each output needs a name of its own",
        path.display()
    )]
    OutputTwice {
        path: PathBuf,
        first: String,
        second: String,
    },

    /// A `.npy` file whose header or size is not an Rd dataset we can read.
    #[error("{}: not a readable Rd dataset: {reason}", path.display())]
    Npy { path: PathBuf, reason: String },

    /// A value in the data that the model cannot represent.
    #[error(
        "{source_name}: {what} at row (iy={iy}, ix={ix}), offset (dy={dy}, dx={dx}), channel {channel}"
    )]
    BadValue {
        source_name: String,
        what: String,
        iy: usize,
        ix: usize,
        dy: usize,
        dx: usize,
        channel: usize,
    },

    /// A measured value past the limit a script set (`compare --fail-above`).
    #[error("{what} {value:e} exceeds {option} {limit:e}")]
    Threshold {
        what: &'static str,
        option: &'static str,
        value: f64,
        limit: f64,
    },

    /// A chart that could not be drawn.
    #[error("drawing a plot: {0}")]
    Plot(String),

    /// A capture folder's manifest or image that cannot be used: the path
    /// is the manifest (the reason names the key) or the image.
    #[error("{}: {reason}", path.display())]
    Capture { path: PathBuf, reason: String },

    /// A scene (file or preset) that cannot be simulated; the reason names
    /// the key and, where the file has it, the line.
    #[error("{}: {reason}", path.display())]
    Scene { path: PathBuf, reason: String },

    /// A `.sssf` file that is truncated, corrupted or of an unknown version.
    #[error("{}: not a valid .sssf file: {reason}", path.display())]
    Format { path: PathBuf, reason: String },

    /// An option value that cannot be used, and the setting it is (a
    /// caller words it: the `sssfactor` binary as its flag).
    #[error("invalid {option}: {reason}")]
    Option { option: Setting, reason: String },

    /// A setting the input needs that was not given, and why it is needed.
    #[error("{option} is needed: {reason}")]
    Missing { option: Setting, reason: String },

    /// The memory budget cannot hold what a stage must keep resident.
    #[error(
        "a memory budget of {budget} bytes is too small: this stage needs at least {needed} \
         bytes ({what})"
    )]
    Budget {
        budget: u64,
        needed: u64,
        what: String,
    },

    /// Two inputs that must describe the same data do not.
    #[error("{what}: {left} does not match {right}")]
    Mismatch {
        what: &'static str,
        left: String,
        right: String,
    },

    /// A checkpoint that cannot be used: unreadable, of another version, or
    /// a run's state that does not fit this run.
    #[error("{}: cannot resume from this checkpoint: {reason}", path.display())]
    Checkpoint { path: PathBuf, reason: String },

    /// A checkpoint of a different run: the input or an option changed.
    #[error(
        "{}: the checkpoint belongs to a different run ({differences}); \
         rerun with the original input and options, or start over with --force",
        path.display()
    )]
    CheckpointMismatch { path: PathBuf, differences: String },

    /// A checkpoint of an earlier run of the same output exists, and this
    /// run neither resumes it nor discards it.
    #[error(
        "{}: an interrupted run of this output left this checkpoint; \
         add --resume to continue it, or --force to start over",
        path.display()
    )]
    CheckpointExists { path: PathBuf },

    /// The checkpoint of this output is being written by a live run (it
    /// holds the file's lock).
    #[error(
        "{}: a running compression of this output is writing this checkpoint; wait for it \
         to finish, or stop it (Ctrl-C) and continue with --resume",
        path.display()
    )]
    CheckpointInUse { path: PathBuf },

    /// The run stopped on request (SIGINT, SIGTERM) at the end of a unit of
    /// work, after writing a checkpoint if it keeps them.
    #[error("interrupted{}", match checkpoint {
        Some(p) => format!("; progress saved in {}", p.display()),
        None => " (no checkpoint: --no-checkpoint)".into(),
    })]
    Interrupted { checkpoint: Option<PathBuf> },

    /// A dense linear-algebra routine failed to converge.
    #[error("linear algebra failure in {stage}: {detail}")]
    Numeric { stage: &'static str, detail: String },
}

/// "is an input of this command", or which input it is the same file as.
fn same_file(output: &std::path::Path, input: &std::path::Path) -> String {
    if output == input {
        "is an input of this command".into()
    } else {
        format!("is the same file as the input {}", input.display())
    }
}

impl Error {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// A setting an [`Error::Option`] is about, in the library's own terms; a
/// caller words it as its own (the `sssfactor` binary as the flag that
/// sets it: `-T`, `--quantize`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Setting {
    /// T, the number of Tucker terms (or the T a sweep or search tries).
    Terms,
    /// P, the degree of the colour polynomials (or the P tried).
    Degree,
    /// The rank1 solver's tolerance.
    Tolerance,
    /// The rank1 solver's iteration limit.
    MaxIterations,
    /// The block solvers' oversampling.
    Oversampling,
    /// The quantization budget.
    Quantize,
    /// A baseline's rank per channel.
    Rank,
    /// A baseline fit's tolerance.
    NmfTolerance,
    /// A baseline fit's iteration limit.
    NmfIterations,
    /// The number of worker threads.
    Threads,
    /// The window cut from a full matrix or cropped around each light.
    Kernel,
    /// Continuing from a checkpoint.
    Resume,
    /// A target RMSE.
    TargetRmse,
    /// A target PSNR.
    TargetPsnr,
    /// A target PSNR of a render.
    TargetRenderPsnr,
    /// A target file size.
    MaxBytes,
    /// The point-wise error bound of a correction layer.
    MaxAbsError,
    /// A setting only the caller has, named as the caller names it (the
    /// library never makes one).
    Caller(&'static str),
}

impl std::fmt::Display for Setting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Setting::Terms => "number of terms T",
            Setting::Degree => "polynomial degree P",
            Setting::Tolerance => "solver tolerance",
            Setting::MaxIterations => "solver iteration limit",
            Setting::Oversampling => "oversampling",
            Setting::Quantize => "quantization budget",
            Setting::Rank => "rank per channel",
            Setting::NmfTolerance => "baseline tolerance",
            Setting::NmfIterations => "baseline iteration limit",
            Setting::Threads => "number of threads",
            Setting::Kernel => "window",
            Setting::Resume => "resume",
            Setting::TargetRmse => "target RMSE",
            Setting::TargetPsnr => "target PSNR",
            Setting::TargetRenderPsnr => "target render PSNR",
            Setting::MaxBytes => "largest file size",
            Setting::MaxAbsError => "point-wise error bound",
            Setting::Caller(name) => name,
        })
    }
}
