//! Inputs that amplify (docs/robustness.md): scene files whose TOML tree
//! or lights grow far beyond their text, image maps whose header claims
//! more pixels than a map may hold, multi-part OpenEXR images. Each is
//! refused by name, within 300 MiB, before the work it would cause.

mod common;

use std::path::Path;

use common::cli::s;
use common::hostile::{Fixture, measured, refused_within};

/// A grayscale PNG of `w` x `h` zero pixels, streamed (its samples never
/// held whole).
fn png_claiming(path: &Path, w: u32, h: u32) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut enc = png::Encoder::new(file, w, h);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().unwrap();
    let mut stream = writer.stream_writer().unwrap();
    let row = vec![0u8; w as usize];
    for _ in 0..h {
        std::io::Write::write_all(&mut stream, &row).unwrap();
    }
    stream.finish().unwrap();
}

#[test]
fn scenes_and_image_maps_that_amplify_are_refused_within_300_mib() {
    let f = Fixture::new();
    let example = std::fs::read_to_string(f.path("spot.toml")).unwrap();
    let (model, out) = (f.p("m.sssf"), f.p("r.exr"));
    let render = |scene: &str| {
        measured(&[
            "render",
            scene,
            "--material",
            &model,
            "-o",
            &out,
            "--mem-budget",
            "64M",
        ])
    };
    // 2 MiB of empty arrays (a TOML tree is ~100x its text)
    let arrays = f.p("arrays.toml");
    std::fs::write(
        &arrays,
        format!("zz = [{}]\n{example}", "[],".repeat(700_000)),
    )
    .unwrap();
    refused_within(
        &render(&arrays),
        1,
        &["arrays.toml", "more than 1.0 MiB allows"],
    );
    // many lights, in a scene small enough to parse
    let point = "[[light]]\ntype = \"point\"\nposition = [0.5, 0.5, 1.0]\nintensity = [1, 1, 1]\n";
    let lights = f.p("lights.toml");
    std::fs::write(&lights, point.repeat(300)).unwrap();
    refused_within(&render(&lights), 1, &["lights.toml", "300 lights"]);
    std::fs::write(&lights, point.repeat(200)).unwrap();
    assert_eq!(render(&lights).code, Some(0), "200 lights render");
    std::fs::remove_file(&out).unwrap();
    // a pattern whose PNG claims more pixels than a map may hold
    png_claiming(&f.path("wide.png"), 1 << 24, 2);
    let pattern = f.p("pattern.toml");
    std::fs::write(
        &pattern,
        "[[light]]\ntype = \"pattern\"\nimage = \"wide.png\"\nintensity = [1, 1, 1]\n",
    )
    .unwrap();
    refused_within(&render(&pattern), 1, &["wide.png", "16777216 x 2"]);
    assert!(!Path::new(&out).exists());
}

#[test]
fn a_multi_part_exr_is_refused_as_such() {
    use exr::prelude::*;
    let f = Fixture::new();
    let cap = f.capture();
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cap.join("capture.json")).unwrap()).unwrap();
    let first = cap.join(m["images"][0]["file"].as_str().unwrap());
    let image = read_all_flat_layers_from_file(&first).unwrap();
    let layer = image.layer_data[0].clone();
    // the image twice over, as two parts; the second at another size
    let small = Layer::new(
        (2, 2),
        LayerAttributes::named("second"),
        Encoding::FAST_LOSSLESS,
        AnyChannels::sort(vec![AnyChannel::new("Y", FlatSamples::F32(vec![0.0; 4]))].into()),
    );
    let two = Image::from_layers(image.attributes.clone(), vec![layer.clone(), small]);
    two.write().to_file(&first).unwrap();
    let r = measured(&["convert", &s(&cap), "-o", &f.p("c.npy"), "--kernel", "5"]);
    refused_within(&r, 1, &["multi-part OpenEXR of 2 parts"]);
    assert!(!f.path("c.npy").exists());
}

#[test]
fn a_scene_whose_numbers_overflow_the_render_is_named_for_them() {
    let f = Fixture::new();
    let example = std::fs::read_to_string(f.path("spot.toml")).unwrap();
    let out = f.p("r.exr");
    for (name, from, to) in [
        ("area.toml", "cell_area = 1.0", "cell_area = 1e300"),
        (
            "bright.toml",
            "intensity = [1.0, 1.0, 1.0]",
            "intensity = [1e300, 1.0, 1.0]",
        ),
    ] {
        assert!(example.contains(from));
        std::fs::write(f.path(name), example.replace(from, to)).unwrap();
        let r = measured(&[
            "render",
            &f.p(name),
            "--material",
            &f.p("m.sssf"),
            "-o",
            &out,
        ]);
        refused_within(&r, 1, &[name, "leave float32"]);
        assert!(!Path::new(&out).exists());
        // a render error measured under it (eval), likewise: not NaN
        let r = measured(&[
            "eval",
            &f.p("m.sssf"),
            "--against",
            &f.p("d.npy"),
            "--render",
            &f.p(name),
        ]);
        refused_within(&r, 1, &[name, "leave float32"]);
    }
}
