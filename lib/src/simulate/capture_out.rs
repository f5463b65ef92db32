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
        // what an earlier capture put there, before any work
        earlier_capture(dir)?;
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
    // removed by a signal handler until the user's files may move in
    let in_flight = crate::output::InFlight::new(tmp.path());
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
        crate::pause::at("write", &name);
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
    drop(in_flight);
    if dir.exists() {
        // replaced as a whole: never with a file this command reads inside
        if let Some(input) = crate::input::recorded_under(dir) {
            return Err(Error::InputAsOutput {
                output: dir.to_path_buf(),
                input,
            });
        }
        replace_capture(dir, tmp, &parent, &name)?;
    } else {
        let built = tmp.keep();
        std::fs::rename(&built, dir).map_err(|e| Error::io(dir, e))?;
    }
    if let Ok(d) = std::fs::File::open(&parent) {
        let _ = d.sync_all();
    }
    Ok(bytes)
}

/// The entries of the capture folder `dir` that an earlier capture wrote:
/// its manifest and the images it lists (plain names in the folder). A
/// folder whose manifest is not one is refused: what in it is the user's
/// cannot be told, so nothing is replaced.
fn earlier_capture(dir: &Path) -> Result<Vec<std::ffi::OsString>> {
    // read as an output's (not recorded as an input: it is replaced)
    use std::io::Read;
    let path = dir.join("capture.json");
    let mut text = String::new();
    std::fs::File::open(&path)
        .and_then(|f| f.take(crate::input::TEXT_LIMIT).read_to_string(&mut text))
        .map_err(|e| Error::io(&path, e))?;
    let refused = |why: &str| {
        Error::io(
            dir,
            std::io::Error::other(format!(
                "{why}: what in it is an earlier capture's cannot be told, so it is not \
                 overwritten; choose another output folder"
            )),
        )
    };
    let manifest: serde_json::Value =
        serde_json::from_str(&text).map_err(|_| refused("capture.json is not JSON"))?;
    if manifest["format"] != crate::capture::Manifest::FORMAT_NAME {
        return Err(refused("capture.json is not a capture manifest"));
    }
    let mut ours = vec![std::ffi::OsString::from("capture.json")];
    for image in manifest["images"].as_array().into_iter().flatten() {
        if let Some(file) = image["file"].as_str() {
            let plain = Path::new(file);
            if plain.components().count() == 1 && plain.file_name().is_some() {
                ours.push(file.into());
            }
        }
    }
    Ok(ours)
}

/// Replaces the earlier capture in `dir` with the one built in `tmp`,
/// keeping every other entry of the folder (the user's files move into the
/// new folder first; a name both want is refused before anything moves),
/// then swaps the folders and removes the earlier capture's files.
fn replace_capture(dir: &Path, tmp: tempfile::TempDir, parent: &Path, name: &str) -> Result<()> {
    let ours = earlier_capture(dir)?;
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut foreign = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let n = entry.file_name();
        if !ours.contains(&n) {
            if tmp.path().join(&n).exists() {
                return Err(Error::io(
                    dir.join(&n),
                    std::io::Error::new(
                        std::io::ErrorKind::AlreadyExists,
                        "not the earlier capture's, and the new capture writes that name: \
                         not overwritten; move it or choose another output folder",
                    ),
                ));
            }
            foreign.push(n);
        }
    }
    let mut moved = Vec::new();
    for n in &foreign {
        if let Err(e) = std::fs::rename(dir.join(n), tmp.path().join(n)) {
            // put back what moved: the folder stays as it was
            for m in &moved {
                let _ = std::fs::rename(tmp.path().join(m), dir.join(m));
            }
            return Err(Error::io(dir.join(n), e));
        }
        moved.push(n.clone());
    }
    let old = tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(".old")
        .tempdir_in(parent)
        .map_err(|e| Error::io(parent, e))?;
    let old_path = old.path().join("capture");
    std::fs::rename(dir, &old_path).map_err(|e| Error::io(dir, e))?;
    let built = tmp.keep();
    if let Err(e) = std::fs::rename(&built, dir) {
        // the earlier folder back, with the user's files
        let _ = std::fs::rename(&old_path, dir);
        for m in &moved {
            let _ = std::fs::rename(built.join(m), dir.join(m));
        }
        let _ = std::fs::remove_dir_all(&built);
        return Err(Error::io(dir, e));
    }
    // `old` (the earlier capture's files only) goes when dropped
    drop(old);
    Ok(())
}
