//! Render error: how far a model's render is from the same render of the
//! data it models. Dataset RMSE weighs every (xi, xo) pair alike, so a vein
//! that fades costs it little; a render sums each exit point's light over
//! every lit entry point, so the same fading shows. Both renders are made
//! by the renderer's code ([`super::render_model`],
//! [`super::render_source`]) and compared as `compare` compares two EXR
//! files, so the figures equal what a user gets from `render` twice and
//! `compare`.

use std::path::Path;
use std::time::Instant;

use serde::Serialize;

use super::image::{FloatImage, compare};
use super::scene::RenderScene;
use super::{render_model, render_source};
use crate::dataset::RowSource;
use crate::error::{Error, Result};
use crate::model::Representation;

/// The scenes every evaluation renders unless told otherwise.
pub const BUILTIN: [&str; 2] = ["spot", "uniform"];

/// The scenes an evaluation measures: every built-in when `named` is
/// empty, else each one named (a built-in's name, unless a file of that
/// name exists, or a scene file), named as given.
pub fn scenes(named: &[std::path::PathBuf]) -> Result<Vec<(String, RenderScene)>> {
    if named.is_empty() {
        return Ok(BUILTIN
            .iter()
            .map(|&name| (name.to_string(), builtin(name).expect("a built-in")))
            .collect());
    }
    named
        .iter()
        .map(|path| {
            let name = path.to_string_lossy().into_owned();
            match builtin(&name) {
                Some(scene) if !path.exists() => Ok((name, scene)),
                _ => Ok((name, RenderScene::open(path)?)),
            }
        })
        .collect()
}

/// A built-in scene by name: `spot`, the example of `render --example` (a
/// spot lighting a disc of about a fifth of the sample's width: edges and
/// the light's fall-off), or `uniform`, light straight down with unit
/// irradiance on every point (each exit point's total: what a lit slab
/// shows).
pub fn builtin(name: &str) -> Option<RenderScene> {
    let text = match name {
        "spot" => super::scene::EXAMPLE,
        "uniform" => UNIFORM,
        _ => return None,
    };
    let scene = RenderScene::parse(Path::new(name), text).expect("built-in scenes parse");
    Some(scene)
}

const UNIFORM: &str = r#"
[[light]]
type = "directional"
direction = [0.0, 0.0, -1.0]
intensity = [1.0, 1.0, 1.0]
"#;

/// One scene's render of a model against the same render of the data.
#[derive(Clone, Debug, Serialize)]
pub struct RenderError {
    /// The scene: a built-in name or the scene file's path.
    pub scene: String,
    pub rmse: f64,
    /// dB, with the data render's largest value as peak.
    pub psnr: f64,
    pub peak: f64,
    pub mean_abs_err: f64,
    pub max_abs_err: f64,
    /// Light points with irradiance: the rows each render read or
    /// reconstructed (the cost is in proportion to them).
    pub lit_points: usize,
    pub seconds: f64,
}

/// Renders `model` and `data` under `scene` and compares them.
pub fn render_error<M: Representation>(
    model: &M,
    data: &dyn RowSource,
    name: &str,
    scene: &RenderScene,
) -> Result<RenderError> {
    Reference::new(data, name, scene)?.error(model)
}

/// The data's render under a scene, kept to measure many models against
/// (a sweep's candidates) without rendering the data again.
pub struct Reference {
    name: String,
    scene: RenderScene,
    shape: crate::dataset::Shape,
    image: FloatImage,
    lit_points: usize,
    seconds: f64,
}

impl Reference {
    pub fn new(data: &dyn RowSource, name: &str, scene: &RenderScene) -> Result<Self> {
        let start = Instant::now();
        let r = render_source(data, scene)?;
        let lit_points = r.rows_evaluated;
        Ok(Reference {
            name: name.to_string(),
            scene: scene.clone(),
            shape: data.shape(),
            image: FloatImage::new(r.width, r.height, r.channels, r.pixels),
            lit_points,
            seconds: start.elapsed().as_secs_f64(),
        })
    }

    /// The data's render.
    pub fn image(&self) -> &FloatImage {
        &self.image
    }

    /// `model`'s render against the data's.
    pub fn error<M: Representation>(&self, model: &M) -> Result<RenderError> {
        Ok(self.render(model)?.0)
    }

    /// `model`'s render against the data's, and the render.
    pub fn render<M: Representation>(&self, model: &M) -> Result<(RenderError, FloatImage)> {
        let start = Instant::now();
        if model.shape() != self.shape {
            return Err(Error::Mismatch {
                what: "render error: dataset and model shapes",
                left: format!("dataset {}", self.shape),
                right: format!("model {}", model.shape()),
            });
        }
        let r = render_model(model, &self.scene)?;
        let test = FloatImage::new(r.width, r.height, r.channels, r.pixels);
        let c = compare(&self.image, &test).map_err(|reason| Error::Mismatch {
            what: "render error: the two renders",
            left: self.name.clone(),
            right: reason,
        })?;
        let error = RenderError {
            scene: self.name.clone(),
            rmse: c.rmse,
            psnr: c.psnr,
            peak: c.peak,
            mean_abs_err: c.mean_abs_err,
            max_abs_err: c.max_abs_err,
            lit_points: self.lit_points,
            seconds: self.seconds + start.elapsed().as_secs_f64(),
        };
        Ok((error, test))
    }
}
