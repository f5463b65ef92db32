//! The `.sssf` reader on arbitrary bytes, every method: an error or a model,
//! never a panic; a model that opens can be evaluated everywhere.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sssfactor::model::{AnyModel, Representation};

fuzz_target!(|data: &[u8]| {
    if let Ok(model) = AnyModel::from_bytes(std::path::Path::new("fuzz.sssf"), data) {
        let s = model.shape();
        if s.rows() <= 4096 {
            let mut scratch = model.scratch();
            let mut row = vec![0.0f32; s.row_len()];
            for r in 0..s.rows() {
                model.reconstruct_row(r, &mut scratch, &mut row);
            }
            let _ = model.albedo();
        }
    }
});
