//! What each subcommand does: validated options in, library calls, a summary
//! out (human text, or JSON with `--json`). `main.rs` only parses, runs and
//! maps errors to exit codes; this file only dispatches.
//!
//! One file a command (or a family): `compress.rs` (tucker), `baseline.rs`
//! (peers, nmf), `target.rs` (compress --target-*), `compare_methods.rs`,
//! `sweep.rs`, `capture.rs` (convert, and the conversion compress does),
//! `model.rs` (decode, eval, inspect), `simulate.rs` (simulate, generate),
//! `demo.rs`, `render.rs` (render, compare, albedo), `export.rs`. Shared by
//! them: `job.rs` (a compress command line checked once into a typed job),
//! `driver.rs` (every checkpointed compression: signals, checkpoints,
//! resume, temporary files, the output), `summary.rs` (what every summary
//! shares, and the compress family's report), `report.rs` (what every HTML
//! report shares), `files.rs` (opening inputs, making output folders).

use std::path::{Path, PathBuf};

use crate::cli::args::{Cli, Command};
use sssfactor::error::Result;

mod baseline;
mod capture;
mod compare_methods;
mod compress;
mod demo;
mod driver;
mod export;
mod files;
mod job;
mod model;
mod render;
mod report;
mod simulate;
mod summary;
mod sweep;
mod target;

pub use driver::signals_held;
pub use summary::STDOUT;

/// Runs one parsed command line.
pub fn run(cli: &Cli) -> Result<()> {
    // before any output is checked: no output may replace one of these
    for path in inputs(&cli.command) {
        sssfactor::input::record(path);
        sssfactor::input::record(&path.join("capture.json"));
    }
    match &cli.command {
        Command::Compress(a) => compress::compress(a, cli.quiet),
        Command::Convert(a) => capture::convert(a, cli.quiet),
        Command::Simulate(a) => simulate::simulate(a, cli.quiet),
        Command::Decode(a) => model::decode(a, cli.quiet),
        Command::Eval(a) => model::eval(a, cli.quiet),
        Command::Inspect(a) => model::inspect(a),
        Command::Demo(a) => demo::demo(a, cli.quiet),
        Command::Generate(a) => simulate::generate(a, cli.quiet),
        Command::Sweep(a) => sweep::sweep(a, cli.quiet),
        Command::CompareMethods(a) => compare_methods::compare_methods(a, cli.quiet),
        Command::Render(a) => render::render(a),
        Command::Compare(a) => render::compare(a),
        Command::Albedo(a) => render::albedo(a),
        Command::Export(a) => export::export(a, cli.quiet),
    }
}

/// The files and folders a command line names to be read.
fn inputs(command: &Command) -> Vec<&Path> {
    let mut paths: Vec<&Path> = match command {
        Command::Compress(a) => vec![&a.input],
        Command::Convert(a) => vec![&a.input],
        Command::Simulate(a) => a.scene.iter().map(Path::new).collect(),
        Command::Decode(a) => vec![&a.model],
        Command::Eval(a) => {
            let mut v: Vec<&Path> = vec![&a.model, &a.against];
            v.extend(a.render.iter().map(PathBuf::as_path));
            v
        }
        Command::Inspect(a) => vec![&a.model],
        Command::Demo(_) | Command::Generate(_) => vec![],
        Command::Sweep(a) => vec![&a.input],
        Command::CompareMethods(a) => vec![&a.input],
        Command::Render(a) => a
            .scene
            .iter()
            .chain(&a.material)
            .map(PathBuf::as_path)
            .collect(),
        Command::Compare(a) => vec![&a.reference, &a.test],
        Command::Albedo(a) => vec![&a.material],
        Command::Export(a) => vec![&a.material],
    };
    paths.retain(|p| !p.as_os_str().is_empty());
    paths
}
