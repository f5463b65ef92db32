//! Preprocessing of one row: channel mean, shift of the maximum to the first
//! offset, division by the maximum (the paper's §4.1).

mod align;

pub use align::{Aligner, RowAlign, ShiftMode};
