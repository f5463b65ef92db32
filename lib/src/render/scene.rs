//! A render scene (TOML): the flat sample seen from straight above, its
//! lights, and what the image shows.
//!
//! Positions are in *sample units*: the sample's width is 1, x runs along
//! the light grid's columns and y along its rows (y spans H / W), z is the
//! height above the surface. So one scene serves a material of any grid
//! size. Unknown keys are errors that name the key and its line.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{Error, Result};

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderScene {
    /// Where the scene was read from (a built-in's name): errors name it.
    #[serde(skip)]
    pub source: std::path::PathBuf,
    #[serde(default)]
    pub image: ImageOptions,
    #[serde(default, rename = "light")]
    pub lights: Vec<Light>,
    /// Fresnel transmission at entry and exit, computed only if declared.
    pub fresnel: Option<Fresnel>,
    /// A specular surface reflection, computed only if declared.
    pub specular: Option<Specular>,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageOptions {
    /// Irradiance samples per grid cell along each axis (the spot's edge is
    /// antialiased); the image has one pixel per light-grid point.
    #[serde(default = "one")]
    pub supersample: usize,
    /// Stops of exposure applied before tone mapping (PNG only).
    #[serde(default)]
    pub exposure: f64,
    /// Area of one grid cell, Delta A in Lo = sum E Rd Delta A (1: Rd per
    /// cell, as datasets store it).
    #[serde(default = "unit")]
    pub cell_area: f64,
}

impl Default for ImageOptions {
    fn default() -> Self {
        ImageOptions {
            supersample: 1,
            exposure: 0.0,
            cell_area: 1.0,
        }
    }
}

fn one() -> usize {
    1
}
fn unit() -> f64 {
    1.0
}
fn white() -> [f64; 3] {
    [1.0, 1.0, 1.0]
}
fn down() -> [f64; 3] {
    [0.0, 0.0, -1.0]
}

/// A light. Intensities are per channel (one value is used for all).
#[derive(Clone, Debug, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
pub enum Light {
    /// A spot: irradiance I cos(theta) / r^2 inside a cone around
    /// `direction`, fading to 0 over `falloff_deg` at the cone's edge.
    Spot {
        position: [f64; 3],
        #[serde(default = "down")]
        direction: [f64; 3],
        cone_angle_deg: f64,
        #[serde(default)]
        falloff_deg: f64,
        #[serde(default = "white")]
        intensity: [f64; 3],
    },
    /// A point light: I cos(theta) / r^2.
    Point {
        position: [f64; 3],
        #[serde(default = "white")]
        intensity: [f64; 3],
    },
    /// Parallel light along `direction`: E cos(theta).
    Directional {
        #[serde(default = "down")]
        direction: [f64; 3],
        #[serde(default = "white")]
        intensity: [f64; 3],
    },
    /// An image projected straight down onto the sample, stretched over it:
    /// E = intensity * the image's first channel (PNG in [0, 1], or EXR).
    Pattern {
        image: PathBuf,
        #[serde(default = "white")]
        intensity: [f64; 3],
    },
}

/// Fresnel transmittance 1 - F(theta) (Schlick's approximation) at entry,
/// for the light's incidence, and at exit, for the view straight down.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fresnel {
    pub eta: f64,
}

/// Blinn-Phong highlight seen from straight above: for each light,
/// strength * E * (n . h)^exponent, h the half vector of the light and the
/// view.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Specular {
    pub strength: f64,
    pub exponent: f64,
}

fn finite3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// A light's intensity: finite and not negative (light is not removed).
fn intensity_ok(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite() && *x >= 0.0)
}

/// The most lights a scene may hold. Rendering evaluates each at every
/// supersample of every light point (a 2048 x 2048 material at the default
/// supersampling, 256 lights: 4.3e9 evaluations, tens of seconds), so a
/// scene of a million point lights is refused rather than run for hours.
pub const MAX_LIGHTS: usize = 256;

impl RenderScene {
    /// Reads and checks a scene; `base` resolves pattern image paths.
    pub fn parse(path: &Path, text: &str) -> Result<Self> {
        let bad = |reason: String| Error::Scene {
            path: path.into(),
            reason,
        };
        let mut scene: RenderScene = toml::from_str(text).map_err(|e| bad(e.to_string()))?;
        scene.source = path.into();
        let base = path.parent().unwrap_or(Path::new("."));
        if scene.lights.is_empty() {
            return Err(bad("no [[light]]: the sample would be dark".into()));
        }
        if scene.lights.len() > MAX_LIGHTS {
            return Err(bad(format!(
                "{} lights, more than a scene may hold ({MAX_LIGHTS}): each is evaluated at \
                 every supersample of every light point",
                scene.lights.len()
            )));
        }
        let im = &scene.image;
        if im.supersample == 0 || im.supersample > 16 {
            return Err(bad("image.supersample must be between 1 and 16".into()));
        }
        if !(im.exposure.is_finite() && im.cell_area.is_finite() && im.cell_area > 0.0) {
            return Err(bad(
                "image.exposure must be finite and image.cell_area positive".into(),
            ));
        }
        for (i, light) in scene.lights.iter_mut().enumerate() {
            let at = |what: &str| bad(format!("light {}: {what}", i + 1));
            match light {
                Light::Spot {
                    position,
                    direction,
                    cone_angle_deg,
                    falloff_deg,
                    intensity,
                } => {
                    if !finite3(position) || !finite3(direction) || !intensity_ok(intensity) {
                        return Err(at(
                            "position and direction must be finite, intensity finite and >= 0",
                        ));
                    }
                    if !(*cone_angle_deg > 0.0 && *cone_angle_deg < 90.0) {
                        return Err(at("cone_angle_deg must be in (0, 90)"));
                    }
                    if !(*falloff_deg >= 0.0 && *falloff_deg <= *cone_angle_deg) {
                        return Err(at("falloff_deg must be in [0, cone_angle_deg]"));
                    }
                    if direction.iter().all(|&d| d == 0.0) {
                        return Err(at("direction must not be zero"));
                    }
                    if position[2] <= 0.0 {
                        return Err(at("position z (the height) must be above the surface"));
                    }
                }
                Light::Point {
                    position,
                    intensity,
                } => {
                    if !finite3(position) || !intensity_ok(intensity) || position[2] <= 0.0 {
                        return Err(at(
                            "position must be finite and above the surface (z > 0), intensity >= 0",
                        ));
                    }
                }
                Light::Directional {
                    direction,
                    intensity,
                } => {
                    if !finite3(direction) || !intensity_ok(intensity) || direction[2] >= 0.0 {
                        return Err(at(
                            "direction must be finite and point down (z < 0), intensity >= 0",
                        ));
                    }
                }
                Light::Pattern { image, intensity } => {
                    if !intensity_ok(intensity) {
                        return Err(at("intensity must be finite and >= 0"));
                    }
                    if image.is_relative() {
                        *image = base.join(&*image);
                    }
                }
            }
        }
        if let Some(f) = &scene.fresnel
            && !(f.eta.is_finite() && f.eta > 0.0)
        {
            return Err(bad("fresnel.eta must be positive".into()));
        }
        if let Some(s) = &scene.specular
            && !(s.strength.is_finite()
                && s.strength >= 0.0
                && s.exponent.is_finite()
                && s.exponent > 0.0)
        {
            return Err(bad(
                "specular.strength must be >= 0 and specular.exponent > 0".into(),
            ));
        }
        Ok(scene)
    }

    pub fn open(path: &Path) -> Result<Self> {
        let text =
            crate::input::read_to_string(path, crate::input::SCENE_LIMIT, "a render scene (TOML)")?;
        Self::parse(path, &text)
    }
}

/// `render --example`: one spot lighting a disc of radius about 0.2 sample
/// widths (under a quarter of the sample), diffuse term only.
pub const EXAMPLE: &str = r#"# A render scene for `sssfactor render SCENE --material M -o OUT.exr`.
# Positions are in sample units: the sample is 1 wide (x along its columns,
# y along its rows), z is the height above it. So this scene fits a material
# of any grid size.

[image]
supersample = 2      # irradiance samples per cell and axis (antialiased spot edge)
exposure = 0.0       # stops, for the PNG only
cell_area = 1.0      # Delta A in Lo(xo) = sum over xi of E(xi) Rd(xi, xo) Delta A

# A spot 1 sample width above the centre, pointing straight down: its
# 11-degree cone (with a 2-degree soft edge) lights a disc of radius
# tan(11 deg) = 0.19, about 12% of the sample.
[[light]]
type = "spot"
position = [0.5, 0.5, 1.0]
direction = [0.0, 0.0, -1.0]
cone_angle_deg = 11.0
falloff_deg = 2.0
intensity = [1.0, 1.0, 1.0]

# Other lights: { type = "point", position, intensity },
# { type = "directional", direction, intensity },
# { type = "pattern", image = "mask.png", intensity } (projected from above).
# Optional terms, computed only when declared:
# [fresnel]   eta = 1.3                      transmission at entry and exit
# [specular]  strength = 0.04, exponent = 200   a highlight seen from above
"#;
