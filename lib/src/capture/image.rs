//! One capture image: an OpenEXR file (scanline or tiled, half, float or
//! uint, any compression the exr crate decodes), read into interleaved f32
//! pixels of the channels the manifest names.

use std::path::Path;

use exr::prelude::*;

/// What an image must be, checked on its header before a pixel is
/// decoded: an EXR's data window is a claim (an 870-byte file may claim
/// 20000 x 20000 pixels), not a size.
#[derive(Clone, Copy, Debug)]
pub enum Expect {
    /// Exactly this many pixels, width x height, and at most
    /// [`EXTRA_CHANNELS`] channels beyond the count given (a capture's
    /// manifest says).
    Size(usize, usize, usize),
    /// At most this many bytes of decoded f32 samples.
    AtMost(u64),
}

/// Channels a capture image may have beyond those its manifest names
/// (alpha, depth, ...): more would decode to more than the budget allowed
/// for, since every channel of the file is decoded.
pub const EXTRA_CHANNELS: usize = 8;

/// The most a standalone image (a render to compare, a layout map) may
/// decode to: 256 MiB of f32 samples, a 4096 x 4096 RGBA image (renders
/// have a pixel per light point; a hostile header may claim anything).
pub const MAX_IMAGE_BYTES: u64 = 256 << 20;

/// The first valid layer of an OpenEXR file, full resolution, every
/// channel, once its header passed `expect`. exr's own threads are off:
/// callers decode images in parallel.
pub fn read_first_layer(
    path: &Path,
    expect: Expect,
) -> std::result::Result<Layer<AnyChannels<FlatSamples>>, String> {
    use std::io::{Seek, SeekFrom};
    let file = crate::input::open(path).map_err(|e| crate::input::reason(&e))?;
    let mut reader = std::io::BufReader::new(file);
    let meta = exr::meta::MetaData::read_from_buffered(&mut reader, false)
        .map_err(|e| format!("unreadable or truncated OpenEXR: {e}"))?;
    // one image is one part: a second part's size is no claim about the
    // image, and which part a reader would take is not the user's choice
    if meta.headers.len() > 1 {
        return Err(format!(
            "is a multi-part OpenEXR of {} parts; an image here has one part \
             (save the image alone, e.g. as a single-part EXR)",
            meta.headers.len()
        ));
    }
    for header in meta.headers.iter() {
        let (w, h) = (header.layer_size.width(), header.layer_size.height());
        let samples = (w as u64)
            .saturating_mul(h as u64)
            .saturating_mul(header.channels.list.len() as u64);
        match expect {
            Expect::Size(width, height, _) if (w, h) != (width, height) => {
                return Err(format!(
                    "is {w} x {h} pixels, the manifest says {width} x {height}"
                ));
            }
            Expect::Size(_, _, c) if header.channels.list.len() > c + EXTRA_CHANNELS => {
                return Err(format!(
                    "has {} channels; the manifest names {c}, and an image may have at most \
                     {EXTRA_CHANNELS} more",
                    header.channels.list.len()
                ));
            }
            Expect::AtMost(limit) if samples.saturating_mul(4) > limit => {
                return Err(format!(
                    "claims {w} x {h} pixels of {} channels ({}), more than the {} an image may hold",
                    header.channels.list.len(),
                    crate::budget::human(samples.saturating_mul(4)),
                    crate::budget::human(limit)
                ));
            }
            _ => {}
        }
    }
    reader
        .seek(SeekFrom::Start(0))
        .map_err(|e| format!("cannot read: {e}"))?;
    read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .non_parallel()
        .from_buffered(reader)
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
    let layer = &read_first_layer(path, Expect::Size(width, height, channels.len()))?;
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
