//! Image maps (a layout's, a pattern light's) on arbitrary bytes, as a PNG
//! and as an OpenEXR: an error, or a map of at most MAX_MAP_PIXELS pixels
//! whose values fill it and lie in [0, 1] for a PNG; the header's claim is
//! checked before any pixel is decoded.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sssfactor::simulate::layout::{MAX_MAP_PIXELS, read_map};

fuzz_target!(|data: &[u8]| {
    let dir = std::env::temp_dir();
    for ext in ["png", "exr"] {
        let path = dir.join(format!("sssfactor-fuzz-{}.{ext}", std::process::id()));
        std::fs::write(&path, data).expect("the temporary map is written");
        if let Ok((w, h, values)) = read_map(&path) {
            assert_eq!(values.len(), w * h);
            assert!((w * h) as u64 <= MAX_MAP_PIXELS);
            if ext == "png" {
                assert!(values.iter().all(|v| (0.0..=1.0).contains(v)));
            }
        }
        let _ = std::fs::remove_file(&path);
    }
});
