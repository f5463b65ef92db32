//! Scene files on arbitrary text: an error naming a key or line, or a
//! scene whose values passed every check, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sssfactor::simulate::Scene;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Scene::parse(std::path::Path::new("scene.toml"), text) {
        Ok(scene) => {
            let [h, w] = *scene.sample.grid.get_ref();
            assert!(h > 0 && w > 0 && h * w <= 1 << 26);
            assert!(scene.channels() > 0);
        }
        Err(e) => assert!(e.to_string().starts_with("scene.toml: ")),
    }
});
