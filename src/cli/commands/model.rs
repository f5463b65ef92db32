//! `decode`, `eval` and `inspect`: what a `.sssf` file holds and how close
//! it is to its data.

use std::time::Instant;

use serde_json::json;

use super::{file_len, open_input, print_json};
use crate::cli::args::{DecodeArgs, EvalArgs, InspectArgs};
use crate::cli::bars::rows_bar;
use sssfactor::budget::human;
use sssfactor::error::Result;
use sssfactor::model::{AnyModel, Representation};
use sssfactor::pipeline;

pub(super) fn decode(a: &DecodeArgs, quiet: bool) -> Result<()> {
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

pub(super) fn eval(a: &EvalArgs, quiet: bool) -> Result<()> {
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

pub(super) fn inspect(a: &InspectArgs) -> Result<()> {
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
            "format": h.format, "format_version": format!("{}.{}", sssfactor::container::MAJOR, sssfactor::container::MINOR),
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
