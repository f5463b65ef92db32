//! One capture image: an OpenEXR file (scanline or tiled, half, float or
//! uint, any compression the exr crate decodes), read into interleaved f32
//! pixels of the channels the manifest names.

use std::path::Path;

use exr::prelude::*;

/// The first valid layer of an OpenEXR file, full resolution, every
/// channel. exr's own threads are off: callers decode images in parallel.
pub fn read_first_layer(
    path: &Path,
) -> std::result::Result<Layer<AnyChannels<FlatSamples>>, String> {
    read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .non_parallel()
        .from_file(path)
        .map(|image| image.layer_data)
        .map_err(|e| format!("unreadable or truncated OpenEXR: {e}"))
}

/// Pixels `y * width + x`, channels interleaved in manifest order. Errors
/// are reasons, without the path: the caller names the file.
pub fn read_exr(
    path: &Path,
    channels: &[String],
    width: usize,
    height: usize,
) -> std::result::Result<Vec<f32>, String> {
    if !path.is_file() {
        return Err("missing (no such file)".into());
    }
    let layer = &read_first_layer(path)?;
    let (w, h) = (layer.size.width(), layer.size.height());
    if (w, h) != (width, height) {
        return Err(format!(
            "is {w} x {h} pixels, the manifest says {width} x {height}"
        ));
    }
    let list = &layer.channel_data.list;
    let c = channels.len();
    let mut out = vec![0.0f32; w * h * c];
    for (ch, name) in channels.iter().enumerate() {
        let Some(channel) = list.iter().find(|x| x.name.to_string() == *name) else {
            let have: Vec<String> = list.iter().map(|x| x.name.to_string()).collect();
            return Err(format!(
                "lacks channel '{name}' (it has {})",
                have.join(", ")
            ));
        };
        if channel.sample_data.len() != w * h {
            return Err(format!(
                "channel '{name}' is subsampled ({} samples for {w} x {h} pixels)",
                channel.sample_data.len()
            ));
        }
        for (i, v) in channel.sample_data.values_as_f32().enumerate() {
            if !v.is_finite() {
                return Err(format!(
                    "holds a NaN or infinite value at pixel (x={}, y={}), channel '{name}'",
                    i % w,
                    i / w
                ));
            }
            out[i * c + ch] = v;
        }
    }
    Ok(out)
}
