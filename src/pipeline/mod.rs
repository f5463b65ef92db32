//! The commands' work, as library functions: compress a row source into a
//! model, evaluate a model against data, decode a model into a dataset.

mod compress;
mod fit_pass;
mod decode;
mod evaluate;

pub use compress::{CompressOptions, CompressStats, compress};
pub use decode::{ModelRows, decode};
pub use evaluate::{EvalReport, evaluate};
