//! The commands' work, as library functions: compress a row source into a
//! model, evaluate a model against data, decode a model into a dataset,
//! sweep many (T, P) at once.

pub mod compare;
mod compress;
mod decode;
mod evaluate;
pub mod exit_fit;
mod fit_pass;
mod fit_rows;
pub mod identity;
pub mod nmf_fit;
mod quantize;
mod steps;
pub mod sweep;
pub mod sweep_report;
pub mod target;

pub use compress::{
    CompressOptions, CompressStats, EXIT_U_SHARE, compress, compress_resumable, identity,
    tucker_share,
};
pub use decode::{ModelRows, decode};
pub use evaluate::{EvalReport, evaluate};
pub use identity::Identity;
