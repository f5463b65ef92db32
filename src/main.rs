//! The `sssfactor` binary: parse, configure threads, run, exit code.

use clap::Parser;

/// mimalloc rather than the system allocator: passes allocate per-chunk
/// buffers of a few hundred KiB, which glibc serves by mmap and page faults
/// or from its heap depending on its history (its dynamic mmap threshold),
/// making runs 10-20% slower and their speed depend on earlier allocations
/// (docs/benchmarks.md, "Allocator").
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

mod cli;

use cli::args::{Cli, EXIT_INTERRUPTED};

fn main() {
    let cli = Cli::parse();
    let result = sssfactor::threads::configure(cli.threads).and_then(|()| cli::commands::run(&cli));
    match result {
        Ok(()) => {}
        Err(
            e @ sssfactor::Error::Interrupted {
                checkpoint: Some(_),
            },
        ) => {
            eprintln!("{e}");
            eprintln!("resume with:\n  {}", resume_command());
            std::process::exit(EXIT_INTERRUPTED);
        }
        Err(e @ sssfactor::Error::Interrupted { checkpoint: None }) => {
            eprintln!("{e}");
            std::process::exit(EXIT_INTERRUPTED);
        }
        // the reader of stdout went away (`| head`): nothing left to tell
        // (a closed pipe as an output file is an error like any other)
        Err(sssfactor::Error::Io { path, source })
            if path == std::path::Path::new(cli::commands::STDOUT)
                && source.kind() == std::io::ErrorKind::BrokenPipe =>
        {
            std::process::exit(0);
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}

/// This command line with `--resume`, quoted for a POSIX shell.
fn resume_command() -> String {
    let mut args: Vec<String> = std::env::args().collect();
    if !args.iter().any(|a| a == "--resume") {
        args.push("--resume".into());
    }
    args.iter()
        .map(|a| {
            let plain = !a.is_empty()
                && a.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c));
            if plain {
                a.clone()
            } else {
                format!("'{}'", a.replace('\'', r"'\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}
