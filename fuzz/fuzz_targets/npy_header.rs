//! The `.npy` header parser on arbitrary bytes: an error or a header, never
//! a panic, and a header only when the claimed size is the file's.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sssfactor::dataset::{Layout, npy};

fuzz_target!(|data: &[u8]| {
    for layout in [Layout::Offset, Layout::Full] {
        if let Ok(h) = npy::parse_header(data, data.len() as u64, layout) {
            let bytes = h.shape.element_count().unwrap() * h.dtype.size() as u64;
            assert_eq!(bytes + h.data_offset as u64, data.len() as u64);
        }
    }
});
