//! Capture folders (the input spec, §1) written by the tests with the exr
//! crate: `convert` equals cropping the known images directly, value for
//! value, over half and float, scanline and tiled, six compressions;
//! `compress FOLDER` writes the bytes `compress` of the converted dataset
//! writes; every defect of a folder is an error naming it, writing nothing.

mod common;

use common::cli::{ok, run};
use std::path::{Path, PathBuf};

use exr::prelude::*;
use serde_json::{Value, json};
use sssfactor::dataset::{NpyDataset, RowSource};

const W: usize = 20;
const H: usize = 14;
const LW: usize = 6;
const LH: usize = 5;

/// Pixel value of image `light` at (x, y), channel c: distinct everywhere,
/// exactly representable in f16 (multiples of 1/64 below 32).
fn value(light: usize, x: usize, y: usize, c: usize) -> f32 {
    ((light * 7 + x * 3 + y * 5 + c * 11) % 1500) as f32 / 64.0 + 0.015625
}

/// Where light (ix, iy) hits: sparse lights, fractional, with exact .5 ties
/// (to even) and windows reaching past every edge.
fn light_position(ix: usize, iy: usize) -> [f64; 2] {
    [
        ix as f64 * 3.7 - 0.5 + if iy.is_multiple_of(2) { 0.0 } else { 0.25 },
        iy as f64 * 3.5,
    ]
}

fn encoding(i: usize) -> (Encoding, bool) {
    let compression = [
        Compression::Uncompressed,
        Compression::RLE,
        Compression::ZIP1,
        Compression::ZIP16,
        Compression::PIZ,
        Compression::RLE,
    ][i % 6];
    let blocks = if i.is_multiple_of(2) {
        Blocks::ScanLines
    } else {
        Blocks::Tiles(Vec2(8, 8))
    };
    let half = i % 3 == 1;
    let line_order = LineOrder::Increasing;
    (
        Encoding {
            compression,
            blocks,
            line_order,
        },
        half,
    )
}

fn write_image(path: &Path, light: usize, names: &[&str], half: bool, enc: Encoding) {
    let list: Vec<AnyChannel<FlatSamples>> = names
        .iter()
        .map(|name| {
            let c = ["R", "G", "B", "A"].iter().position(|n| n == name).unwrap();
            let v: Vec<f32> = (0..W * H).map(|i| value(light, i % W, i / W, c)).collect();
            let samples = if half {
                FlatSamples::F16(v.iter().map(|&x| f16::from_f32(x)).collect())
            } else {
                FlatSamples::F32(v)
            };
            AnyChannel::new(*name, samples)
        })
        .collect();
    let layer = Layer::new(
        (W, H),
        LayerAttributes::named(""),
        enc,
        AnyChannels::sort(SmallVec::from_vec(list)),
    );
    Image::from_layer(layer).write().to_file(path).unwrap();
}

struct Folder {
    _tmp: tempfile::TempDir,
    dir: PathBuf,
    manifest: Value,
}

impl Folder {
    fn new() -> Self {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("capture");
        std::fs::create_dir(&dir).unwrap();
        let mut images = Vec::new();
        for iy in 0..LH {
            for ix in 0..LW {
                let light = iy * LW + ix;
                let file = format!("img_{light:05}.exr");
                let (enc, half) = encoding(light);
                write_image(&dir.join(&file), light, &["A", "B", "G", "R"], half, enc);
                images.push(
                    json!({"file": file, "index": [ix, iy], "light": light_position(ix, iy)}),
                );
            }
        }
        // listed out of grid order on purpose
        images.reverse();
        let manifest = json!({
            "format": "sss-capture", "version": 1, "width": W, "height": H,
            "channels": ["R", "G", "B"], "pixel_pitch_mm": 0.25,
            "lights": {"width": LW, "height": LH}, "images": images, "rig": "test"
        });
        let f = Folder {
            _tmp: tmp,
            dir,
            manifest,
        };
        f.write_manifest();
        f
    }

    fn write_manifest(&self) {
        std::fs::write(
            self.dir.join("capture.json"),
            serde_json::to_vec_pretty(&self.manifest).unwrap(),
        )
        .unwrap();
    }

    fn out(&self, name: &str) -> String {
        self.dir
            .parent()
            .unwrap()
            .join(name)
            .to_str()
            .unwrap()
            .into()
    }

    /// The folder converted with a 7 x 7 window, as `d.npy` beside it.
    fn converted_k7(&self) -> String {
        let npy = self.out("d.npy");
        ok(&run(&[
            "convert",
            self.dir(),
            "-o",
            &npy,
            "--kernel",
            "7",
            "-q",
        ]));
        npy
    }

    fn dir(&self) -> &str {
        self.dir.to_str().unwrap()
    }

    fn image(&self, light: usize) -> PathBuf {
        self.dir.join(format!("img_{light:05}.exr"))
    }
}

/// The dataset cropped directly from the known pixel values.
fn expected(k: usize) -> Vec<f32> {
    let mut out = Vec::new();
    for iy in 0..LH {
        for ix in 0..LW {
            let light = iy * LW + ix;
            let [lx, ly] = light_position(ix, iy);
            let (cx, cy) = (lx.round_ties_even() as i64, ly.round_ties_even() as i64);
            let half = encoding(light).1;
            for dy in 0..k as i64 {
                for dx in 0..k as i64 {
                    let (x, y) = (cx + dx - k as i64 / 2, cy + dy - k as i64 / 2);
                    for c in 0..3 {
                        let inside = (0..W as i64).contains(&x) && (0..H as i64).contains(&y);
                        let v = if inside {
                            value(light, x as usize, y as usize, c)
                        } else {
                            0.0
                        };
                        out.push(if half { f16::from_f32(v).to_f32() } else { v });
                    }
                }
            }
        }
    }
    out
}

fn read_npy(path: &str) -> (Vec<u64>, Vec<f32>) {
    let d = NpyDataset::open(Path::new(path)).unwrap();
    let s = d.shape();
    let mut v = vec![0.0f32; s.rows() * s.row_len()];
    d.read_rows(0, &mut v).unwrap();
    (s.as_array().to_vec(), v)
}

#[test]
fn convert_equals_a_direct_crop() {
    let f = Folder::new();
    for k in [1usize, 5, 9] {
        let out = f.out(&format!("k{k}.npy"));
        let summary = ok(&run(&[
            "convert",
            f.dir(),
            "-o",
            &out,
            "--kernel",
            &k.to_string(),
            "--json",
        ]));
        assert_eq!(summary["images"], LW * LH);
        assert_eq!(summary["bad_images"], json!([]));
        assert!(summary["images_per_second"].as_f64().unwrap() > 0.0);
        let (shape, data) = read_npy(&out);
        assert_eq!(shape, vec![LH as u64, LW as u64, k as u64, k as u64, 3]);
        let want = expected(k);
        assert_eq!(data.len(), want.len());
        let diffs = data.iter().zip(&want).filter(|(a, b)| a != b).count();
        assert_eq!(diffs, 0, "k = {k}: {diffs} values differ");
    }
}

#[test]
fn compressing_a_folder_equals_compressing_its_dataset() {
    let f = Folder::new();
    let npy = f.converted_k7();
    let (a, b) = (f.out("a.sssf"), f.out("b.sssf"));
    ok(&run(&[
        "compress", &npy, "-o", &a, "-T", "4", "-P", "2", "-q",
    ]));
    let summary = ok(&run(&[
        "compress",
        f.dir(),
        "-o",
        &b,
        "--kernel",
        "7",
        "-T",
        "4",
        "-P",
        "2",
        "--json",
    ]));
    assert_eq!(summary["capture"]["images"], LW * LH);
    assert!(std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap());
    // the working dataset is gone, unless asked to keep it
    assert!(!Path::new(&format!("{b}.dataset.npy")).exists());
    let kept = f.out("kept.npy");
    ok(&run(&[
        "compress",
        f.dir(),
        "-o",
        &b,
        "--kernel",
        "7",
        "-T",
        "4",
        "-P",
        "2",
        "--force",
        "--keep-dataset",
        &kept,
        "-q",
    ]));
    assert!(std::fs::read(&kept).unwrap() == std::fs::read(&npy).unwrap());
}

/// Runs convert on a broken folder: must fail naming `needle`, writing nothing.
fn refused(f: &Folder, needle: &str) {
    let out = f.out("broken.npy");
    let r = run(&["convert", f.dir(), "-o", &out, "--kernel", "5"]);
    let msg = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(1), "{msg}");
    assert!(msg.contains(needle), "expected '{needle}' in: {msg}");
    assert!(!Path::new(&out).exists(), "nothing is written");
    let leftovers: Vec<_> = std::fs::read_dir(f.dir.parent().unwrap())
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty());
}

#[test]
fn every_defect_is_named_and_writes_nothing() {
    let f = Folder::new();
    let good = f.manifest.clone();
    let set = |m: Value| {
        std::fs::write(f.dir.join("capture.json"), serde_json::to_vec(&m).unwrap()).unwrap()
    };
    std::fs::remove_file(f.dir.join("capture.json")).unwrap();
    refused(&f, "capture.json");
    std::fs::write(f.dir.join("capture.json"), b"{\"format\": ").unwrap();
    refused(&f, "not valid JSON");
    let mut m = good.clone();
    m["format"] = json!("sss-other");
    set(m);
    refused(&f, "key 'format'");
    let mut m = good.clone();
    m["version"] = json!(7);
    set(m);
    refused(&f, "newer");
    let mut m = good.clone();
    m["images"].as_array_mut().unwrap().pop();
    set(m);
    refused(&f, "have no image");
    let mut m = good.clone();
    m["images"][3]["index"] = json!([9, 9]);
    set(m);
    refused(&f, "lies outside");
    let mut m = good.clone();
    m["images"][3]["index"] = m["images"][4]["index"].clone();
    set(m);
    refused(&f, "given twice");
    set(good.clone());

    let victim = f.image(13);
    let bytes = std::fs::read(&victim).unwrap();
    std::fs::remove_file(&victim).unwrap();
    refused(&f, "img_00013.exr: missing");
    std::fs::write(&victim, b"not an exr at all").unwrap();
    refused(&f, "img_00013.exr: unreadable");
    std::fs::write(&victim, &bytes[..bytes.len() * 2 / 3]).unwrap();
    refused(&f, "img_00013.exr");
    std::fs::write(&victim, &bytes).unwrap();

    // wrong size, a missing channel, a NaN
    let w2 = |path: &Path, width: usize, names: &[&str], nan: bool| {
        let list: Vec<AnyChannel<FlatSamples>> = names
            .iter()
            .map(|n| {
                let mut v = vec![0.5f32; width * H];
                if nan {
                    v[17] = f32::NAN;
                }
                AnyChannel::new(*n, FlatSamples::F32(v))
            })
            .collect();
        let layer = Layer::new(
            (width, H),
            LayerAttributes::named(""),
            Encoding::FAST_LOSSLESS,
            AnyChannels::sort(SmallVec::from_vec(list)),
        );
        Image::from_layer(layer).write().to_file(path).unwrap();
    };
    w2(&victim, W + 1, &["R", "G", "B"], false);
    refused(&f, &format!("is {} x {H} pixels", W + 1));
    w2(&victim, W, &["R", "B"], false);
    refused(&f, "lacks channel 'G'");
    w2(&victim, W, &["R", "G", "B"], true);
    refused(&f, "NaN or infinite value at pixel (x=17, y=0)");

    // --on-bad-image zero: a zero row, listed
    std::fs::remove_file(f.image(2)).unwrap();
    let out = f.out("zeroed.npy");
    let summary = ok(&run(&[
        "convert",
        f.dir(),
        "-o",
        &out,
        "--kernel",
        "5",
        "--on-bad-image",
        "zero",
        "--json",
    ]));
    let bad = summary["bad_images"].as_array().unwrap();
    assert_eq!(bad.len(), 2, "{bad:?}");
    assert_eq!(bad[0]["file"], "img_00002.exr");
    assert_eq!(bad[0]["index"], json!([2, 0]));
    assert_eq!(bad[1]["index"], json!([1, 2]));
    let (_, data) = read_npy(&out);
    let row = 5 * 5 * 3;
    assert!(data[2 * row..3 * row].iter().all(|&v| v == 0.0));
    assert!(data[13 * row..14 * row].iter().all(|&v| v == 0.0));
    let want = expected(5);
    assert_eq!(data[..2 * row], want[..2 * row]);
}

#[test]
fn an_interrupted_folder_compression_resumes_and_refuses_a_changed_folder() {
    let f = Folder::new();
    let npy = f.converted_k7();
    let opts = [
        "-T",
        "4",
        "-P",
        "2",
        "--solver",
        "rank1",
        "--max-iterations",
        "8",
        "--mem-budget",
        "13M",
        "--checkpoint-every",
        "0",
        "-q",
    ];
    let reference = f.out("ref.sssf");
    let mut args = vec!["compress", npy.as_str(), "-o", reference.as_str()];
    args.extend(opts);
    ok(&run(&args));
    let out = f.out("folder.sssf");
    let mut args = vec!["compress", f.dir(), "-o", out.as_str(), "--kernel", "7"];
    args.extend(opts);
    let ckpt = PathBuf::from(format!("{out}.ckpt"));
    // held just after its third checkpoint, and killed there
    let interrupt = |args: &[&str]| {
        let mark = PathBuf::from(format!("{out}.pause"));
        let point = "written:folder.sssf.ckpt#3";
        let mut child = common::cli::held(args, point, &mark);
        child.kill().unwrap();
        child.wait().unwrap();
        assert!(!Path::new(&out).exists(), "killed before its output");
    };
    interrupt(&args);
    let dataset = PathBuf::from(format!("{out}.dataset.npy"));
    assert!(
        dataset.exists(),
        "the working dataset is kept for the resume"
    );
    let mut resume = args.clone();
    resume.push("--resume");
    let summary = ok(&run(&[&resume[..], &["--json"]].concat()));
    assert_eq!(summary["capture"]["reused_dataset"], true);
    assert!(std::fs::read(&out).unwrap() == std::fs::read(&reference).unwrap());
    assert!(!dataset.exists() && !ckpt.exists());

    // interrupted again, then the folder changes: refused, naming it
    std::fs::remove_file(&out).unwrap();
    interrupt(&args);
    let mut m = f.manifest.clone();
    m["operator"] = json!("someone else");
    std::fs::write(f.dir.join("capture.json"), serde_json::to_vec(&m).unwrap()).unwrap();
    let r = run(&resume);
    let msg = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(1), "{msg}");
    assert!(msg.contains("capture fingerprint header_xxh3"), "{msg}");
}
