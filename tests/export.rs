//! `export`: on simulated homogeneous materials with known coefficients the
//! maps give back the values the coefficients imply (the albedo within 1%
//! of the dipole's reflectance integrated here over the plane, the mean
//! free path within 5% of 1/(σa + σs')); on a chessboard each square shows
//! its material; a compressed file exports as its dataset does; and the
//! scenes parse (pbrt-v4's syntax by a small tokenizer here; the Mitsuba
//! XML and the Blender script by python3, and by Mitsuba and Blender where
//! they are installed).

mod common;

use std::path::Path;
use std::process::Command;

use common::cli::{ok, run, s};
use serde_json::Value;
use sssfactor::render::image::FloatImage;
use sssfactor::simulate::dipole::Medium;

/// Jensen et al. 2001, Fig. 5 (1/mm), as the presets hold them.
const MARBLE: ([f64; 3], [f64; 3]) = ([0.0021, 0.0041, 0.0071], [2.19, 2.62, 3.00]);
const SKIN: ([f64; 3], [f64; 3]) = ([0.032, 0.17, 0.48], [0.74, 0.88, 1.01]);
const PITCH: f64 = 0.5;

/// The dipole's diffuse reflectance over the whole plane, by quadrature
/// (independent of the closed form the export uses).
fn integrated(sigma_a: f64, sigma_s: f64) -> f64 {
    let m = Medium {
        sigma_a,
        sigma_s_prime: sigma_s,
        eta: 1.3,
    };
    // r in mm, out to where the profile is gone; midpoint rule on a fine grid
    let (steps, end) = (
        400_000,
        400.0 / (3.0 * sigma_a * (sigma_a + sigma_s)).sqrt(),
    );
    let dr = end / steps as f64;
    (0..steps)
        .map(|i| {
            let r = (i as f64 + 0.5) * dr;
            2.0 * std::f64::consts::PI * r * m.rd(r) * dr
        })
        .sum()
}

/// A homogeneous slab of one material (the homogeneous preset's scene).
fn slab(path: &Path, (sigma_a, sigma_s): ([f64; 3], [f64; 3])) {
    let scene = format!(
        "[sample]\ngrid = [24, 24]\npixel_pitch_mm = {PITCH}\nkernel = 15\n\n\
         [materials.m]\nsigma_a = {sigma_a:?}\nsigma_s_prime = {sigma_s:?}\neta = 1.3\n\n\
         [layout]\nkind = \"uniform\"\nmaterial = \"m\"\n\n[effects.diffusion]\n"
    );
    let toml = path.with_extension("toml");
    std::fs::write(&toml, scene).unwrap();
    ok(&run(&["simulate", &s(&toml), "-o", &s(path), "-q"]));
}

fn export(material: &str, out: &Path, extra: &[&str]) -> Value {
    let mut args = vec![
        "export",
        material,
        "-o",
        out.to_str().unwrap(),
        "--pixel-size",
        "0.5",
        "--json",
    ];
    args.extend_from_slice(extra);
    ok(&run(&args))
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn homogeneous_materials_give_back_their_coefficients() {
    let tmp = tempfile::tempdir().unwrap();
    for (name, coefficients) in [("marble", MARBLE), ("skin", SKIN)] {
        let data = tmp.path().join(format!("{name}.npy"));
        slab(&data, coefficients);
        let out = tmp.path().join(name);
        let summary = export(&s(&data), &out, &[]);
        let (albedo, mfp) = (
            floats(&summary["reflectance_mean"]),
            floats(&summary["mfp_mean"]),
        );
        let (sa, ss) = coefficients;
        for c in 0..3 {
            let want_albedo = integrated(sa[c], ss[c]);
            let want_mfp = 1.0 / (sa[c] + ss[c]);
            assert!(
                (albedo[c] / want_albedo - 1.0).abs() < 0.01,
                "{name} channel {c}: albedo {} against {want_albedo}",
                albedo[c]
            );
            assert!(
                (mfp[c] / want_mfp - 1.0).abs() < 0.05,
                "{name} channel {c}: mfp {} mm against {want_mfp}",
                mfp[c]
            );
        }
        // every point, not just the mean: the maps as written
        let img = FloatImage::read_exr(&out.join("mfp.exr")).unwrap();
        assert_eq!((img.width, img.height, img.channels.len()), (24, 24, 3));
        for (i, v) in img.pixels.iter().enumerate() {
            let c = i % 3;
            let want = 1.0 / (sa[c] + ss[c]);
            assert!(
                (*v as f64 / want - 1.0).abs() < 0.05,
                "{name}: mfp {v} at {i}"
            );
        }
        assert!(floats(&summary["fit_error_max"]).iter().all(|&e| e < 0.01));
    }
}

#[test]
fn a_chessboard_shows_each_material_in_its_squares() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("c.npy");
    common::cli::simulate("chessboard4", &s(&data), 48, 15);
    let out = tmp.path().join("c");
    export(&s(&data), &out, &["--for", "maps"]);
    let mfp = FloatImage::read_exr(&out.join("mfp.exr")).unwrap();
    let error = FloatImage::read_exr(&out.join("fit_error.exr")).unwrap();
    let at =
        |img: &FloatImage, y: usize, x: usize, c: usize| img.pixels[(y * 48 + x) * 3 + c] as f64;
    let truth = |(sa, ss): ([f64; 3], [f64; 3]), c: usize| 1.0 / (sa[c] + ss[c]);
    // 4 x 4 squares of 12 points: the centre of each square, the material
    // alternating; the one at (0, 0) is named first in the layout
    let mut seen = [0, 0];
    for sy in 0..4 {
        for sx in 0..4 {
            let (y, x) = (sy * 12 + 6, sx * 12 + 6);
            let mine = if (sy + sx) % 2 == 0 { MARBLE } else { SKIN };
            let other = if (sy + sx) % 2 == 0 { SKIN } else { MARBLE };
            for c in 0..3 {
                let v = at(&mfp, y, x, c);
                let (a, b) = (truth(mine, c), truth(other, c));
                assert!(
                    (v - a).abs() < (v - b).abs() && (v / a - 1.0).abs() < 0.15,
                    "square ({sy}, {sx}) channel {c}: mfp {v}, its material {a}, the other {b}"
                );
            }
            seen[(sy + sx) % 2] += 1;
        }
    }
    assert_eq!(seen, [8, 8]);
    // a border is where one profile per point is wrong: the fit's error
    // there is larger than at a square's centre
    let centre = at(&error, 6, 6, 1);
    let border = at(&error, 6, 12, 1);
    assert!(border > 2.0 * centre, "border {border}, centre {centre}");
}

#[test]
fn a_compressed_file_exports_as_its_data_and_the_scenes_parse() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("m.npy");
    slab(&data, MARBLE);
    let model = tmp.path().join("m.sssf");
    ok(&run(&[
        "compress",
        &s(&data),
        "-o",
        &s(&model),
        "-T",
        "4",
        "-P",
        "3",
        "-q",
    ]));
    let out = tmp.path().join("e");
    let summary = export(&s(&model), &out, &[]);
    for c in 0..3 {
        let mfp = floats(&summary["mfp_mean"])[c];
        let want = 1.0 / (MARBLE.0[c] + MARBLE.1[c]);
        assert!(
            (mfp / want - 1.0).abs() < 0.05,
            "channel {c}: {mfp} against {want}"
        );
    }
    let files: Vec<String> = summary["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap().to_string())
        .collect();
    for f in &files {
        assert!(Path::new(f).is_file(), "{f} listed but not written");
    }
    pbrt_parses(&std::fs::read_to_string(out.join("scene.pbrt")).unwrap());
    // the map to look at carries its colour bar: a uniform slab's mfp map
    // is one colour (its top), and right of it the bar runs from viridis's
    // dark end (0) to its yellow one
    let (rgb, samples, (w, h)) = common::read_png(&out.join("mfp.png"));
    let (w, h) = (w as usize, h as usize);
    assert_eq!(samples, 3);
    let px = |x: usize, y: usize| &rgb[(y * w + x) * 3..(y * w + x) * 3 + 3];
    let edge = (0..w)
        .find(|&x| px(x, 0) != px(0, 0))
        .expect("something right of the map");
    let near = |p: &[u8], c: [u8; 3]| (0..3).all(|i| (p[i] as i32 - c[i] as i32).abs() <= 12);
    let found = |c: [u8; 3]| {
        (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .filter(|&(x, y)| near(px(x, y), c))
            .map(|(x, _)| x)
            .collect::<Vec<_>>()
    };
    let (dark, yellow) = (found([68, 1, 84]), found([253, 231, 37]));
    assert!(
        !dark.is_empty() && dark.iter().all(|&x| x >= edge),
        "mfp.png: the bar's dark end, right of the map (columns {edge}..{w})"
    );
    assert!(yellow.iter().any(|&x| x >= edge), "mfp.png: the bar's top");
    // the Mitsuba grids: header, size, and the reduced albedo map's values
    let vol = std::fs::read(out.join("albedo.vol")).unwrap();
    assert_eq!(&vol[..4], b"VOL\x03");
    let ints: Vec<i32> = (0..5)
        .map(|i| i32::from_le_bytes(vol[4 + 4 * i..8 + 4 * i].try_into().unwrap()))
        .collect();
    assert_eq!(ints, [1, 24, 24, 1, 3]);
    assert_eq!(vol.len(), 48 + 24 * 24 * 3 * 4);
    let reduced = FloatImage::read_exr(&out.join("reduced_albedo.exr")).unwrap();
    // the grid's first row is the image's last (y up)
    let first = f32::from_le_bytes(vol[48..52].try_into().unwrap());
    assert_eq!(first, reduced.pixels[23 * 24 * 3]);
    // XML and Python by python3; the scene by Mitsuba where it is installed
    let check = |script: &str, file: &str| {
        let out = common::cli::output(Command::new("python3").args(["-c", script, file]));
        assert!(
            out.status.success(),
            "{file}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    check(
        "import sys, xml.etree.ElementTree as E; r = E.parse(sys.argv[1]).getroot(); \
         assert r.tag == 'scene' and r.find('shape/medium') is not None",
        &s(&out.join("scene.xml")),
    );
    check(
        "import ast, sys; ast.parse(open(sys.argv[1]).read())",
        &s(&out.join("scene.py")),
    );
    let said = check(
        "import sys\ntry:\n    import mitsuba as mi\nexcept ImportError:\n    print('no mitsuba'); sys.exit(0)\n\
         mi.set_variant('scalar_rgb'); mi.load_file(sys.argv[1]); print('loaded')",
        &s(&out.join("scene.xml")),
    );
    // the script runs in Blender where it is installed, and renders light
    let blender = common::on_path("blender");
    match blender {
        None => common::skips::skipped(
            "blender",
            "the Cycles script run in Blender (not installed; the script was parsed)",
        ),
        Some(b) => {
            let done =
                common::cli::output(Command::new(b).args(["-b", "-P"]).arg(out.join("scene.py")));
            assert!(
                done.status.success(),
                "{}",
                String::from_utf8_lossy(&done.stderr)
            );
            let img = FloatImage::read_exr(&out.join("cycles.exr")).unwrap();
            assert_eq!((img.width, img.height), (24, 24));
            let lit = img.pixels.iter().filter(|&&v| v > 0.0).count();
            assert!(
                lit * 10 > img.pixels.len(),
                "{lit} of {} values lit",
                img.pixels.len()
            );
        }
    }
    if said.trim() == "no mitsuba" {
        common::skips::skipped(
            "mitsuba",
            "the scene loaded by Mitsuba 3 (pip install mitsuba; the XML was checked)",
        );
    } else {
        assert_eq!(said.trim(), "loaded");
    }
}

/// pbrt-v4's scene syntax, as far as the exported scene uses it: known
/// directives, each followed by its quoted arguments and then parameter
/// lists `"type name" [ values ]` of known types, brackets balanced.
fn pbrt_parses(text: &str) {
    let mut tokens = Vec::new();
    let mut chars = text.chars().peekable();
    while let Some(&ch) = chars.peek() {
        match ch {
            '#' => while chars.next().is_some_and(|c| c != '\n') {},
            c if c.is_whitespace() => {
                chars.next();
            }
            '[' | ']' => {
                tokens.push(ch.to_string());
                chars.next();
            }
            '"' => {
                chars.next();
                let q: String = chars.by_ref().take_while(|&c| c != '"').collect();
                tokens.push(format!("\"{q}\""));
            }
            _ => {
                let mut t = String::new();
                while let Some(&c) = chars.peek() {
                    if c.is_whitespace() || c == '[' || c == ']' || c == '"' {
                        break;
                    }
                    t.push(c);
                    chars.next();
                }
                tokens.push(t);
            }
        }
    }
    let directives = [
        "LookAt",
        "Camera",
        "Film",
        "Sampler",
        "Integrator",
        "WorldBegin",
        "LightSource",
        "Texture",
        "Material",
        "Shape",
    ];
    let types = [
        "float", "integer", "point2", "point3", "rgb", "spectrum", "string", "texture", "bool",
    ];
    let mut i = 0;
    let mut seen = Vec::new();
    while i < tokens.len() {
        let d = &tokens[i];
        assert!(directives.contains(&d.as_str()), "unknown directive {d}");
        seen.push(d.clone());
        i += 1;
        if d == "LookAt" {
            for _ in 0..9 {
                assert!(tokens[i].parse::<f64>().is_ok(), "LookAt takes 9 numbers");
                i += 1;
            }
            continue;
        }
        // the directive's own quoted names (Texture has three)
        while i < tokens.len() && tokens[i].starts_with('"') && !tokens[i].contains(' ') {
            i += 1;
        }
        // parameters: "type name" [ values ]
        while i < tokens.len() && tokens[i].starts_with('"') {
            let decl = tokens[i].trim_matches('"');
            let (ty, name) = decl.split_once(' ').unwrap_or_else(|| panic!("'{decl}'"));
            assert!(
                types.contains(&ty) && !name.is_empty(),
                "parameter '{decl}'"
            );
            i += 1;
            assert_eq!(tokens[i], "[", "'{decl}' needs a [ list ]");
            i += 1;
            while tokens[i] != "]" {
                let v = &tokens[i];
                match ty {
                    "string" | "texture" => assert!(v.starts_with('"'), "{decl}: {v}"),
                    _ => assert!(v.parse::<f64>().is_ok(), "{decl}: {v}"),
                }
                i += 1;
            }
            i += 1;
        }
    }
    for d in ["Camera", "WorldBegin", "LightSource", "Material", "Shape"] {
        assert!(seen.iter().any(|s| s == d), "no {d}");
    }
}

/// `--scale F` fits the values times F: the maps of data exported with
/// `--scale 2` are those of the data doubled, bit for bit (doubling is
/// exact); twice the light is fitted with a higher albedo (measured on
/// skin: 0.44, 0.23, 0.13 become 1.00, 0.58, 0.29) and a shorter mean free
/// path, so a capture's calibration matters for both maps.
#[test]
fn the_scale_multiplies_the_values_before_the_fit() {
    use sssfactor::dataset::{MemoryDataset, NpyDataset, RowSource};
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("m.npy");
    slab(&data, SKIN);
    let source = NpyDataset::open(&data).unwrap();
    let shape = source.shape();
    let mut values = vec![0.0f32; shape.element_count().unwrap() as usize];
    source.read_rows(0, &mut values).unwrap();
    let doubled: Vec<f32> = values.iter().map(|v| v * 2.0).collect();
    let twice = tmp.path().join("twice.npy");
    let memory = MemoryDataset::new(shape, doubled).unwrap();
    sssfactor::npy_out::write_npy(
        &twice,
        &memory,
        false,
        1 << 30,
        0,
        &sssfactor::progress::Quiet,
    )
    .unwrap();
    let (a, b, c) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("c"),
    );
    let scaled = export(&s(&data), &a, &["--for", "maps", "--scale", "2"]);
    assert_eq!(scaled["scale"], 2.0);
    export(&s(&twice), &b, &["--for", "maps"]);
    for map in [
        "albedo.exr",
        "mfp.exr",
        "reduced_albedo.exr",
        "fit_error.exr",
    ] {
        let (x, y) = (
            FloatImage::read_exr(&a.join(map)).unwrap(),
            FloatImage::read_exr(&b.join(map)).unwrap(),
        );
        assert!(
            x.pixels == y.pixels,
            "{map}: --scale 2 is not the data doubled"
        );
    }
    let plain = export(&s(&data), &c, &["--for", "maps"]);
    for ch in 0..3 {
        let (m1, m2) = (
            floats(&plain["mfp_mean"])[ch],
            floats(&scaled["mfp_mean"])[ch],
        );
        let (r1, r2) = (
            floats(&plain["reflectance_mean"])[ch],
            floats(&scaled["reflectance_mean"])[ch],
        );
        assert!(
            r2 > r1 * 1.2,
            "channel {ch}: reflectance {r1} then {r2} at twice the light"
        );
        // a dipole brighter over the window is also narrower
        assert!(
            m2 < m1,
            "channel {ch}: mfp {m1} then {m2} at twice the light"
        );
    }
    // calibrated values: no fit at the dipole's albedo limit, no warning
    assert!(
        floats(&plain["saturated"]).iter().all(|&x| x < 0.05),
        "{plain}"
    );
    let said = run(&[
        "export",
        &s(&data),
        "-o",
        &s(&c),
        "--for",
        "maps",
        "--force",
    ]);
    assert!(!String::from_utf8_lossy(&said.stdout).contains("warning"));
    // values a thousand times Rd (a capture's radiance per 1000 W): the
    // brightest channel's fits all pinned at the limit (the others settle
    // on narrow, poor fits), and the summary says so, pointing to --scale
    let d = tmp.path().join("d");
    let loud = export(&s(&data), &d, &["--for", "maps", "--scale", "1000"]);
    let saturated = floats(&loud["saturated"]);
    assert!(saturated.iter().any(|&x| x > 0.9), "{loud}");
    let said = run(&[
        "export",
        &s(&data),
        "-o",
        &s(&d),
        "--for",
        "maps",
        "--scale",
        "1000",
        "--force",
    ]);
    let text = String::from_utf8_lossy(&said.stdout);
    assert!(
        text.contains("warning") && text.contains("albedo limit") && text.contains("--scale"),
        "{text}"
    );
}

#[test]
fn bad_export_options_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("m.npy");
    slab(&data, MARBLE);
    let out = s(&tmp.path().join("e"));
    common::cli::refused(
        &run(&["export", &s(&data), "-o", &out, "--eta", "0.5"]),
        "--eta",
    );
    common::cli::usage_error(
        &run(&["export", &s(&data), "-o", &out, "--pixel-size", "0"]),
        "--pixel-size",
    );
    for bad in ["0", "-1", "nan"] {
        common::cli::usage_error(
            &run(&["export", &s(&data), "-o", &out, &format!("--scale={bad}")]),
            "--scale",
        );
    }
    common::cli::usage_error(
        &run(&["export", &s(&data), "-o", &out, "--for", "arnold"]),
        "arnold",
    );
    // the fits and maps must fit the budget: refused up front, naming what
    let small = run(&["export", &s(&data), "-o", &out, "--mem-budget", "64K"]);
    common::cli::refused(&small, "the per-point fits and maps of the export");
    common::cli::refused(&small, "--mem-budget");
    // nothing was written by the refused runs; a second export is refused
    // without --force, naming the file
    assert!(!tmp.path().join("e").exists());
    ok(&run(&[
        "export",
        &s(&data),
        "-o",
        &out,
        "--for",
        "maps",
        "-q",
    ]));
    common::cli::refused(
        &run(&["export", &s(&data), "-o", &out, "--for", "maps"]),
        "albedo.exr",
    );
}

#[test]
fn options_that_would_export_values_beyond_float32_are_refused_naming_them() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("vm.npy");
    common::cli::simulate("veined-marble", &s(&data), 8, 7);
    for (option, value) in [
        ("--pixel-size", "1e-45"),
        ("--pixel-size", "1e300"),
        ("--scale", "1e300"),
    ] {
        let out = tmp.path().join(format!("ex{value}"));
        let r = run(&["export", &s(&data), "-o", &s(&out), option, value, "-q"]);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(1), "{option} {value}: {err}");
        assert!(
            err.contains(&format!("invalid {option}")),
            "{option} {value}: {err}"
        );
        let left = std::fs::read_dir(&out).map_or(0, |d| d.count());
        assert_eq!(left, 0, "{option} {value}: files were written");
    }
}
