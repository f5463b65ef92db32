//! `simulate` (scenes and presets) and `generate` (procedural data of any size).

use super::summary::outln;
use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;
use std::time::Instant;

use serde::Serialize;

use super::summary::{Wrote, emit};
use crate::cli::args::{GenerateArgs, SimulateArgs};
use crate::cli::bars::rows_bar;
use sssfactor::dataset::{RowSource, Shape};
use sssfactor::error::{Error, Result, Setting};
use sssfactor::npy_out::write_npy;
use sssfactor::synth::Synthetic;

/// A preset's first sentence: its leading comment lines joined (a
/// description is never cut mid-sentence).
fn about(text: &str) -> String {
    let joined = text
        .lines()
        .map_while(|l| l.strip_prefix('#'))
        .map(str::trim)
        .take_while(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ");
    match joined.find(". ") {
        Some(end) => joined[..=end].to_string(),
        None => joined,
    }
}

pub(super) fn simulate(a: &SimulateArgs, quiet: bool) -> Result<()> {
    use sssfactor::simulate::{self, Simulation};
    if a.list {
        for (name, text) in simulate::PRESETS {
            outln!("{name:<14} {}", about(text))?;
        }
        return Ok(());
    }
    if let Some(name) = &a.print {
        let text = simulate::preset(name).ok_or_else(|| Error::Option {
            option: Setting::Caller("--print"),
            reason: format!(
                "no preset '{name}' (presets: {})",
                simulate::PRESETS.map(|(n, _)| n).join(", ")
            ),
        })?;
        super::summary::to_stdout(format_args!("{text}"))?;
        return Ok(());
    }
    let (scene_arg, output) = match (&a.scene, &a.output) {
        (Some(s), Some(o)) => (s, o),
        _ => unreachable!("clap requires SCENE and --output without --list or --print"),
    };
    let to_npy = output
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("npy"));
    if to_npy {
        sssfactor::output::check_destination(output, a.force)?;
    }
    let (mut scene, name) = simulate::load(scene_arg)?;
    if let Some((h, w)) = a.grid {
        scene.sample.grid = toml::Spanned::new(0..0, [h, w]);
    }
    if let Some((kh, kw)) = a.kernel {
        scene.sample.kernel = toml::Spanned::new(0..0, simulate::scene::Kernel::Rect([kh, kw]));
    }
    if let Some(seed) = a.seed {
        scene.set_seed(seed);
    }
    // the overrides are checked as the file's own values are
    let scene = scene.revalidated(Path::new(&name))?;
    let sim = Simulation::new(&scene, &name)?;
    let shape = sim.shape();
    let start = Instant::now();
    let bytes = if to_npy {
        let bar = rows_bar(quiet || a.json);
        bar.set_message("simulating");
        let bytes = write_npy(output, &sim, a.force, a.budget.mem_budget, 0, &bar)?;
        bar.finish_and_clear();
        bytes
    } else {
        let bar = crate::cli::bars::counting_bar(quiet || a.json, "images");
        bar.set_message("simulating images");
        let bytes = simulate::capture_out::write_capture(&sim, output, a.force, &bar)?;
        bar.finish_and_clear();
        bytes
    };
    let seconds = start.elapsed().as_secs_f64();
    let entries = if to_npy {
        shape.element_count().unwrap_or(0)
    } else {
        let (h, w) = sim.grid();
        shape.rows() as u64 * (h * w) as u64 * shape.c
    };
    let summary = SimulateSummary {
        scene: &name,
        output,
        kind: if to_npy { "dataset" } else { "capture" },
        shape,
        effects_applied: sim.effects_applied(),
        effect_seconds: sim.effect_seconds().into_iter().collect(),
        entries,
        seconds,
        entries_per_second: entries as f64 / seconds.max(1e-9),
        bytes,
    };
    emit(&summary, a.json)?;
    Ok(())
}

pub(super) fn generate(a: &GenerateArgs, quiet: bool) -> Result<()> {
    let synth = Synthetic::new(a.grid, a.kernel, a.channels, a.layout);
    synth.shape().validate().map_err(|reason| Error::Option {
        option: Setting::Caller("--grid/--kernel/--channels"),
        reason,
    })?;
    let bar = rows_bar(quiet);
    bar.set_message("generating");
    let start = Instant::now();
    let bytes = write_npy(&a.output, &synth, a.force, a.budget.mem_budget, 0, &bar)?;
    bar.finish_and_clear();
    let wrote = Wrote {
        path: &a.output,
        bytes,
        shape: Some(synth.shape()),
    };
    outln!("{wrote} in {:.1} s", start.elapsed().as_secs_f64())?;
    Ok(())
}

/// What `simulate` reports.
#[derive(Serialize)]
struct SimulateSummary<'a> {
    scene: &'a str,
    output: &'a Path,
    /// "dataset" (a `.npy`) or "capture" (a folder).
    kind: &'static str,
    #[serde(serialize_with = "super::summary::shape_array")]
    shape: Shape,
    effects_applied: Vec<&'static str>,
    effect_seconds: BTreeMap<&'static str, f64>,
    entries: u64,
    seconds: f64,
    entries_per_second: f64,
    bytes: u64,
}

impl fmt::Display for SimulateSummary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} in {:.2} s: {}",
            Wrote {
                path: self.output,
                bytes: self.bytes,
                shape: Some(self.shape),
            },
            self.seconds,
            self.effects_applied.join(", ")
        )
    }
}
