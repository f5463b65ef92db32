//! The simulator against what it must be: the closed-form dipole for a
//! uniform material, translation invariance, material boundaries, veins
//! attenuating by their strength, seeded noise, and named scene errors.

mod common;

use std::path::Path;

use sssfactor::dataset::RowSource;
use sssfactor::simulate::{Scene, Simulation};

fn scene(layout: &str, effects: &str) -> String {
    format!(
        r#"
[sample]
grid = [40, 40]
pixel_pitch_mm = 0.5
kernel = 11

[materials.marble]
sigma_a = [0.0021, 0.0041, 0.0071]
sigma_s_prime = [2.19, 2.62, 3.00]
eta = 1.3

[materials.skin]
sigma_a = [0.032, 0.17, 0.48]
sigma_s_prime = [0.74, 0.88, 1.01]
eta = 1.3

[layout]
{layout}

[effects.diffusion]
{effects}
"#
    )
}

fn rows(text: &str) -> (Simulation, Vec<f32>) {
    let scene = Scene::parse(Path::new("test.toml"), text).unwrap();
    let sim = Simulation::new(&scene, "test").unwrap();
    let s = sim.shape();
    let mut out = vec![0.0f32; s.rows() * s.row_len()];
    sim.read_rows(0, &mut out).unwrap();
    (sim, out)
}

/// Jensen et al. 2001, eq. 4-5, written out again here.
fn dipole(sigma_a: f64, sigma_s: f64, eta: f64, r: f64) -> f64 {
    let st = sigma_a + sigma_s;
    let alpha = sigma_s / st;
    let str_ = (3.0 * sigma_a * st).sqrt();
    let fdr = -1.44 / eta.powi(2) + 0.71 / eta + 0.668 + 0.0636 * eta;
    let zr = 1.0 / st;
    let zv = zr + 4.0 / 3.0 * (1.0 + fdr) / (1.0 - fdr) * zr;
    let dr = (r * r + zr * zr).sqrt();
    let dv = (r * r + zv * zv).sqrt();
    alpha / (4.0 * std::f64::consts::PI)
        * (zr * (str_ * dr + 1.0) * (-str_ * dr).exp() / dr.powi(3)
            + zv * (str_ * dv + 1.0) * (-str_ * dv).exp() / dv.powi(3))
}

const K: usize = 11;
const ROW: usize = K * K * 3;

fn row(data: &[f32], iy: usize, ix: usize) -> &[f32] {
    &data[(iy * 40 + ix) * ROW..][..ROW]
}

#[test]
fn a_uniform_material_is_the_closed_form_dipole() {
    let (_, data) = rows(&scene("kind = \"uniform\"\nmaterial = \"marble\"", ""));
    let (sa, ss) = ([0.0021, 0.0041, 0.0071], [2.19, 2.62, 3.00]);
    let r = row(&data, 20, 17);
    for dy in 0..K {
        for dx in 0..K {
            let d = ((dy as f64 - 5.0).powi(2) + (dx as f64 - 5.0).powi(2)).sqrt() * 0.5;
            for c in 0..3 {
                let want = dipole(sa[c], ss[c], 1.3, d) * 0.25;
                let got = r[(dy * K + dx) * 3 + c] as f64;
                assert!(
                    (got - want).abs() <= 1e-6 * want,
                    "offset ({dy}, {dx}) channel {c}: {got} vs {want}"
                );
            }
        }
    }
}

#[test]
fn a_homogeneous_sample_is_translation_invariant_away_from_the_borders() {
    let (_, data) = rows(&scene("kind = \"uniform\"\nmaterial = \"skin\"", ""));
    let reference = row(&data, 5, 5).to_vec();
    for (iy, ix) in [(5, 34), (34, 5), (20, 20), (12, 29)] {
        assert!(
            row(&data, iy, ix) == reference.as_slice(),
            "row ({iy}, {ix})"
        );
    }
    // near a border the window is cut: zeros past the edge
    let edge = row(&data, 0, 20);
    assert!(edge[..5 * K * 3].iter().all(|&v| v == 0.0));
}

#[test]
fn chessboard_rows_differ_by_material() {
    let (_, chess) = rows(&scene(
        "kind = \"chessboard\"\nmaterials = [\"marble\", \"skin\"]\ncells = 2",
        "",
    ));
    let (_, marble) = rows(&scene("kind = \"uniform\"\nmaterial = \"marble\"", ""));
    let (_, skin) = rows(&scene("kind = \"uniform\"\nmaterial = \"skin\"", ""));
    // cell (0, 0) is marble, (0, 1) skin; windows wholly inside one cell
    assert!(row(&chess, 10, 10) == row(&marble, 10, 10));
    assert!(row(&chess, 10, 30) == row(&skin, 10, 30));
    assert!(row(&chess, 10, 10) != row(&chess, 10, 30));
    // a window across the boundary mixes: the geometric mean of the two
    let mixed = row(&chess, 10, 20);
    let (a, b) = (row(&marble, 10, 20), row(&skin, 10, 20));
    let centre = (5 * K + 5) * 3;
    assert_eq!(mixed[centre], b[centre]); // xi = xo in the skin cell
    let left = (5 * K + 2) * 3; // xo = (10, 17): marble
    let want = ((a[left] as f64) * (b[left] as f64)).sqrt();
    assert!((mixed[left] as f64 - want).abs() <= 1e-6 * want);
}

#[test]
fn a_vein_lowers_the_response_across_it_by_its_strength() {
    let layout = "kind = \"uniform\"\nmaterial = \"marble\"";
    let (_, plain) = rows(&scene(layout, ""));
    let veins = "[effects.veins]\ncount = 1\nwidth_mm = 0.2\nstrength = 0.6\nseed = 5\n";
    let (sim, veined) = rows(&scene(layout, veins));
    assert_eq!(sim.effects_applied(), vec!["diffusion", "veins"]);
    let (mut kept, mut lowered) = (0, 0);
    for (v, p) in veined.iter().zip(&plain) {
        if *p == 0.0 {
            continue;
        }
        let ratio = *v as f64 / *p as f64;
        assert!((0.4 - 1e-6..=1.0 + 1e-6).contains(&ratio), "{ratio}");
        if (ratio - 1.0).abs() < 1e-6 {
            kept += 1;
        }
        if (ratio - 0.4).abs() < 1e-6 {
            lowered += 1;
        }
    }
    assert!(
        kept > 1000 && lowered > 1000,
        "kept {kept}, lowered {lowered}"
    );
}

#[test]
fn noise_follows_its_seed_and_is_absent_unless_declared() {
    let layout = "kind = \"uniform\"\nmaterial = \"marble\"";
    let noise = |seed: u64| format!("[effects.noise]\nphotons = 1e4\nread = 1e-5\nseed = {seed}\n");
    let (_, plain) = rows(&scene(layout, ""));
    let (sim, a) = rows(&scene(layout, &noise(1)));
    assert_eq!(sim.effects_applied(), vec!["diffusion", "noise"]);
    let (_, again) = rows(&scene(layout, &noise(1)));
    let (_, other) = rows(&scene(layout, &noise(2)));
    assert!(a == again);
    assert!(a != other && a != plain);
    // the noise is of the declared size: shot noise dominates near xi
    let centre = (20 * 40 + 20) * ROW + (5 * K + 5) * 3;
    let v = plain[centre] as f64;
    let residual: f64 = (0..40 * 40)
        .map(|r| {
            (a[r * ROW + (5 * K + 5) * 3] as f64 - plain[r * ROW + (5 * K + 5) * 3] as f64).powi(2)
        })
        .sum::<f64>()
        / 1600.0;
    let expected = v / 1e4 + 1e-10;
    assert!(
        (residual / expected - 1.0).abs() < 0.2,
        "{residual} vs {expected}"
    );
}

#[test]
fn bad_scenes_name_the_key_and_the_line() {
    let err = |text: &str| {
        Scene::parse(Path::new("s.toml"), text)
            .expect_err("refused")
            .to_string()
    };
    let good = scene("kind = \"uniform\"\nmaterial = \"marble\"", "");
    let e = err(&good.replace("kernel = 11", "kernel = 10"));
    assert!(e.contains("line 5") && e.contains("sample.kernel"), "{e}");
    let e = err(&good.replace(
        "sigma_s_prime = [0.74, 0.88, 1.01]",
        "sigma_s_prime = [0.74, 0.88]",
    ));
    assert!(
        e.contains("materials.skin.sigma_s_prime") && e.contains("line 14"),
        "{e}"
    );
    let e = err(&good.replace("material = \"marble\"", "material = \"jade\""));
    assert!(e.contains("'jade' is not declared"), "{e}");
    let glowing = good.replace("[effects.diffusion]", "[effects.diffusion]\n[effects.glow]");
    let line = glowing.lines().position(|l| l == "[effects.glow]").unwrap() + 1;
    let e = err(&glowing);
    assert!(
        e.contains("unknown field `glow`") && e.contains(&format!("line {line}:")),
        "{e}"
    );
    let e = err(&good.replace("eta = 1.3", "eta = \"high\""));
    assert!(e.contains("line 10"), "{e}");
    let e = err("[sample\n");
    assert!(e.contains("line 1"), "{e}");
}

fn cli(args: &[&str]) -> serde_json::Value {
    common::cli::ok(&common::cli::run(args))
}

/// Every effect declared, on a small grid.
fn everything(dir: &Path) -> String {
    let text = scene(
        "kind = \"chessboard\"\nmaterials = [\"marble\", \"skin\"]\ncells = 3",
        "[effects.veins]\ncount = 2\nwidth_mm = 0.4\nstrength = 0.5\nsmoothness = 0.5\nseed = 2\n\
         [effects.light_jitter]\nsigma_px = 0.25\nseed = 3\n\
         [effects.blur]\nsigma_px = 0.7\n\
         [effects.noise]\nphotons = 1e5\nread = 1e-6\nseed = 4\n",
    )
    .replace("grid = [40, 40]", "grid = [24, 20]");
    let path = dir.join("all.toml");
    std::fs::write(&path, text).unwrap();
    path.to_str().unwrap().to_string()
}

#[test]
fn a_capture_folder_and_the_dataset_of_one_scene_agree_after_conversion() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let scene_path = everything(d);
    let p = |n: &str| d.join(n).to_str().unwrap().to_string();
    let summary = cli(&["simulate", &scene_path, "-o", &p("folder"), "--json", "-q"]);
    assert_eq!(
        summary["effects_applied"],
        serde_json::json!(["light_jitter", "diffusion", "veins", "blur", "noise"])
    );
    cli(&["simulate", &scene_path, "-o", &p("direct.npy"), "-q"]);
    cli(&[
        "convert",
        &p("folder"),
        "-o",
        &p("converted.npy"),
        "--kernel",
        "11",
        "-q",
    ]);
    let read = |path: &str| {
        let d = sssfactor::dataset::NpyDataset::open(Path::new(path)).unwrap();
        let s = d.shape();
        let mut v = vec![0.0f32; s.rows() * s.row_len()];
        d.read_rows(0, &mut v).unwrap();
        (s, v)
    };
    let (shape, direct) = read(&p("direct.npy"));
    let (shape2, converted) = read(&p("converted.npy"));
    assert_eq!(shape, shape2);
    assert!(
        direct == converted,
        "the folder converts to the dataset, bit for bit"
    );
    // the manifest records where the jittered lights really landed
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("folder/capture.json")).unwrap()).unwrap();
    let images = manifest["images"].as_array().unwrap();
    assert_eq!(images.len(), 24 * 20);
    let mut moved = 0;
    for img in images {
        let (ix, iy) = (
            img["index"][0].as_f64().unwrap(),
            img["index"][1].as_f64().unwrap(),
        );
        let (x, y) = (
            img["light"][0].as_f64().unwrap(),
            img["light"][1].as_f64().unwrap(),
        );
        assert!((x - ix).abs() < 0.5 && (y - iy).abs() < 0.5);
        if x != ix || y != iy {
            moved += 1;
        }
    }
    assert!(moved > images.len() / 2, "{moved} lights jittered");
    // the same bytes whatever the thread count
    cli(&[
        "simulate",
        &scene_path,
        "-o",
        &p("one.npy"),
        "--threads",
        "1",
        "-q",
    ]);
    assert!(std::fs::read(p("one.npy")).unwrap() == std::fs::read(p("direct.npy")).unwrap());
}

#[test]
fn blur_spreads_light_and_keeps_its_total_away_from_the_edges() {
    let layout = "kind = \"uniform\"\nmaterial = \"skin\"";
    let (_, sharp) = rows(&scene(layout, ""));
    let (_, blurred) = rows(&scene(layout, "[effects.blur]\nsigma_px = 1.0\n"));
    let (a, b) = (row(&sharp, 20, 20), row(&blurred, 20, 20));
    let centre = (5 * K + 5) * 3;
    assert!(b[centre] < a[centre], "the peak is lowered");
    // within the window, most of the light stays: the sums are close
    let (sa, sb): (f64, f64) = (
        a.iter().map(|&v| v as f64).sum(),
        b.iter().map(|&v| v as f64).sum(),
    );
    assert!((sb / sa - 1.0).abs() < 0.05, "{sa} vs {sb}");
}

#[test]
fn an_image_map_assigns_materials() {
    let tmp = tempfile::tempdir().unwrap();
    // left half black (marble), right half white (skin), 40 x 40
    let write_png = |name: &str, w: u32| {
        let file = std::fs::File::create(tmp.path().join(name)).unwrap();
        let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, 40);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().unwrap();
        let data: Vec<u8> = (0..w * 40)
            .map(|p| if p % w < w / 2 { 0 } else { 255 })
            .collect();
        writer.write_image_data(&data).unwrap();
    };
    write_png("map.png", 40);
    write_png("small.png", 30);
    let text = |file: &str| {
        scene(
            &format!("kind = \"image\"\npath = \"{file}\"\nmaterials = [\"marble\", \"skin\"]"),
            "",
        )
    };
    let path = tmp.path().join("s.toml");
    let parsed = Scene::parse(&path, &text("map.png")).unwrap();
    let sim = Simulation::new(&parsed, "map").unwrap();
    let mut mapped = vec![0.0f32; 40 * 40 * ROW];
    sim.read_rows(0, &mut mapped).unwrap();
    let (_, marble) = rows(&scene("kind = \"uniform\"\nmaterial = \"marble\"", ""));
    let (_, skin) = rows(&scene("kind = \"uniform\"\nmaterial = \"skin\"", ""));
    assert!(row(&mapped, 20, 8) == row(&marble, 20, 8));
    assert!(row(&mapped, 20, 31) == row(&skin, 20, 31));
    let parsed = Scene::parse(&path, &text("small.png")).unwrap();
    let err = Simulation::new(&parsed, "map").err().unwrap().to_string();
    assert!(
        err.contains("small.png") && err.contains("30 x 40"),
        "{err}"
    );
}
