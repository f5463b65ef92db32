//! sssfactor: measured heterogeneous subsurface scattering (Rd) in, compact
//! factored models out, streamed so that datasets larger than memory work.
//!
//! # Stages
//!
//! Data flows through these stages; each is a module:
//!
//! 1. **Row source** ([`dataset`], [`capture`]): an Rd dataset
//!    `rd[iy, ix, dy, dx, c]`, or a raw capture folder of EXR images,
//!    yields *rows* (everything lit from one point xi). A `.npy` file is
//!    memory-mapped ([`dataset::NpyDataset`]); [`stream`] cuts it into row
//!    blocks under a memory budget, read ahead by a reader thread and handed
//!    to rayon workers.
//! 2. **Preprocessing** ([`preprocess`]): each row's channel mean is shifted so
//!    its maximum comes first and divided by it (the paper's §4.1), on the fly
//!    in every pass.
//! 3. **Solver** ([`solve`]): the aligned matrix R''(xi, d), seen only as an
//!    operator over row blocks ([`solve::AlignedOperator`]), is factored into
//!    T terms g_j f_j(xi) h_j(d) (§4.2).
//! 4. **Colour fit** ([`fit`]): per row and channel, a degree-P polynomial of
//!    the reconstructed mean (§4.3).
//! 5. **Exit terms** (optional, beyond the paper: [`pipeline::exit_fit`],
//!    [`model::exit`]): a rank-S factorization of the remaining error seen
//!    from the exit point, which keeps veins and borders sharp there.
//! 6. **Quantization** ([`quant`], within the colour fit and the exit
//!    terms): sections stored as integer codes, each fit made against the
//!    codes it will be stored as (format 2).
//! 7. **Correction layer** (optional, for a point-wise bound:
//!    [`pipeline::correct`], [`model::correction`]): what the model leaves,
//!    coded per value in blocks of rows so that every decoded value lies
//!    within a bound of the data.
//! 8. **Model** ([`model`]): the factored model, its `.sssf` file (the
//!    [`container`]: written atomically, every byte checksummed), and what
//!    renderers ask of it.
//!
//! [`export`] fits a standard diffusion profile to every point for
//! renderers that take per-point parameters (pbrt, Mitsuba, Cycles).
//! [`simulate`] makes datasets with known truth from scenes; [`render`]
//! renders any material (a factored file or a dataset) under spot lights
//! and compares images, and measures a model's render error
//! ([`render::measure`]); [`report`] writes a run's one-page HTML report;
//! [`pipeline`] strings the stages together as library calls (compress,
//! evaluate, decode, sweep, the baselines, every method at every parameter,
//! and the target search: the smallest file meeting an RMSE or PSNR, or
//! the most accurate within a size, [`pipeline::target::search`]), each
//! run known by its typed [`pipeline::Identity`]; [`checkpoint`] lets a compression stop at the end
//! of any block of any pass and resume to the same bytes; [`npy_out`]
//! writes any row source as a `.npy`; [`input`] opens every file read
//! and [`output`] writes every file written; [`pause`] holds a run at a
//! named point for tests that kill it there.
//!
//! # What the caller owns
//!
//! The library has no command line, no progress bars and no global side
//! effects and names no flag (a refused option is an [`Error::Option`]
//! naming a typed [`Setting`], which a caller words): long calls report through a [`progress::Progress`] the caller
//! implements (or [`progress::Quiet`]), and the caller configures threads
//! once with [`threads::configure`] (without it, faer's dense kernels may
//! split across threads and the last bits of a result then depend on their
//! number). One piece of state is process-wide: the files read so far
//! ([`input`]), which no write of the process may replace. The `sssfactor` binary (package `sssfactor-cli`, the
//! repository's root) is one such caller.
//!
//! # Example
//!
//! ```
//! use sssfactor::{pipeline, synth::Synthetic};
//! let data = Synthetic::new((16, 16), (9, 9), 3, sssfactor::synth::Pattern::Chessboard(2));
//! let opts = pipeline::CompressOptions { terms: 6, degree: 3, ..Default::default() };
//! sssfactor::threads::configure(None).unwrap(); // once, before any work
//! let (model, stats) = pipeline::compress(&data, &opts, &sssfactor::progress::Quiet).unwrap();
//! assert!(model.header.fit.relative_rmse < 0.2);
//! let rd = model.rd((3, 4), (3, 5), 0); // Rd from xi = (3, 4) to xo = (3, 5), red
//! assert!(rd > 0.0);
//! let albedo = model.albedo(); // [H, W, C]
//! assert_eq!(albedo.shape(), &[16, 16, 3]);
//! # let _ = stats;
//! ```

#![deny(unsafe_code)]

pub mod budget;
pub mod capture;
pub mod checkpoint;
pub mod container;
pub mod dataset;
pub mod error;
pub mod export;
pub mod fit;
pub mod input;
pub mod kernels;
pub mod made_dirs;
pub mod metrics;
pub mod model;
pub mod npy_out;
pub mod output;
pub mod pause;
pub mod pipeline;
pub mod plot;
pub mod preprocess;
pub mod progress;
pub mod quant;
pub mod render;
pub mod report;
pub mod rng;
pub mod simulate;
pub mod solve;
pub mod stream;
pub mod synth;
pub mod threads;
pub mod timing;

pub use error::{Error, Result, Setting};

// The README's library example, compiled by `cargo test`.
#[cfg(doctest)]
#[doc = include_str!("../../README.md")]
struct ReadmeDoctests;
