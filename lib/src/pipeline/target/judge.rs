//! What meets an error target: an RMSE or PSNR by the file's measured
//! figures (its header's, measured on the data), a render PSNR by
//! rendering the file under the scene and comparing it with the data's
//! render of that scene, made once for the whole search. So the figure
//! that decides is the one `eval --render SCENE` reports for the file.

use super::options::Target;
use crate::dataset::RowSource;
use crate::error::Result;
use crate::model::Representation;
use crate::progress::Progress;
use crate::render::RenderScene;
use crate::render::measure::{Reference, RenderError};

/// A search's judge of files against its error target.
pub(super) struct Judge {
    goal: Target,
    /// The data's render, for a render target.
    reference: Option<Reference>,
}

impl Judge {
    /// The judge of `goal`; a render target renders the data under `scene`
    /// once here (its lit rows read: a fraction of a pass).
    pub fn new(
        goal: Target,
        data: &dyn RowSource,
        scene: &(String, RenderScene),
        progress: &dyn Progress,
    ) -> Result<Judge> {
        let reference = match goal {
            Target::RenderPsnr(_) => {
                progress.stage(&format!("rendering the data ({})", scene.0));
                Some(Reference::new(data, &scene.0, &scene.1)?)
            }
            _ => None,
        };
        Ok(Judge { goal, reference })
    }

    pub fn goal(&self) -> Target {
        self.goal
    }

    /// Whether the target is a render's.
    pub fn renders(&self) -> bool {
        self.reference.is_some()
    }

    /// The render PSNR of `model` under the target's scene (a render
    /// target only).
    pub fn render_psnr<M: Representation>(&self, model: &M) -> Result<f64> {
        let reference = self.reference.as_ref().expect("a render target");
        Ok(reference.error(model)?.psnr)
    }

    /// `model`'s render error under the target's scene; None but for a
    /// render target.
    pub fn error<M: Representation>(&self, model: &M) -> Result<Option<RenderError>> {
        self.reference.as_ref().map(|r| r.error(model)).transpose()
    }

    /// The figure the target is on, for `model`: its RMSE (for an RMSE or
    /// PSNR target; lower is better) or its render PSNR (higher is
    /// better). See [`Judge::better`].
    pub fn figure<M: Representation>(&self, model: &M) -> Result<f64> {
        match self.goal {
            Target::RenderPsnr(_) => self.render_psnr(model),
            _ => Ok(model.header().fit.rmse),
        }
    }

    /// The worst figure, below every other by [`Judge::better`].
    pub fn worst(&self) -> f64 {
        match self.goal {
            Target::RenderPsnr(_) => f64::NEG_INFINITY,
            _ => f64::INFINITY,
        }
    }

    /// Whether figure `a` is better than `b`.
    pub fn better(&self, a: f64, b: f64) -> bool {
        match self.goal {
            Target::RenderPsnr(_) => a > b,
            _ => a < b,
        }
    }

    /// Whether `model` meets the (error) target.
    pub fn meets<M: Representation>(&self, model: &M) -> Result<bool> {
        let fit = &model.header().fit;
        Ok(match self.goal {
            Target::Rmse(x) => fit.rmse <= x,
            Target::Psnr(db) => fit.psnr >= db,
            Target::RenderPsnr(db) => self.render_psnr(model)? >= db,
            Target::MaxBytes(_) => unreachable!("error targets only"),
        })
    }

    /// A figure as error messages give it.
    pub fn describe(&self, figure: f64) -> String {
        match self.goal {
            Target::RenderPsnr(_) => format!("render PSNR {figure:.2} dB"),
            _ => format!("RMSE {figure:.4e}"),
        }
    }
}
