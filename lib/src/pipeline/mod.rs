//! The commands' work, as library functions: compress a row source into a
//! model, evaluate a model against data, decode a model into a dataset,
//! sweep many (T, P) at once.

pub mod compare;
mod compress;
pub mod correct;
mod decode;
mod evaluate;
pub mod exit_fit;
mod fit_pass;
mod fit_rows;
mod fit_state;
pub mod identity;
pub mod methods;
pub mod nmf_fit;
mod options;
mod quantize;
mod replay;
mod steps;
pub mod sweep;
pub mod sweep_report;
pub mod target;

pub use compress::{CompressStats, StageSeconds, compress, compress_resumable, identity};
pub use decode::{ModelRows, decode};
pub use evaluate::{EvalReport, evaluate};
pub use identity::Identity;
pub use options::{CompressOptions, EXIT_U_SHARE, SMALL_BASE, TINY_BASE, tucker_share};
