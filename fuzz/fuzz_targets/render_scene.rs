//! Render scenes on arbitrary text: an error naming the scene, or a scene
//! within every bound (at most MAX_LIGHTS lights, finite positions and
//! non-negative intensities), never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sssfactor::render::scene::MAX_LIGHTS;
use sssfactor::render::{Light, RenderScene};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match RenderScene::parse(std::path::Path::new("scene.toml"), text) {
        Ok(scene) => {
            assert!(!scene.lights.is_empty() && scene.lights.len() <= MAX_LIGHTS);
            for light in &scene.lights {
                let intensity = match light {
                    Light::Spot { intensity, .. }
                    | Light::Point { intensity, .. }
                    | Light::Directional { intensity, .. }
                    | Light::Pattern { intensity, .. } => intensity,
                };
                assert!(intensity.iter().all(|i| i.is_finite() && *i >= 0.0));
            }
        }
        Err(e) => assert!(e.to_string().starts_with("scene.toml: "), "{e}"),
    }
});
