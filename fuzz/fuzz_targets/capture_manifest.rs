//! capture.json validation on arbitrary JSON: an error or a manifest whose
//! images fill the light grid exactly once, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sssfactor::capture::Manifest;

fuzz_target!(|data: &[u8]| {
    let Ok(json) = serde_json::from_slice::<serde_json::Value>(data) else {
        return;
    };
    if let Ok(m) = Manifest::from_json(std::path::Path::new("capture.json"), &json) {
        let [lw, lh] = m.lights;
        assert_eq!(m.images.len(), lw * lh);
        for (i, img) in m.images.iter().enumerate() {
            assert_eq!(img.index, [i % lw, i / lw]);
        }
    }
});
