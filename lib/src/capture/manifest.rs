//! `capture.json`: the manifest of a raw capture folder (the input spec,
//! §1), read key by key so that every defect names its key.

use std::path::{Component, Path, PathBuf};

use serde_json::Value;

use crate::error::{Error, Result};

/// The `format` a manifest must declare.
pub const FORMAT: &str = "sss-capture";
/// The newest manifest version this build reads.
pub const VERSION: u64 = 1;

/// One image of the capture: its file, its place in the light grid, and
/// where the light hit the surface, in pixel coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageEntry {
    pub file: PathBuf,
    /// (ix, iy)
    pub index: [usize; 2],
    /// (x, y)
    pub light: [f64; 2],
}

/// A validated manifest: every place of the light grid has exactly one image.
#[derive(Clone, Debug, PartialEq)]
pub struct Manifest {
    pub width: usize,
    pub height: usize,
    pub channels: Vec<String>,
    pub pixel_pitch_mm: Option<f64>,
    /// (width, height) of the light grid.
    pub lights: [usize; 2],
    /// In light-grid order: row iy, then column ix.
    pub images: Vec<ImageEntry>,
}

fn error(path: &Path, reason: String) -> Error {
    Error::Capture {
        path: path.to_path_buf(),
        reason,
    }
}

fn size(path: &Path, v: &Value, key: &str) -> Result<usize> {
    match v.as_u64() {
        Some(n) if n > 0 && n <= 1 << 20 => Ok(n as usize),
        _ => Err(error(
            path,
            format!("key '{key}' must be a positive integer up to 2^20, found {v}"),
        )),
    }
}

impl Manifest {
    /// The `format` value writers put in a manifest.
    pub const FORMAT_NAME: &'static str = FORMAT;

    /// Reads `dir/capture.json`.
    pub fn read(dir: &Path) -> Result<Self> {
        if dir.exists() && !dir.is_dir() {
            return Err(error(
                dir,
                format!(
                    "is {}, not a capture folder (a folder holding capture.json and one EXR \
                     per light){}",
                    crate::input::describe(dir),
                    if dir
                        .extension()
                        .is_some_and(|e| e.eq_ignore_ascii_case("npy"))
                    {
                        "; an .npy dataset needs no conversion"
                    } else {
                        ""
                    }
                ),
            ));
        }
        let path = dir.join("capture.json");
        let text = crate::input::read(&path, crate::input::TEXT_LIMIT, "a capture manifest")?;
        let json = known_keys(&path, &text)?;
        Self::from_json(&path, &json)
    }

    /// Validates a parsed manifest; `path` names it in errors.
    pub fn from_json(path: &Path, json: &Value) -> Result<Self> {
        if !json.is_object() {
            return Err(error(path, "not a JSON object".into()));
        }
        let key = |k: &str| -> Result<&Value> { required(path, json, k) };
        check_format(path, json)?;
        let width = size(path, key("width")?, "width")?;
        let height = size(path, key("height")?, "height")?;
        let channels = channels(path, key("channels")?)?;
        let pixel_pitch_mm = pixel_pitch(path, json)?;
        let [lw, lh] = light_grid(path, key("lights")?)?;
        let images = images(path, key("images")?, (lw, lh))?;
        Ok(Manifest {
            width,
            height,
            channels,
            pixel_pitch_mm,
            lights: [lw, lh],
            images,
        })
    }
}

/// The manifest's keys that this build reads, parsed; any other key is
/// skipped as it is read, never held (a few MB of an unknown key's nested
/// arrays would take a hundred times their text as parsed values).
fn known_keys(path: &Path, text: &[u8]) -> Result<Value> {
    // a key given as null is present (its check says what it must be)
    fn present<'de, D: serde::Deserializer<'de>>(
        d: D,
    ) -> std::result::Result<Option<Value>, D::Error> {
        serde::Deserialize::deserialize(d).map(Some)
    }
    #[derive(serde::Deserialize)]
    struct Known {
        #[serde(default, deserialize_with = "present")]
        format: Option<Value>,
        #[serde(default, deserialize_with = "present")]
        version: Option<Value>,
        #[serde(default, deserialize_with = "present")]
        width: Option<Value>,
        #[serde(default, deserialize_with = "present")]
        height: Option<Value>,
        #[serde(default, deserialize_with = "present")]
        channels: Option<Value>,
        #[serde(default, deserialize_with = "present")]
        pixel_pitch_mm: Option<Value>,
        #[serde(default, deserialize_with = "present")]
        lights: Option<Value>,
        #[serde(default, deserialize_with = "present")]
        images: Option<Value>,
    }
    let known: Known = serde_json::from_slice(text).map_err(|e| {
        let object = text.iter().find(|b| !b.is_ascii_whitespace()) == Some(&b'{');
        match e.classify() {
            serde_json::error::Category::Data if !object => error(path, "not a JSON object".into()),
            serde_json::error::Category::Data => error(path, format!("not a manifest: {e}")),
            _ => error(path, format!("not valid JSON: {e}")),
        }
    })?;
    let fields = [
        ("format", known.format),
        ("version", known.version),
        ("width", known.width),
        ("height", known.height),
        ("channels", known.channels),
        ("pixel_pitch_mm", known.pixel_pitch_mm),
        ("lights", known.lights),
        ("images", known.images),
    ];
    Ok(Value::Object(
        fields
            .into_iter()
            .filter_map(|(k, v)| v.map(|v| (k.to_string(), v)))
            .collect(),
    ))
}

/// `json[k]`, or an error naming the missing key.
fn required<'a>(path: &Path, json: &'a Value, k: &str) -> Result<&'a Value> {
    json.get(k)
        .ok_or_else(|| error(path, format!("key '{k}' is missing")))
}

/// `format` and `version`: this format, a version this build reads.
fn check_format(path: &Path, json: &Value) -> Result<()> {
    let key = |k: &str| required(path, json, k);
    match key("format")?.as_str() {
        Some(FORMAT) => {}
        _ => {
            return Err(error(
                path,
                format!("key 'format' is {}, expected \"{FORMAT}\"", json["format"]),
            ));
        }
    }
    match key("version")?.as_u64() {
        Some(v) if (1..=VERSION).contains(&v) => {}
        Some(v) if v > VERSION => {
            return Err(error(
                path,
                format!("key 'version' is {v}: newer than this build reads ({VERSION})"),
            ));
        }
        _ => {
            return Err(error(
                path,
                format!(
                    "key 'version' must be a positive integer, found {}",
                    json["version"]
                ),
            ));
        }
    }
    Ok(())
}

/// `channels`: 1 to 64 names.
fn channels(path: &Path, list: &Value) -> Result<Vec<String>> {
    Ok(match list.as_array() {
        Some(list) if !list.is_empty() && list.len() <= 64 => list
            .iter()
            .enumerate()
            .map(|(i, c)| {
                c.as_str().map(str::to_string).ok_or_else(|| {
                    error(
                        path,
                        format!("key 'channels[{i}]' must be a string, found {c}"),
                    )
                })
            })
            .collect::<Result<_>>()?,
        _ => {
            return Err(error(
                path,
                "key 'channels' must be a list of 1 to 64 channel names".into(),
            ));
        }
    })
}

/// `pixel_pitch_mm`: absent, null, or a positive number.
fn pixel_pitch(path: &Path, json: &Value) -> Result<Option<f64>> {
    Ok(match json.get("pixel_pitch_mm") {
        None | Some(Value::Null) => None,
        Some(v) => match v.as_f64() {
            Some(p) if p > 0.0 && p.is_finite() => Some(p),
            _ => {
                return Err(error(
                    path,
                    format!("key 'pixel_pitch_mm' must be a positive number, found {v}"),
                ));
            }
        },
    })
}

/// `lights`: the light grid's width and height, of a size that can be held.
fn light_grid(path: &Path, lights: &Value) -> Result<[usize; 2]> {
    let lw = size(
        path,
        lights.get("width").unwrap_or(&Value::Null),
        "lights.width",
    )?;
    let lh = size(
        path,
        lights.get("height").unwrap_or(&Value::Null),
        "lights.height",
    )?;
    if lw.checked_mul(lh).is_none_or(|n| n > 1 << 26) {
        return Err(error(path, format!("light grid {lw} x {lh} is too large")));
    }
    Ok([lw, lh])
}

/// `images`: exactly one image per light-grid place.
fn images(path: &Path, list: &Value, (lw, lh): (usize, usize)) -> Result<Vec<ImageEntry>> {
    let list = list
        .as_array()
        .ok_or_else(|| error(path, "key 'images' must be a list".into()))?;
    // one image per place; a grid far larger than the list is refused
    // before anything is sized by it (a missing place is named below)
    if list.len() > lw * lh || lw * lh > 4 * list.len() + 1024 {
        return Err(error(
            path,
            format!(
                "key 'images' lists {} image(s) for the {lw} x {lh} light grid, which needs {} \
                 (one per place)",
                list.len(),
                lw * lh
            ),
        ));
    }
    let mut slots: Vec<Option<ImageEntry>> = vec![None; lw * lh];
    let mut first_at: Vec<usize> = vec![0; lw * lh];
    for (i, item) in list.iter().enumerate() {
        let entry = image_entry(path, i, item, (lw, lh))?;
        let [ix, iy] = entry.index;
        let slot = iy * lw + ix;
        if slots[slot].is_some() {
            return Err(error(
                path,
                format!(
                    "light-grid place [{ix}, {iy}] is given twice: images[{}] and images[{i}]",
                    first_at[slot]
                ),
            ));
        }
        first_at[slot] = i;
        slots[slot] = Some(entry);
    }
    let missing: Vec<String> = slots
        .iter()
        .enumerate()
        .filter(|(_, s)| s.is_none())
        .take(5)
        .map(|(i, _)| format!("[{}, {}]", i % lw, i / lw))
        .collect();
    if !missing.is_empty() {
        let count = slots.iter().filter(|s| s.is_none()).count();
        return Err(error(
            path,
            format!(
                "key 'images': {count} light-grid place(s) have no image, e.g. [ix, iy] = {}",
                missing.join(", ")
            ),
        ));
    }
    Ok(slots.into_iter().map(|s| s.expect("checked")).collect())
}

/// `images[i]`: a file inside the folder, its place [ix, iy] on the grid,
/// the light's position [x, y].
fn image_entry(
    path: &Path,
    i: usize,
    item: &Value,
    (lw, lh): (usize, usize),
) -> Result<ImageEntry> {
    let k = |name: &str| format!("images[{i}].{name}");
    let file = item
        .get("file")
        .and_then(Value::as_str)
        .ok_or_else(|| error(path, format!("key '{}' must be a file name", k("file"))))?;
    let file = PathBuf::from(file);
    if file.as_os_str().is_empty()
        || file
            .components()
            .any(|c| !matches!(c, Component::Normal(_)))
    {
        return Err(error(
            path,
            format!(
                "key '{}' = {:?} must be a path inside the capture folder",
                k("file"),
                file
            ),
        ));
    }
    let pair = |name: &str| -> Option<&Vec<Value>> {
        item.get(name)
            .and_then(Value::as_array)
            .filter(|a| a.len() == 2)
    };
    let index = pair("index")
        .and_then(|a| Some([a[0].as_u64()? as usize, a[1].as_u64()? as usize]))
        .ok_or_else(|| {
            error(
                path,
                format!(
                    "key '{}' must be [ix, iy], two non-negative integers",
                    k("index")
                ),
            )
        })?;
    let light = pair("light")
        .and_then(|a| Some([a[0].as_f64()?, a[1].as_f64()?]))
        .filter(|l| l.iter().all(|x| x.is_finite() && x.abs() < 1e9))
        .ok_or_else(|| {
            error(
                path,
                format!(
                    "key '{}' must be [x, y], two numbers of pixels within ±1e9 \
                     (a light's position in its image)",
                    k("light")
                ),
            )
        })?;
    let [ix, iy] = index;
    if ix >= lw || iy >= lh {
        return Err(error(
            path,
            format!(
                "key '{}' = [{ix}, {iy}] lies outside the {lw} x {lh} light grid",
                k("index")
            ),
        ));
    }
    Ok(ImageEntry { file, index, light })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn manifest(images: Value) -> Value {
        json!({"format": "sss-capture", "version": 1, "width": 8, "height": 6,
               "channels": ["R", "G", "B"], "lights": {"width": 2, "height": 1},
               "images": images})
    }

    fn err(json: &Value) -> String {
        Manifest::from_json(Path::new("c/capture.json"), json)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn a_valid_manifest_is_in_grid_order() {
        let m = Manifest::from_json(
            Path::new("x"),
            &manifest(json!([
                {"file": "b.exr", "index": [1, 0], "light": [5.5, 2.0]},
                {"file": "a.exr", "index": [0, 0], "light": [1.0, 2.0], "extra": 1}
            ])),
        )
        .unwrap();
        assert_eq!(m.images[0].file, PathBuf::from("a.exr"));
        assert_eq!(m.images[1].light, [5.5, 2.0]);
    }

    #[test]
    fn each_defect_names_its_key() {
        let one = |i: usize| json!({"file": format!("{i}.exr"), "index": [i, 0], "light": [0, 0]});
        let mut m = manifest(json!([one(0), one(1)]));
        m["format"] = json!("other");
        assert!(err(&m).contains("key 'format'"));
        let mut m = manifest(json!([one(0), one(1)]));
        m["version"] = json!(2);
        assert!(err(&m).contains("newer"));
        let mut m = manifest(json!([one(0), one(1)]));
        m.as_object_mut().unwrap().remove("width");
        assert!(err(&m).contains("key 'width' is missing"));
        assert!(err(&manifest(json!([one(0)]))).contains("[1, 0]"));
        let mut huge = manifest(json!([one(0), one(1)]));
        huge["lights"] = json!({"width": 8192, "height": 8192});
        assert!(err(&huge).contains("lists 2 image(s)"));
        assert!(err(&manifest(json!([one(0), one(0)]))).contains("given twice"));
        assert!(err(&manifest(json!([one(0), one(5)]))).contains("images[1].index"));
        let bad = json!({"file": "../x.exr", "index": [1, 0], "light": [0, 0]});
        assert!(err(&manifest(json!([one(0), bad]))).contains("images[1].file"));
        let bad = json!({"file": "x.exr", "index": [1, 0], "light": [0]});
        assert!(err(&manifest(json!([one(0), bad]))).contains("images[1].light"));
    }
}
