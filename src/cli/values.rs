//! How the command line spells values, parsed into the library's types as
//! arguments are read: the library's enums through mirrors, sizes, windows,
//! durations, counts and generate's layouts through parsers.

use std::time::Duration;

use clap::ValueEnum;
use clap::builder::{EnumValueParser, TypedValueParser};

use sssfactor::capture::OnBadImage;
use sssfactor::dataset::Layout;
use sssfactor::model::Method;
use sssfactor::pipeline::sweep::SampleRows;
use sssfactor::preprocess::ShiftMode;
use sssfactor::solve::Solver;
use sssfactor::synth::Pattern;

/// The command line's spelling of a library enum: clap's `ValueEnum` on a
/// mirror (so the library needs no clap), mapped into the library's type
/// as the argument is parsed, so fields hold the library's own values.
macro_rules! mirror_enum {
    ($(#[$meta:meta])* $mirror:ident => $lib:ident { $($(#[$vmeta:meta])* $variant:ident,)* }) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
        pub enum $mirror {
            $($(#[$vmeta])* $variant,)*
        }
        impl From<$mirror> for $lib {
            fn from(value: $mirror) -> $lib {
                match value {
                    $($mirror::$variant => $lib::$variant,)*
                }
            }
        }
    };
}

mirror_enum! {
    /// `--method`, `--methods`: which representation.
    MethodArg => Method {
        Tucker,
        Peers,
        Nmf,
    }
}

/// Parses a mirror enum's names into the library's type.
pub fn lib_enum<M, L>() -> impl TypedValueParser<Value = L>
where
    M: ValueEnum + Clone + Send + Sync + 'static,
    L: From<M> + Clone + Send + Sync + 'static,
{
    EnumValueParser::<M>::new().map(L::from)
}

mirror_enum! {
    /// `--layout`.
    LayoutArg => Layout {
        /// `rd[iy, ix, dy, dx, c]`: offsets in a window around each light.
        Offset,
        /// `rd[iy, ix, yo, xo, c]`: the full matrix, one light per pixel; the
        /// window is cut while streaming (`--kernel`).
        Full,
    }
}

mirror_enum! {
    /// `--solver`.
    SolverArg => Solver {
        /// krylov when its state (the aligned means and its basis) and the model
        /// being built fit half of --mem-budget, else gram when its K x K matrices
        /// fit a quarter of it, else subspace.
        Auto,
        /// The paper's error-modelling power iteration: one pass per iteration.
        Rank1,
        /// Gram matrix + eigendecomposition: two passes, exact.
        Gram,
        /// Block Krylov over the aligned means kept in memory: two passes.
        Krylov,
        /// Randomized block subspace iteration: for very wide rows.
        Subspace,
    }
}

mirror_enum! {
    /// `--shift`.
    ShiftArg => ShiftMode {
        /// Rotate the window in y and x so the maximum lands at (0, 0).
        #[value(name = "2d")]
        TwoD,
        /// Rotate the linearized row (the paper's wording).
        Linear,
    }
}

mirror_enum! {
    /// `--on-bad-image`.
    OnBadImageArg => OnBadImage {
        /// Stop with an error naming the file.
        Error,
        /// Record the light as a zero row, and list it (`bad_images`).
        Zero,
    }
}

// A malformed value is a usage error (exit status 2) before any work
// starts, naming the option.

/// A size such as 512M, 2G or 1073741824.
pub fn size(text: &str) -> Result<u64, String> {
    sssfactor::budget::parse_size(text)
}

/// An output path whose extension, if it has one, is `ext` in any case:
/// a name that says another format than the one written is a usage error
/// (`compress -o x.npy` would write a `.sssf` file under a `.npy` name).
fn named(text: &str, ext: &str, what: &str) -> Result<std::path::PathBuf, String> {
    let path = std::path::PathBuf::from(text);
    match path.extension().map(|e| e.to_string_lossy()) {
        Some(e) if !e.eq_ignore_ascii_case(ext) => Err(format!(
            "this writes {what}, not .{e}: name it {}",
            path.with_extension(ext).display()
        )),
        _ => Ok(path),
    }
}

/// A `.sssf` output.
pub fn sssf_out(text: &str) -> Result<std::path::PathBuf, String> {
    named(text, "sssf", "a .sssf model")
}

/// A `.npy` output.
pub fn npy_out(text: &str) -> Result<std::path::PathBuf, String> {
    named(text, "npy", "an Rd dataset (.npy)")
}

/// An OpenEXR output.
pub fn exr_out(text: &str) -> Result<std::path::PathBuf, String> {
    named(
        text,
        "exr",
        "a linear float OpenEXR image (.exr; --png adds a PNG)",
    )
}

/// A PNG output.
pub fn png_out(text: &str) -> Result<std::path::PathBuf, String> {
    named(text, "png", "a PNG image")
}

/// An HTML output.
pub fn html_out(text: &str) -> Result<std::path::PathBuf, String> {
    named(text, "html", "an HTML page")
}

/// A window, K or KHxKW: both sides odd (the window is centred on the
/// light) and at least 1.
pub fn kernel(text: &str) -> Result<(usize, usize), String> {
    let (kh, kw) = pair(text)?;
    if kh % 2 == 0 || kw % 2 == 0 {
        return Err(format!(
            "{kh}x{kw}: a window's sides must be odd (centred on the light), e.g. {}x{}",
            kh | 1,
            kw | 1
        ));
    }
    Ok((kh, kw))
}

/// A size of at least one byte.
pub fn positive_size(text: &str) -> Result<u64, String> {
    match size(text)? {
        0 => Err("must be at least 1 byte".into()),
        n => Ok(n),
    }
}

/// N (square) or HxW.
pub fn pair(text: &str) -> Result<(usize, usize), String> {
    let bad = || format!("'{text}' is not N or HxW");
    let mut parts = text.split(['x', 'X']);
    let mut next = || -> Result<Option<usize>, String> {
        parts
            .next()
            .map(|p| p.trim().parse().map_err(|_| bad()))
            .transpose()
    };
    let a = next()?.ok_or_else(bad)?;
    let b = next()?.unwrap_or(a);
    if next()?.is_some() {
        return Err(bad());
    }
    Ok((a, b))
}

/// A number of seconds >= 0.
pub fn seconds(text: &str) -> Result<Duration, String> {
    let value: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("'{text}' is not a number"))?;
    Duration::try_from_secs_f64(value)
        .map_err(|_| format!("{value:?} is not a number of seconds >= 0"))
}

/// How compress quantizes: "off" (f32 sections, format version 1), "auto"
/// (the default budget), or a budget as a fraction or a percentage of the
/// model's MSE ("0.05", "5%").
pub fn quantize(text: &str) -> Result<Quantize, String> {
    let t = text.trim();
    let budget = match t {
        "off" => return Ok(Quantize::Off),
        "auto" => sssfactor::quant::DEFAULT_BUDGET,
        _ => {
            let (number, scale) = match t.strip_suffix('%') {
                Some(n) => (n, 0.01),
                None => (t, 1.0),
            };
            let v: f64 = number
                .trim()
                .parse()
                .map_err(|_| format!("'{text}' is not off, auto, a fraction or a percentage"))?;
            v * scale
        }
    };
    if !(budget > 0.0 && budget <= 10.0) {
        return Err(format!("a budget of {budget} is not a fraction in (0, 10]"));
    }
    Ok(Quantize::Budget(budget))
}

/// A parsed `--quantize`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Quantize {
    Off,
    Budget(f64),
}

impl Quantize {
    pub fn budget(self) -> Option<f64> {
        match self {
            Quantize::Off => None,
            Quantize::Budget(b) => Some(b),
        }
    }
}

/// A count of at least 1.
/// A finite number ≥ 0 (a tolerance, an error threshold): `nan` and
/// `inf` are refused, as a threshold of NaN passes every comparison.
pub fn finite_nonnegative(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        Ok(v) => Err(format!("{v} is not a finite number >= 0")),
        Err(_) => Err(format!("'{text}' is not a number")),
    }
}

/// A finite number > 0 (a scale, a white point).
pub fn finite_positive(text: &str) -> Result<f64, String> {
    match finite_nonnegative(text) {
        Ok(v) if v > 0.0 => Ok(v),
        Ok(v) => Err(format!("{v} is not a finite number > 0")),
        Err(e) => Err(e.replace(">= 0", "> 0")),
    }
}

/// Any finite number (a PSNR in dB).
pub fn finite(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(v) => Err(format!("{v} is not a finite number")),
        Err(_) => Err(format!("'{text}' is not a number")),
    }
}

pub fn at_least_one(text: &str) -> Result<usize, String> {
    match text.trim().parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(_) => Err(format!("'{text}' is not a whole number")),
    }
}

/// The rows a target run's sweep measures: auto, all, or a stride.
pub fn sweep_rows(text: &str) -> Result<SampleRows, String> {
    match text.trim() {
        "auto" => Ok(SampleRows::Auto),
        "all" => Ok(SampleRows::Every),
        s => match at_least_one(s) {
            Ok(1) => Ok(SampleRows::Every),
            Ok(n) => Ok(SampleRows::Stride(n)),
            Err(_) => Err(format!(
                "'{text}': auto, all, or N (one row in every N), e.g. 8"
            )),
        },
    }
}

/// A PNG enlargement: a whole factor from 1 to 64.
pub fn png_scale(text: &str) -> Result<usize, String> {
    let max = sssfactor::render::image::MAX_PNG_SCALE;
    match at_least_one(text)? {
        n if n > max => Err(format!("{n}: at most {max}")),
        n => Ok(n),
    }
}

/// generate's material layout: uniform, chessboardN or veins.
pub fn pattern(text: &str) -> Result<Pattern, String> {
    match text {
        "uniform" => Ok(Pattern::Uniform),
        "veins" => Ok(Pattern::Veins(24.0)),
        s if s.starts_with("chessboard") => s["chessboard".len()..]
            .parse()
            .map(Pattern::Chessboard)
            .map_err(|_| format!("'{s}': expected chessboardN, e.g. chessboard8")),
        s => Err(format!("'{s}' is not uniform, chessboardN or veins")),
    }
}
