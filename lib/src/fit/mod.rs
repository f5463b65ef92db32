//! Colour regression (the paper's §4.3, equations 4–6): per row and per
//! channel, channel / row-maximum as a degree-P polynomial of the
//! reconstructed normalized mean.

mod gram;
mod householder;
mod lstsq;
mod moments;
pub mod poly;

pub use lstsq::{RowFitter, fit_row};
