//! A simulated scene written as a raw capture folder (the input spec, §1):
//! one float OpenEXR image (ZIP) per light and `capture.json`, which records
//! each light's true position. The folder is built under a temporary name
//! beside the destination and renamed into place when complete.

use std::path::{Path, PathBuf};

use crate::progress::Progress;
use exr::prelude::*;
use rayon::prelude::*;
use serde_json::json;

use super::Simulation;
use crate::dataset::RowSource;
use crate::error::{Error, Result};

/// Names of the EXR channels for `c` channels.
pub fn channel_names(c: usize) -> Vec<String> {
    match c {
        1 => vec!["Y".into()],
        3 => vec!["R".into(), "G".into(), "B".into()],
        _ => (0..c).map(|i| format!("C{i}")).collect(),
    }
}

/// Writes interleaved float pixels as a ZIP-compressed OpenEXR file (in
/// place: for the files of a folder built under a temporary name).
pub fn write_exr(path: &Path, pixels: &[f32], w: usize, h: usize, names: &[String]) -> Result<()> {
    let bytes =
        encode_exr(pixels, w, h, names).map_err(|e| Error::io(path, std::io::Error::other(e)))?;
    std::fs::write(path, bytes).map_err(|e| Error::io(path, e))
}

/// Interleaved float pixels as the bytes of a ZIP-compressed OpenEXR file.
pub fn encode_exr(
    pixels: &[f32],
    w: usize,
    h: usize,
    names: &[String],
) -> std::result::Result<Vec<u8>, String> {
    let c = names.len();
    let channels: Vec<AnyChannel<FlatSamples>> = names
        .iter()
        .enumerate()
        .map(|(ch, name)| {
            let plane: Vec<f32> = pixels.iter().skip(ch).step_by(c).copied().collect();
            AnyChannel::new(name.as_str(), FlatSamples::F32(plane))
        })
        .collect();
    let layer = Layer::new(
        (w, h),
        LayerAttributes::named(""),
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(SmallVec::from_vec(channels)),
    );
    let mut out = std::io::Cursor::new(Vec::new());
    Image::from_layer(layer)
        .write()
        .non_parallel()
        .to_buffered(&mut out)
        .map_err(|e| e.to_string())?;
    Ok(out.into_inner())
}

/// Writes every light's image into the folder `dir`; returns the images'
/// total bytes.
pub fn write_capture(
    sim: &Simulation,
    dir: &Path,
    overwrite: bool,
    progress: &dyn Progress,
) -> Result<u64> {
    if dir.exists() {
        if !overwrite {
            return Err(Error::io(
                dir,
                std::io::Error::new(
                    std::io::ErrorKind::AlreadyExists,
                    "already exists (pass --force to overwrite)",
                ),
            ));
        }
        if !dir.join("capture.json").is_file() {
            return Err(Error::io(
                dir,
                std::io::Error::other("exists and is not a capture folder: not overwritten"),
            ));
        }
    }
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(".tmp")
        .tempdir_in(&parent)
        .map_err(|e| Error::io(&parent, e))?;
    let (h, w) = sim.grid();
    let (lh, lw) = sim.light_grid();
    let names = channel_names(sim.shape().c as usize);
    let n = lh * lw;
    progress.start(n as u64, 0);
    let mut bytes = 0u64;
    for first in (0..n).step_by(64) {
        let written: Vec<Result<u64>> = (first..(first + 64).min(n))
            .into_par_iter()
            .map(|i| {
                let mut pixels = vec![0.0f32; h * w * names.len()];
                sim.image(i, &mut pixels);
                let path = tmp.path().join(format!("img_{i:05}.exr"));
                write_exr(&path, &pixels, w, h, &names)?;
                std::fs::metadata(&path)
                    .map(|m| m.len())
                    .map_err(|e| Error::io(&path, e))
            })
            .collect();
        for r in written {
            bytes += r?;
        }
        progress.advance((first + 64).min(n) as u64 - first as u64);
    }
    let images: Vec<serde_json::Value> = (0..n)
        .map(|i| {
            let l = sim.light(i);
            json!({"file": format!("img_{i:05}.exr"), "index": [i % lw, i / lw],
                   "light": [l.pos.1, l.pos.0]})
        })
        .collect();
    let manifest = json!({
        "format": crate::capture::Manifest::FORMAT_NAME, "version": 1,
        "width": w, "height": h, "channels": names, "pixel_pitch_mm": sim.pitch(),
        "lights": {"width": lw, "height": lh}, "images": images,
        "created_by": format!("sssfactor {} simulate", env!("CARGO_PKG_VERSION")),
    });
    let manifest_path = tmp.path().join("capture.json");
    std::fs::write(
        &manifest_path,
        serde_json::to_vec_pretty(&manifest).expect("JSON values serialize"),
    )
    .map_err(|e| Error::io(&manifest_path, e))?;
    if dir.exists() {
        // replaced as a whole: never with a file this command reads inside
        if let Some(input) = crate::input::recorded_under(dir) {
            return Err(Error::InputAsOutput {
                output: dir.to_path_buf(),
                input,
            });
        }
        std::fs::remove_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let built = tmp.keep();
    std::fs::rename(&built, dir).map_err(|e| Error::io(dir, e))?;
    if let Ok(d) = std::fs::File::open(&parent) {
        let _ = d.sync_all();
    }
    Ok(bytes)
}
