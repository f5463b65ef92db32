//! What each subcommand does: validated options in, library calls, a summary
//! out (human text, or JSON with `--json`). Kept apart from `main.rs` so the
//! binary only parses, runs and maps errors to exit codes.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use serde_json::json;
use signal_hook::consts::{SIGINT, SIGTERM};

use crate::cli::args::{
    Cli, Command, CompressArgs, ConvertArgs, DecodeArgs, DemoArgs, EvalArgs, GenerateArgs,
    InspectArgs, SimulateArgs, SolverArgs,
};
use crate::cli::args::{InputLayout, Method, NonFinite};
use crate::cli::bars::rows_bar;
use sssfactor::budget::{self, human};
use sssfactor::capture::{BadImage, Capture, OnBadImage};
use sssfactor::checkpoint::Checkpointer;
use sssfactor::dataset::{
    Fingerprint, FullWindow, Layout, NpyDataset, RowSource, ZeroNonFinite, write_npy,
};
use sssfactor::error::{Error, Result};
use sssfactor::model::{AnyModel, Model, Representation};
use sssfactor::pipeline::{self, CompressOptions};
use sssfactor::solve::rank1::Rank1Options;
use sssfactor::solve::subspace::SubspaceOptions;
use sssfactor::synth::Synthetic;

mod baseline;
mod render;
mod sweep;

/// Runs one parsed command line.
pub fn run(cli: &Cli) -> Result<()> {
    match &cli.command {
        Command::Compress(a) => compress(a, cli.quiet),
        Command::Convert(a) => convert(a, cli.quiet),
        Command::Simulate(a) => simulate(a, cli.quiet),
        Command::Decode(a) => decode(a, cli.quiet),
        Command::Eval(a) => eval(a, cli.quiet),
        Command::Inspect(a) => inspect(a),
        Command::Demo(a) => demo(a, cli.quiet),
        Command::Generate(a) => generate(a, cli.quiet),
        Command::Sweep(a) => sweep::sweep(a, cli.quiet),
        Command::CompareMethods(a) => baseline::compare_methods(a, cli.quiet),
        Command::Render(a) => render::render(a),
        Command::Compare(a) => render::compare(a),
        Command::Albedo(a) => render::albedo(a),
    }
}

fn file_len(path: &Path) -> Result<u64> {
    std::fs::metadata(path)
        .map(|m| m.len())
        .map_err(|e| Error::io(path, e))
}

/// Opens an input dataset in the layout the command line names, reading
/// non-finite values as zero if asked to.
fn open_input(path: &Path, layout: &InputLayout) -> Result<ZeroNonFinite<'static>> {
    if path.join("capture.json").is_file() {
        return Err(Error::Npy {
            path: path.into(),
            reason: "a capture folder, not a dataset: convert it first \
                     (sssfactor convert DIR -o DATA.npy --kernel K)"
                .into(),
        });
    }
    let source = open_layout(path, layout)?;
    Ok(ZeroNonFinite::new(
        source,
        layout.nonfinite == NonFinite::Zero,
    ))
}

fn open_layout(path: &Path, layout: &InputLayout) -> Result<Box<dyn RowSource>> {
    match (layout.layout, &layout.kernel) {
        (Layout::Offset, None) => Ok(Box::new(NpyDataset::open(path)?)),
        (Layout::Offset, Some(_)) => Err(Error::Option {
            option: "--kernel",
            reason: "applies to --layout full only (an offset dataset has its kernel in its shape)"
                .into(),
        }),
        (Layout::Full, None) => Err(Error::Option {
            option: "--kernel",
            reason: "--layout full needs the window to cut, e.g. --kernel 31".into(),
        }),
        (Layout::Full, Some(kernel)) => Ok(Box::new(FullWindow::new(
            NpyDataset::open_layout(path, Layout::Full)?,
            *kernel,
        )?)),
    }
}

fn print_json(value: &serde_json::Value) {
    println!(
        "{}",
        serde_json::to_string_pretty(value).expect("JSON values serialize")
    );
}

/// A capture folder converted for `compress`.
struct Converted {
    dataset: PathBuf,
    keep: bool,
    /// The dataset of an interrupted run was there already.
    reused: bool,
    images: usize,
    /// None when the dataset was reused (the conversion that made it knew).
    bad_images: Option<Vec<BadImage>>,
    seconds: f64,
    fingerprint: Fingerprint,
}

/// Opens a capture folder as `convert` and `compress` read it.
fn open_capture(dir: &Path, layout: &InputLayout, on_bad: OnBadImage) -> Result<Capture> {
    if layout.layout != Layout::Offset {
        return Err(Error::Option {
            option: "--layout",
            reason: "a capture folder is cropped around each light: leave --layout out".into(),
        });
    }
    let kernel = layout.kernel.ok_or_else(|| Error::Option {
        option: "--kernel",
        reason: "a capture folder needs the window to crop around each light, e.g. --kernel 31"
            .into(),
    })?;
    Capture::open(dir, kernel, on_bad)
}

/// Decodes every image of `capture` once into the dataset `output`.
fn convert_into(
    capture: &Capture,
    output: &Path,
    overwrite: bool,
    budget: u64,
    quiet: bool,
) -> Result<(u64, f64)> {
    let bar = crate::cli::bars::counting_bar(quiet, "images");
    bar.set_message("decoding images");
    let start = Instant::now();
    sssfactor::output::remove_stale_temps(output)?;
    let bytes = write_npy(output, capture, overwrite, budget, 0, &bar)?;
    bar.finish_and_clear();
    Ok((bytes, start.elapsed().as_secs_f64()))
}

/// `compress CAPTURE_DIR`: the folder is converted once into a working
/// dataset (OUTPUT.dataset.npy, or --keep-dataset PATH), which the passes
/// then read; a resumed run reuses the dataset its first run made.
fn convert_for_compress(a: &CompressArgs, quiet: bool) -> Result<Converted> {
    let capture = open_capture(&a.input, &a.input_layout, a.capture.on_bad_image)?;
    let (dataset, keep) = match &a.keep_dataset {
        Some(p) => (p.clone(), true),
        None => {
            let mut name = a.output.as_os_str().to_owned();
            name.push(".dataset.npy");
            (PathBuf::from(name), false)
        }
    };
    let checkpoint = checkpoint_path(a);
    if dataset == a.output || (!a.no_checkpoint && dataset == checkpoint) {
        return Err(Error::Option {
            option: "--keep-dataset",
            reason: format!(
                "{} is the output or the checkpoint; choose another path",
                dataset.display()
            ),
        });
    }
    let fingerprint = capture.fingerprint().expect("captures have fingerprints");
    let images = capture.manifest().images.len();
    let ckpt_exists = !a.no_checkpoint && checkpoint.exists();
    if a.resume && ckpt_exists && dataset.is_file() {
        // the checkpoint's identity holds the capture's fingerprint: a
        // changed folder is refused when the checkpoint is loaded
        return Ok(Converted {
            dataset,
            keep,
            reused: true,
            images,
            bad_images: None,
            seconds: 0.0,
            fingerprint,
        });
    }
    let (_, seconds) = convert_into(
        &capture,
        &dataset,
        !keep || a.force,
        a.budget.mem_budget,
        quiet || a.json,
    )?;
    Ok(Converted {
        dataset,
        keep,
        reused: false,
        images,
        bad_images: Some(capture.bad_images()),
        seconds,
        fingerprint,
    })
}

fn convert(a: &ConvertArgs, quiet: bool) -> Result<()> {
    let layout = InputLayout {
        layout: Layout::Offset,
        kernel: Some(a.kernel),
        nonfinite: NonFinite::Error,
    };
    sssfactor::output::check_destination(&a.output, a.force)?;
    let capture = open_capture(&a.input, &layout, a.capture.on_bad_image)?;
    let (bytes, seconds) = convert_into(
        &capture,
        &a.output,
        a.force,
        a.budget.mem_budget,
        quiet || a.json,
    )?;
    let images = capture.manifest().images.len();
    let read = capture.fingerprint().map(|f| f.bytes).unwrap_or(0);
    let bad = capture.bad_images();
    let shape = capture.shape();
    let summary = json!({
        "input": a.input, "output": a.output, "shape": shape.as_array(), "images": images,
        "bad_images": bad, "seconds": seconds,
        "images_per_second": images as f64 / seconds.max(1e-9),
        "image_bytes": read, "mb_per_second": read as f64 / seconds.max(1e-9) / 1e6,
        "bytes_written": bytes,
    });
    if a.json {
        print_json(&summary);
    } else {
        println!(
            "wrote {} ({}, shape {}) from {images} images in {seconds:.2} s ({:.0} images/s, {:.1} MB/s of EXR)",
            a.output.display(),
            human(bytes),
            shape,
            images as f64 / seconds.max(1e-9),
            read as f64 / seconds.max(1e-9) / 1e6
        );
        for b in &bad {
            println!(
                "  zero row for light [{}, {}]: {}: {}",
                b.index[0],
                b.index[1],
                b.file.display(),
                b.reason
            );
        }
    }
    Ok(())
}

fn simulate(a: &SimulateArgs, quiet: bool) -> Result<()> {
    use sssfactor::simulate::{self, Simulation};
    if a.list {
        for (name, text) in simulate::PRESETS {
            let about = text.lines().next().unwrap_or("").trim_start_matches("# ");
            println!("{name:<14} {about}");
        }
        return Ok(());
    }
    if let Some(name) = &a.print {
        let text = simulate::preset(name).ok_or_else(|| Error::Option {
            option: "--print",
            reason: format!(
                "no preset '{name}' (presets: {})",
                simulate::PRESETS.map(|(n, _)| n).join(", ")
            ),
        })?;
        print!("{text}");
        return Ok(());
    }
    let (scene_arg, output) = match (&a.scene, &a.output) {
        (Some(s), Some(o)) => (s, o),
        _ => unreachable!("clap requires SCENE and --output without --list or --print"),
    };
    let to_npy = output.extension().is_some_and(|e| e == "npy");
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
    let effect_seconds: serde_json::Map<String, serde_json::Value> = sim
        .effect_seconds()
        .into_iter()
        .map(|(e, s)| (e.to_string(), json!(s)))
        .collect();
    let summary = json!({
        "scene": name, "output": output, "kind": if to_npy { "dataset" } else { "capture" },
        "shape": shape.as_array(),
        "effects_applied": sim.effects_applied(), "effect_seconds": effect_seconds,
        "entries": entries, "seconds": seconds,
        "entries_per_second": entries as f64 / seconds.max(1e-9), "bytes": bytes,
    });
    if a.json {
        print_json(&summary);
    } else {
        println!(
            "wrote {} ({}, shape {}) in {seconds:.2} s: {}",
            output.display(),
            human(bytes),
            shape,
            sim.effects_applied().join(", ")
        );
    }
    Ok(())
}

/// `--resume` of a run killed after its output was renamed into place but
/// before its checkpoint was removed: outputs appear only complete, so if
/// the output is what this command makes (same program version, input
/// fingerprint, T, P, shift, solver: results are deterministic) and the
/// checkpoint is of the same run, the run is done and the stale checkpoint
/// goes. Otherwise the output is another run's, not overwritten without
/// --force.
fn finish_completed(a: &CompressArgs, opts: &CompressOptions, checkpoint: &Path) -> Result<()> {
    let output = &a.output;
    let exists = || {
        Error::io(
            output,
            std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                "already exists (pass --force to overwrite)",
            ),
        )
    };
    if a.input.is_dir() {
        return Err(exists());
    }
    let (Ok(model), Ok(ckpt), Ok(data)) = (
        Model::open(output),
        sssfactor::checkpoint::read_header(checkpoint),
        open_input(&a.input, &a.input_layout),
    ) else {
        return Err(exists());
    };
    let mut now = pipeline::identity(&data, opts);
    let saved = &ckpt["identity"];
    // the file's own header must say it is this run's result...
    let h = &model.header;
    let made_by = json!({
        "version": h.created_by.strip_prefix("sssfactor ").unwrap_or(""),
        "input": h.input, "shape": h.shape, "-T": h.terms, "-P": h.degree,
        "--shift": h.shift, "--solver": h.solver.name,
    });
    let header_matches = made_by
        .as_object()
        .expect("an object")
        .iter()
        .all(|(k, v)| now[k] == *v);
    // ...and the checkpoint must be of this run (the mtime aside: the
    // header has none, and the content fingerprint matched)
    if let Some(m) = saved["input"].get("mtime_ns") {
        now["input"]["mtime_ns"] = m.clone();
    }
    let ckpt_matches = now
        .as_object()
        .expect("an object")
        .iter()
        .all(|(k, v)| saved[k] == *v);
    if !(header_matches && ckpt_matches) {
        return Err(exists());
    }
    sssfactor::output::remove_stale_temps(checkpoint)?;
    std::fs::remove_file(checkpoint).map_err(|e| Error::io(checkpoint, e))?;
    println!(
        "{} is complete: the interrupted run finished writing it; removed its checkpoint {}",
        output.display(),
        checkpoint.display()
    );
    Ok(())
}

/// The run's checkpoint: --checkpoint, or OUTPUT.ckpt.
fn checkpoint_path(a: &CompressArgs) -> PathBuf {
    a.checkpoint
        .clone()
        .unwrap_or_else(|| default_checkpoint(&a.output))
}

/// The default checkpoint path: OUTPUT.ckpt.
fn default_checkpoint(output: &Path) -> PathBuf {
    let mut name = output.as_os_str().to_owned();
    name.push(".ckpt");
    PathBuf::from(name)
}

/// The run's checkpointer, its identity completed with what the command
/// line adds (input layout, the input file's modification time), and
/// SIGINT/SIGTERM turned into a stop at the end of the current block (a
/// second signal exits at once).
fn checkpointer(
    a: &CompressArgs,
    data: &dyn RowSource,
    opts: &CompressOptions,
    capture: Option<&Converted>,
) -> Result<Checkpointer> {
    checkpointer_for(a, pipeline::identity(data, opts), capture)
}

/// The checkpointer of a compression whose result `identity` describes
/// (the input's mtime and the layout options are added here); SIGINT and
/// SIGTERM stop it at the next unit.
fn checkpointer_for(
    a: &CompressArgs,
    mut identity: serde_json::Value,
    capture: Option<&Converted>,
) -> Result<Checkpointer> {
    let stop = Arc::new(AtomicBool::new(false));
    for (signal, status) in [(SIGINT, 130), (SIGTERM, 143)] {
        let registered =
            signal_hook::flag::register_conditional_shutdown(signal, status, stop.clone())
                .and_then(|_| signal_hook::flag::register(signal, stop.clone()));
        if let Err(e) = registered {
            eprintln!("warning: cannot handle signal {signal}: {e}");
        }
    }
    if a.no_checkpoint {
        return Ok(Checkpointer::disabled(stop));
    }
    let every = a.checkpoint_every;
    let path = checkpoint_path(a);
    // the checkpoint must not overwrite the input or the output
    let same = |other: &Path| {
        path == other
            || matches!(
                (std::fs::canonicalize(&path), std::fs::canonicalize(other)),
                (Ok(p), Ok(o)) if p == o
            )
    };
    if same(&a.input) || same(&a.output) {
        return Err(Error::Option {
            option: "--checkpoint",
            reason: format!(
                "{} is the input or the output; choose another path",
                path.display()
            ),
        });
    }
    sssfactor::output::check_destination(&path, true)?;
    // a capture folder changes when its manifest does
    let stamped = match capture {
        Some(_) => a.input.join("capture.json"),
        None => a.input.clone(),
    };
    let modified = std::fs::metadata(&stamped)
        .and_then(|m| m.modified())
        .map_err(|e| Error::io(&stamped, e))?;
    let mtime_ns = modified
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    identity["input"]["mtime_ns"] = json!(mtime_ns);
    identity["--layout"] = json!(format!("{:?}", a.input_layout.layout).to_lowercase());
    identity["--kernel"] = json!(a.input_layout.kernel);
    identity["--nonfinite"] = json!(format!("{:?}", a.input_layout.nonfinite).to_lowercase());
    if let Some(c) = capture {
        identity["capture"] = json!(c.fingerprint);
        identity["--on-bad-image"] = json!(format!("{:?}", a.capture.on_bad_image).to_lowercase());
    }
    Ok(Checkpointer::new(path, identity, every, stop))
}

/// compress's -T and -P when not given.
pub(crate) const DEFAULT_TERMS: usize = 15;
const DEFAULT_DEGREE: usize = 4;

/// The library's options for the command line's -T, -P, budget and solver.
fn compress_options(
    terms: usize,
    degree: usize,
    mem_budget: u64,
    s: &SolverArgs,
) -> Result<CompressOptions> {
    Ok(CompressOptions {
        terms,
        degree,
        mem_budget,
        shift: s.shift,
        solver: s.solver,
        rank1: Rank1Options {
            tolerance: s.tolerance,
            max_iterations: s.max_iterations,
            seed: s.seed,
        },
        subspace: SubspaceOptions {
            oversampling: s.oversampling,
            seed: s.seed,
            ..Default::default()
        },
    })
}

/// Writes a compressed model, then removes what only the run needed: its
/// checkpoint and the working dataset of a converted capture folder (unless
/// kept). Returns the file's size.
fn write_output(
    a: &CompressArgs,
    model: &impl Representation,
    ckpt: &Checkpointer,
    capture: Option<&Converted>,
    bar: &crate::cli::bars::Bar,
) -> Result<u64> {
    bar.set_message("writing");
    model.save(&a.output, a.force)?;
    ckpt.remove()?;
    if let Some(c) = capture.filter(|c| !c.keep) {
        // unlinking a mapped file is safe: the mapping keeps its pages
        std::fs::remove_file(&c.dataset).map_err(|e| Error::io(&c.dataset, e))?;
    }
    bar.finish_and_clear();
    file_len(&a.output)
}

/// The summary's accuracy line of a written model.
fn print_fit_line(h: &sssfactor::model::Header, original: u64, factored: u64) {
    println!(
        "  RMSE {:.4e}  PSNR {:.2} dB  relative RMSE {:.4e}  compression ratio {:.1}",
        h.fit.rmse,
        h.fit.psnr,
        h.fit.relative_rmse,
        original as f64 / factored as f64
    );
}

/// The dataset a compression reads: a capture folder's working dataset, or
/// the input itself.
fn compress_input(a: &CompressArgs, capture: Option<&Converted>) -> Result<ZeroNonFinite<'static>> {
    match capture {
        Some(c) => Ok(ZeroNonFinite::new(
            Box::new(NpyDataset::open(&c.dataset)?),
            a.input_layout.nonfinite == NonFinite::Zero,
        )),
        None => open_input(&a.input, &a.input_layout),
    }
}

/// Where a checkpointed run starts: its checkpoint loaded (`--resume`) or
/// discarded (`--force`), or the beginning; the temporary files of writes
/// a killed run left are removed (this run owns their names).
fn start_point(
    a: &CompressArgs,
    ckpt: &Checkpointer,
) -> Result<Option<sssfactor::checkpoint::Resume>> {
    let resume = match ckpt.path() {
        Some(path) if path.exists() => {
            if a.resume {
                Some(ckpt.load()?)
            } else if a.force {
                ckpt.remove()?;
                None
            } else {
                return Err(Error::CheckpointExists { path: path.into() });
            }
        }
        Some(path) if a.resume => {
            eprintln!(
                "note: no checkpoint at {}: starting from the beginning",
                path.display()
            );
            None
        }
        _ => None,
    };
    sssfactor::output::remove_stale_temps(&a.output)?;
    if let Some(path) = ckpt.path() {
        sssfactor::output::remove_stale_temps(path)?;
    }
    Ok(resume)
}

/// A run's result; an interruption is first reported on stdout with `--json`.
fn reported<T>(result: Result<T>, bar: &crate::cli::bars::Bar, json: bool) -> Result<T> {
    if let Err(Error::Interrupted { checkpoint }) = &result {
        bar.finish_and_clear();
        if json {
            print_json(&json!({"interrupted": true, "checkpoint": checkpoint}));
        }
    }
    result
}

fn compress(a: &CompressArgs, quiet: bool) -> Result<()> {
    if a.target.is_set() {
        if a.method != Method::Tucker {
            return Err(Error::Option {
                option: "--method",
                reason: "--target-* choose T and P of the tucker method only".into(),
            });
        }
        return sweep::compress_to_target(a, quiet);
    }
    if a.method != Method::Tucker {
        return baseline::compress_baseline(a, quiet);
    }
    let opts = compress_options(
        a.terms.unwrap_or(DEFAULT_TERMS),
        a.degree.unwrap_or(DEFAULT_DEGREE),
        a.budget.mem_budget,
        &a.solver,
    )?;
    let early = checkpoint_path(a);
    if a.resume && !a.force && a.output.exists() && early.exists() {
        return finish_completed(a, &opts, &early);
    }
    sssfactor::output::check_destination(&a.output, a.force)?;
    // before any work (a capture's conversion can be long): an earlier run's
    // checkpoint is resumed or discarded, never silently overwritten
    if !a.no_checkpoint && !a.resume && !a.force && early.exists() {
        return Err(Error::CheckpointExists { path: early });
    }
    let capture = if a.input.is_dir() {
        Some(convert_for_compress(a, quiet)?)
    } else {
        None
    };
    let data = compress_input(a, capture.as_ref())?;
    let ckpt = checkpointer(a, &data, &opts, capture.as_ref())?;
    let resume = start_point(a, &ckpt)?;
    let bar = rows_bar(quiet || a.json);
    let result = pipeline::compress_resumable(&data, &opts, &bar, &ckpt, resume);
    let (model, stats) = reported(result, &bar, a.json)?;
    let factored = write_output(a, &model, &ckpt, capture.as_ref(), &bar)?;
    let h = &model.header;
    let original = data.shape().f32_bytes();
    let gbps = stats.bytes_read as f64 / stats.seconds.max(1e-9) / 1e9;
    let summary = json!({
        "input": a.input, "output": a.output, "shape": h.shape, "T": h.terms, "P": h.degree,
        "method": h.method, "solver": h.solver.name, "passes": stats.passes, "seconds": stats.seconds,
        "solver_seconds": stats.solver_seconds, "fit_seconds": stats.fit_seconds,
        "bytes_read": stats.bytes_read, "throughput_gb_s": gbps,
        "rmse": h.fit.rmse, "psnr": h.fit.psnr, "relative_rmse": h.fit.relative_rmse,
        "max_abs_err": h.fit.max_abs_err, "compression_ratio": original as f64 / factored as f64,
        "original_bytes": original, "factored_bytes": factored,
        "effective_terms": h.solver.effective_terms,
        "all_terms_converged": h.solver.terms.iter().all(|t| t.converged),
        "terms": h.solver.terms, "mem_budget": opts.mem_budget, "resident_bytes": stats.resident_bytes,
        "block_rows": stats.block_rows, "block_buffer_bytes": stats.block_buffer_bytes,
        "zero_rows": h.fit.zero_rows,
        "nonfinite_replaced": data.replaced_per_pass(),
        "resumed": stats.resumed_from.is_some(), "resumed_from": stats.resumed_from,
        "checkpoint": ckpt.path(), "checkpoints_written": stats.checkpoints_written,
        "checkpoint_seconds": stats.checkpoint_seconds,
    });
    let mut summary = summary;
    if let Some(c) = &capture {
        summary["capture"] = json!({
            "images": c.images, "bad_images": c.bad_images, "convert_seconds": c.seconds,
            "dataset": c.dataset, "dataset_kept": c.keep, "reused_dataset": c.reused,
        });
        summary["bad_images"] = json!(c.bad_images);
    }
    if a.json {
        print_json(&summary);
    } else {
        println!("wrote {} ({})", a.output.display(), human(factored));
        println!(
            "  {:.2} s, {} passes over the data ({} read, {:.2} GB/s), solver {}{}",
            stats.seconds,
            stats.passes,
            human(stats.bytes_read),
            gbps,
            h.solver.name,
            if opts.solver == sssfactor::solve::Solver::Auto {
                " (auto)"
            } else {
                ""
            }
        );
        print_fit_line(h, original, factored);
        let unconverged: Vec<usize> = h
            .solver
            .terms
            .iter()
            .enumerate()
            .filter(|(_, t)| !t.converged)
            .map(|(j, _)| j + 1)
            .collect();
        if !unconverged.is_empty() {
            println!(
                "  note: terms {unconverged:?} stopped at --max-iterations {} before --tolerance {:e}",
                h.solver.max_iterations, h.solver.tolerance
            );
        }
        if h.solver.effective_terms < h.terms {
            println!(
                "  note: the data's aligned mean has rank {} < T = {}; the remaining terms are zero",
                h.solver.effective_terms, h.terms
            );
        }
        if data.replaced_per_pass() > 0 {
            println!(
                "  note: {} NaN or infinite input values were read as 0 (--nonfinite zero)",
                data.replaced_per_pass()
            );
        }
    }
    Ok(())
}

fn decode(a: &DecodeArgs, quiet: bool) -> Result<()> {
    let start = Instant::now();
    let model = AnyModel::open(&a.model)?;
    let bar = rows_bar(quiet || a.json);
    let bytes = pipeline::decode(&model, &a.output, a.force, a.budget.mem_budget, &bar)?;
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    if a.json {
        print_json(
            &json!({"output": a.output, "shape": model.header().shape, "bytes": bytes, "seconds": secs}),
        );
    } else {
        println!(
            "wrote {} ({}, shape {}) in {secs:.2} s",
            a.output.display(),
            human(bytes),
            model.shape()
        );
    }
    Ok(())
}

fn eval(a: &EvalArgs, quiet: bool) -> Result<()> {
    let model = AnyModel::open(&a.model)?;
    let data = open_input(&a.against, &a.input_layout)?;
    let bar = rows_bar(quiet || a.json);
    let report = pipeline::evaluate(
        &model,
        &data,
        file_len(&a.model)?,
        a.budget.mem_budget,
        &bar,
    )?;
    bar.finish_and_clear();
    if a.json {
        print_json(&serde_json::to_value(&report).expect("reports serialize"));
    } else {
        println!("{} against {}", a.model.display(), a.against.display());
        println!("  RMSE           {:.6e}", report.rmse);
        println!(
            "  PSNR           {:.2} dB (peak {:.4e})",
            report.psnr, report.data_max
        );
        println!("  relative RMSE  {:.6e}", report.relative_rmse);
        println!("  max abs error  {:.6e}", report.max_abs_err);
        println!(
            "  compression    {:.1}x ({} -> {})",
            report.compression_ratio,
            human(report.original_bytes),
            human(report.factored_bytes)
        );
    }
    Ok(())
}

/// `inspect` of a checkpoint: which run it belongs to and how far it got.
fn inspect_checkpoint(a: &InspectArgs, header: &serde_json::Value) {
    let view = json!({
        "format": header["format"], "version": header["version"], "stage": header["stage"],
        "sequence": header["sequence"], "passes": header["passes"],
        "bytes_read": header["bytes_read"], "next_row": header["meta"]["next_row"],
        "identity": header["identity"],
    });
    if a.json {
        print_json(&view);
    } else {
        println!(
            "{}: checkpoint of an interrupted compression",
            a.model.display()
        );
        println!(
            "  stage {}, row {} of the pass in progress, {} passes done, checkpoint {}",
            header["stage"], header["meta"]["next_row"], header["passes"], header["sequence"]
        );
        println!("  run: {}", header["identity"]);
    }
}

fn inspect(a: &InspectArgs) -> Result<()> {
    let model = match AnyModel::open(&a.model) {
        Ok(model) => model,
        Err(e) => {
            // a checkpoint is a container too: say what it is rather than fail
            if let Ok(header) = sssfactor::checkpoint::read_header(&a.model) {
                inspect_checkpoint(a, &header);
                return Ok(());
            }
            return Err(e);
        }
    };
    let h = model.header();
    let file_bytes = file_len(&a.model)?;
    if a.json {
        print_json(&json!({
            "format": h.format, "format_version": format!("{}.{}", sssfactor::model::file::MAJOR, sssfactor::model::file::MINOR),
            "method": h.method, "T": h.terms, "P": h.degree, "shape": h.shape, "shift": h.shift, "basis": h.basis,
            "solver": h.solver.name, "passes": h.passes, "solver_report": h.solver,
            "fit": h.fit, "input": h.input, "created_by": h.created_by,
            "file_bytes": file_bytes, "sections": model.section_sizes(), "nmf": h.nmf,
        }));
    } else {
        println!(
            "{}: {} bytes, {}",
            a.model.display(),
            file_bytes,
            h.created_by
        );
        if h.nmf.is_some() {
            println!(
                "  method {}  K {} per channel  shape {}",
                h.method,
                h.terms,
                model.shape()
            );
        } else {
            println!(
                "  method {}  T {}  P {}  shape {}  shift {:?}",
                h.method,
                h.terms,
                h.degree,
                model.shape(),
                h.shift
            );
        }
        println!(
            "  solver {} (tolerance {:e}, max {} iterations), {} passes, {} effective terms",
            h.solver.name,
            h.solver.tolerance,
            h.solver.max_iterations,
            h.passes,
            h.solver.effective_terms
        );
        println!(
            "  fit: RMSE {:.4e}  PSNR {:.2} dB  relative {:.4e}",
            h.fit.rmse, h.fit.psnr, h.fit.relative_rmse
        );
        println!("  {:<10} {:>12} {:>12}", "section", "stored", "raw");
        if let Some(n) = &h.nmf {
            println!(
                "  HALS: {} iterations ({}), loss weight profile^{}",
                n.iterations,
                if n.converged {
                    "converged"
                } else {
                    "stopped at --nmf-iterations"
                },
                n.weight_exponent
            );
        }
        for s in model.section_sizes() {
            println!(
                "  {:<10} {:>12} {:>12}",
                s.name, s.stored_bytes, s.raw_bytes
            );
        }
    }
    Ok(())
}

fn demo(a: &DemoArgs, quiet: bool) -> Result<()> {
    std::fs::create_dir_all(&a.output).map_err(|e| Error::io(&a.output, e))?;
    let data_path = a.output.join("demo.npy");
    let (scene, name) = sssfactor::simulate::load("chessboard4")?;
    let sim = sssfactor::simulate::Simulation::new(&scene, &name)?;
    let bar = rows_bar(quiet);
    bar.set_message("simulating demo.npy");
    write_npy(&data_path, &sim, true, budget::DEFAULT_BUDGET, 0, &bar)?;
    bar.finish_and_clear();
    let data = NpyDataset::open(&data_path)?;
    println!(
        "demo dataset: {} ({}), the chessboard4 preset (marble and skin, Jensen et al. 2001), shape {}",
        data_path.display(),
        human(data.shape().f32_bytes()),
        data.shape()
    );
    println!(
        "{:>3} {:>3} {:>11} {:>9} {:>11} {:>9} {:>7} {:>8}",
        "T", "P", "file bytes", "ratio", "RMSE", "PSNR dB", "passes", "seconds"
    );
    for (t, p) in [(1, 1), (4, 2), (8, 4), (15, 4)] {
        let opts = CompressOptions {
            terms: t,
            degree: p,
            ..Default::default()
        };
        let out = a.output.join(format!("demo-T{t}-P{p}.sssf"));
        let (model, stats) = pipeline::compress(&data, &opts, &bar)?;
        model.save(&out, true)?;
        let report = pipeline::evaluate(
            &Model::open(&out)?,
            &data,
            file_len(&out)?,
            budget::DEFAULT_BUDGET,
            &bar,
        )?;
        bar.finish_and_clear();
        println!(
            "{t:>3} {p:>3} {:>11} {:>9.1} {:>11.4e} {:>9.2} {:>7} {:>8.2}",
            report.factored_bytes,
            report.compression_ratio,
            report.rmse,
            report.psnr,
            stats.passes,
            stats.seconds
        );
    }
    // the reference and the T = 15, P = 4 file under the example's spot
    let scene = sssfactor::render::RenderScene::parse(
        &a.output.join("spot.toml"),
        sssfactor::render::scene::EXAMPLE,
    )?;
    std::fs::write(
        a.output.join("spot.toml"),
        sssfactor::render::scene::EXAMPLE,
    )
    .map_err(|e| Error::io(a.output.join("spot.toml"), e))?;
    let reference = sssfactor::render::render(&sssfactor::render::Material::Data(data), &scene)?;
    let model = AnyModel::open(&a.output.join("demo-T15-P4.sssf"))?;
    let test = sssfactor::render::render(&sssfactor::render::Material::Model(model), &scene)?;
    use sssfactor::render::image::{FloatImage, compare, diff_path, write_diff};
    let image =
        |r: sssfactor::render::Rendered| FloatImage::new(r.width, r.height, r.channels, r.pixels);
    let (ref_img, test_img) = (image(reference), image(test));
    let white = ref_img.peak();
    for (img, stem) in [(&ref_img, "render-reference"), (&test_img, "render-T15-P4")] {
        img.write_exr(&a.output.join(format!("{stem}.exr")), true)?;
        img.write_png(&a.output.join(format!("{stem}.png")), 0.0, white, true)?;
    }
    let diff = diff_path(&a.output.join("render-diff.png"), 20.0);
    write_diff(&ref_img, &test_img, 20.0, &diff, true)?;
    let cmp = compare(&ref_img, &test_img).map_err(|reason| Error::Plot(reason))?;
    println!(
        "rendered under a spot light (spot.toml): render-reference.png, render-T15-P4.png, {}: \
         RMSE {:.3e}, PSNR {:.2} dB",
        diff.file_name().unwrap_or_default().to_string_lossy(),
        cmp.rmse,
        cmp.psnr
    );
    println!(
        "files are in {}; try: sssfactor inspect {}",
        a.output.display(),
        a.output.join("demo-T15-P4.sssf").display()
    );
    Ok(())
}

fn generate(a: &GenerateArgs, quiet: bool) -> Result<()> {
    let synth = Synthetic::new(a.grid, a.kernel, a.channels, a.layout);
    synth.shape().validate().map_err(|reason| Error::Option {
        option: "--grid/--kernel/--channels",
        reason,
    })?;
    let bar = rows_bar(quiet);
    bar.set_message("generating");
    let start = Instant::now();
    let bytes = write_npy(&a.output, &synth, a.force, a.budget.mem_budget, 0, &bar)?;
    bar.finish_and_clear();
    println!(
        "wrote {} ({}, shape {}) in {:.1} s",
        a.output.display(),
        human(bytes),
        synth.shape(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
