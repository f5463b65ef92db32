//! Scene files (TOML): the sample, its materials, how they are laid out, and
//! the effects to simulate. Parsed with serde (unknown keys refused), then
//! checked value by value; every error names the key and its line.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;
use toml::Spanned;

use super::dipole::Medium;
use crate::error::{Error, Result};

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// The folder relative paths in the scene are read from.
    #[serde(skip)]
    pub base_dir: std::path::PathBuf,
    pub sample: Sample,
    pub materials: BTreeMap<String, Material>,
    pub layout: Spanned<Layout>,
    #[serde(default)]
    pub effects: Effects,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sample {
    /// [height, width] of the light grid (= surface pixels).
    pub grid: Spanned<[usize; 2]>,
    pub pixel_pitch_mm: Spanned<f64>,
    /// Window of the `.npy` output: K or [KH, KW], odd.
    pub kernel: Spanned<Kernel>,
    /// [height, width] of the grid of lights, if sparser than the pixels:
    /// spread evenly over the sample.
    #[serde(default)]
    pub lights: Option<Spanned<[usize; 2]>>,
}

#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(untagged)]
pub enum Kernel {
    Square(usize),
    Rect([usize; 2]),
}

impl Kernel {
    pub fn dims(self) -> (usize, usize) {
        match self {
            Kernel::Square(k) => (k, k),
            Kernel::Rect([kh, kw]) => (kh, kw),
        }
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Absorption, 1/mm, per channel.
    pub sigma_a: Spanned<Vec<f64>>,
    /// Reduced scattering, 1/mm, per channel.
    pub sigma_s_prime: Spanned<Vec<f64>>,
    #[serde(default = "default_eta")]
    pub eta: Spanned<f64>,
    /// Where the coefficients come from (free text).
    #[serde(default)]
    pub source: Option<String>,
}

fn default_eta() -> Spanned<f64> {
    Spanned::new(0..0, 1.3)
}

/// Which material each surface point is made of.
#[derive(Clone, Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Layout {
    Uniform {
        material: String,
    },
    /// An n x n chessboard over the sample, alternating two materials.
    Chessboard {
        materials: [String; 2],
        cells: usize,
    },
    /// An image (PNG or OpenEXR, the grid's size) whose first channel, from
    /// 0 to 1, picks material floor(value * n) of the n listed.
    Image {
        /// Relative to the scene file's folder.
        path: String,
        materials: Vec<String>,
    },
    /// Procedural marble: bands of the second material in the first,
    /// distorted by seeded value-noise turbulence.
    Marble {
        materials: [String; 2],
        /// Band period, in mm.
        period_mm: f64,
        /// Distortion of the bands, in periods.
        turbulence: f64,
        /// Fraction of the sample in the second material, in (0, 1).
        fraction: f64,
        #[serde(default)]
        seed: u64,
    },
}

/// The effects a scene declares; an absent one is not computed at all.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Effects {
    pub diffusion: Option<Diffusion>,
    pub veins: Option<Spanned<Veins>>,
    pub light_jitter: Option<Spanned<LightJitter>>,
    pub blur: Option<Spanned<Blur>>,
    pub noise: Option<Spanned<Noise>>,
}

/// Sub-pixel error of where the light lands (a rig's calibration): each
/// light moves by a seeded Gaussian offset, clamped to less than half a
/// pixel so that it still rounds to its nominal pixel.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LightJitter {
    pub sigma_px: f64,
    #[serde(default)]
    pub seed: u64,
}

/// The camera's point spread: a Gaussian of `sigma_px` pixels.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Blur {
    pub sigma_px: f64,
}

/// Subsurface transport: the dipole of each material (no parameters).
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Diffusion {}

/// Thin light-blocking structures: straight veins with a sinusoidal wobble.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Veins {
    pub count: usize,
    pub width_mm: f64,
    /// Fraction of the light a path loses crossing a vein, in [0, 1].
    pub strength: f64,
    /// Softness of a vein's edges, as a fraction of its width (0 = sharp).
    #[serde(default)]
    pub smoothness: f64,
    #[serde(default)]
    pub seed: u64,
}

/// Camera noise: photon shot noise and Gaussian read noise, seeded.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Noise {
    /// Photons collected for a pixel value of 1 (shot-noise variance = v / photons).
    pub photons: f64,
    /// Standard deviation of the read noise, in pixel values.
    pub read: f64,
    #[serde(default)]
    pub seed: u64,
}

/// The line (1-based) of a byte offset.
fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

impl Scene {
    /// Parses and checks a scene; `name` (a path or preset) names it in errors.
    pub fn parse(name: &Path, text: &str) -> Result<Self> {
        let bad = |reason: String| Error::Scene {
            path: name.to_path_buf(),
            reason,
        };
        let scene: Scene = toml::from_str(text).map_err(|e| {
            let line = e
                .span()
                .map(|s| format!("line {}: ", line_of(text, s.start)))
                .unwrap_or_default();
            bad(format!("{line}{}", e.message()))
        })?;
        let mut scene = scene;
        scene.base_dir = name.parent().map(Path::to_path_buf).unwrap_or_default();
        Self::check(scene, name, text)
    }

    fn check(scene: Scene, name: &Path, text: &str) -> Result<Self> {
        let sp = Spans { name, text };
        let (h, w) = check_sample(&scene, &sp)?;
        check_materials(&scene, &sp)?;
        check_layout(&scene, &sp, (h, w))?;
        check_effects(&scene, &sp, (h, w))?;
        Ok(scene)
    }

    /// Replaces every seed of the scene (marble layout, veins, noise).
    pub fn set_seed(&mut self, seed: u64) {
        if let Layout::Marble { seed: s, .. } = self.layout.get_mut() {
            *s = seed;
        }
        if let Some(v) = &mut self.effects.veins {
            v.get_mut().seed = seed;
        }
        if let Some(n) = &mut self.effects.noise {
            n.get_mut().seed = seed;
        }
        if let Some(j) = &mut self.effects.light_jitter {
            j.get_mut().seed = seed;
        }
    }

    /// Checks a scene changed after parsing (command-line overrides), as
    /// [`Scene::parse`] checks a file.
    pub fn revalidated(self, name: &Path) -> Result<Self> {
        // the checks only read values; spans of overrides are empty
        let text = String::new();
        Self::check(self, name, &text)
    }

    /// Channels per pixel (the same for every material: checked).
    pub fn channels(&self) -> usize {
        self.materials
            .values()
            .next()
            .map(|m| m.sigma_a.get_ref().len())
            .unwrap_or(0)
    }

    /// The materials in name order, as dipole media per channel.
    pub fn media(&self) -> Vec<(String, Vec<Medium>)> {
        self.materials
            .iter()
            .map(|(name, m)| {
                let media = m
                    .sigma_a
                    .get_ref()
                    .iter()
                    .zip(m.sigma_s_prime.get_ref())
                    .map(|(&sigma_a, &sigma_s_prime)| Medium {
                        sigma_a,
                        sigma_s_prime,
                        eta: *m.eta.get_ref(),
                    })
                    .collect();
                (name.clone(), media)
            })
            .collect()
    }
}

/// Where a scene's errors point: its file, and its text for line numbers.
struct Spans<'a> {
    name: &'a Path,
    text: &'a str,
}

impl Spans<'_> {
    fn bad(&self, reason: String) -> Error {
        Error::Scene {
            path: self.name.to_path_buf(),
            reason,
        }
    }

    /// An error about `key`, naming its line when `span` is in the text.
    fn at(&self, span: std::ops::Range<usize>, key: &str, reason: String) -> Error {
        if span.is_empty() || span.start >= self.text.len() {
            self.bad(format!("key '{key}': {reason}"))
        } else {
            self.bad(format!(
                "line {}: key '{key}': {reason}",
                line_of(self.text, span.start)
            ))
        }
    }
}

/// `[sample]`: grid, pixel pitch, kernel (and what the grid makes the
/// veins cost). Returns the grid.
fn check_sample(scene: &Scene, sp: &Spans<'_>) -> Result<(usize, usize)> {
    let s = &scene.sample;
    let [h, w] = *s.grid.get_ref();
    if h == 0 || w == 0 || h > 1 << 16 || w > 1 << 16 {
        return Err(sp.at(
            s.grid.span(),
            "sample.grid",
            format!("[{h}, {w}] must be positive and at most 65536"),
        ));
    }
    // per-pixel maps (materials, vein sides) are held in memory
    if h * w > 1 << 26 {
        return Err(sp.at(
            s.grid.span(),
            "sample.grid",
            format!("[{h}, {w}] has more than 2^26 pixels (8192 x 8192)"),
        ));
    }
    if let Some(v) = &scene.effects.veins
        && v.get_ref().count.saturating_mul(h * w) > 1 << 29
    {
        return Err(sp.at(
            v.span(),
            "effects.veins.count",
            format!(
                "{} veins over {h} x {w} pixels need more than 2 GiB of vein maps",
                v.get_ref().count
            ),
        ));
    }
    let pitch = *s.pixel_pitch_mm.get_ref();
    if !(pitch > 0.0 && pitch.is_finite()) {
        return Err(sp.at(
            s.pixel_pitch_mm.span(),
            "sample.pixel_pitch_mm",
            format!("{pitch} must be a positive number"),
        ));
    }
    let (kh, kw) = s.kernel.get_ref().dims();
    if kh % 2 == 0 || kw % 2 == 0 || kh > 1023 || kw > 1023 {
        return Err(sp.at(
            s.kernel.span(),
            "sample.kernel",
            format!("{kh} x {kw} must be odd and at most 1023"),
        ));
    }
    Ok((h, w))
}

/// `[materials.*]`: coefficients per channel, the same channels in each,
/// the index of refraction.
fn check_materials(scene: &Scene, sp: &Spans<'_>) -> Result<()> {
    if scene.materials.is_empty() {
        return Err(sp.bad("key 'materials': the scene declares no material".into()));
    }
    let mut channels = None;
    for (name, m) in &scene.materials {
        for (key, v) in [("sigma_a", &m.sigma_a), ("sigma_s_prime", &m.sigma_s_prime)] {
            let full = format!("materials.{name}.{key}");
            let values = v.get_ref();
            if values.is_empty() || values.len() > 64 {
                return Err(sp.at(v.span(), &full, "needs 1 to 64 channels".into()));
            }
            if let Some(bad_v) = values.iter().find(|x| !(**x > 0.0 && x.is_finite())) {
                return Err(sp.at(
                    v.span(),
                    &full,
                    format!("{bad_v} is not a positive coefficient"),
                ));
            }
            match channels {
                None => channels = Some((values.len(), full)),
                Some((n, ref first)) if n != values.len() => {
                    return Err(sp.at(
                        v.span(),
                        &full,
                        format!("has {} channels, {first} has {n}", values.len()),
                    ));
                }
                _ => {}
            }
        }
        let eta = *m.eta.get_ref();
        if !(eta > 1.0 && eta < 3.0) {
            return Err(sp.at(
                m.eta.span(),
                &format!("materials.{name}.eta"),
                format!("{eta} must be in (1, 3)"),
            ));
        }
    }
    Ok(())
}

/// `[layout]`: declared materials and the layout's own parameters.
fn check_layout(scene: &Scene, sp: &Spans<'_>, (h, w): (usize, usize)) -> Result<()> {
    let layout_span = scene.layout.span();
    let known = |m: &str| {
        if scene.materials.contains_key(m) {
            Ok(())
        } else {
            Err(sp.at(
                layout_span.clone(),
                "layout",
                format!(
                    "material '{m}' is not declared (declared: {})",
                    scene
                        .materials
                        .keys()
                        .cloned()
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ))
        }
    };
    match scene.layout.get_ref() {
        Layout::Uniform { material } => known(material)?,
        Layout::Chessboard { materials, cells } => {
            materials.iter().try_for_each(|m| known(m))?;
            if *cells == 0 || *cells > h.max(w) {
                return Err(sp.at(
                    layout_span.clone(),
                    "layout.cells",
                    format!("{cells} must be between 1 and the grid size"),
                ));
            }
        }
        Layout::Image { materials, .. } => {
            if materials.is_empty() || materials.len() > 1000 {
                return Err(sp.at(
                    layout_span.clone(),
                    "layout.materials",
                    "an image layout lists 1 to 1000 materials".into(),
                ));
            }
            materials.iter().try_for_each(|m| known(m))?;
        }
        Layout::Marble {
            materials,
            period_mm,
            turbulence,
            fraction,
            ..
        } => {
            materials.iter().try_for_each(|m| known(m))?;
            if !(*period_mm > 0.0
                && period_mm.is_finite()
                && *turbulence >= 0.0
                && turbulence.is_finite()
                && *fraction > 0.0
                && *fraction < 1.0)
            {
                return Err(sp.at(
                    layout_span.clone(),
                    "layout",
                    "marble needs period_mm > 0, turbulence >= 0, 0 < fraction < 1".into(),
                ));
            }
        }
    }
    Ok(())
}

/// `[effects]` and `sample.lights`.
fn check_effects(scene: &Scene, sp: &Spans<'_>, (h, w): (usize, usize)) -> Result<()> {
    let s = &scene.sample;
    if let Some(v) = &scene.effects.veins {
        let x = v.get_ref();
        if !(x.width_mm > 0.0
            && x.width_mm.is_finite()
            && (0.0..=1.0).contains(&x.strength)
            && x.smoothness >= 0.0
            && x.smoothness.is_finite()
            && x.count <= 1000)
        {
            return Err(sp.at(
                v.span(),
                "effects.veins",
                "needs count <= 1000, width_mm > 0, 0 <= strength <= 1, smoothness >= 0".into(),
            ));
        }
    }
    if let Some(l) = &s.lights {
        let [lh, lw] = *l.get_ref();
        if lh == 0 || lw == 0 || lh > h || lw > w {
            return Err(sp.at(
                l.span(),
                "sample.lights",
                format!("[{lh}, {lw}] must be positive and at most the grid [{h}, {w}]"),
            ));
        }
    }
    if let Some(j) = &scene.effects.light_jitter {
        let x = j.get_ref().sigma_px;
        if !(x >= 0.0 && x.is_finite()) {
            return Err(sp.at(
                j.span(),
                "effects.light_jitter.sigma_px",
                format!("{x} must be >= 0"),
            ));
        }
    }
    if let Some(b) = &scene.effects.blur {
        let x = b.get_ref().sigma_px;
        if !(x > 0.0 && x <= 50.0) {
            return Err(sp.at(
                b.span(),
                "effects.blur.sigma_px",
                format!("{x} must be in (0, 50]"),
            ));
        }
    }
    if let Some(n) = &scene.effects.noise {
        let x = n.get_ref();
        if !(x.photons > 0.0 && x.photons.is_finite() && x.read >= 0.0 && x.read.is_finite()) {
            return Err(sp.at(
                n.span(),
                "effects.noise",
                "needs photons > 0 and read >= 0".into(),
            ));
        }
    }
    Ok(())
}
