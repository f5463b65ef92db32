//! The `sssfactor` binary: parse, configure threads, run, exit code.

use clap::{CommandFactory, FromArgMatches};

/// mimalloc rather than the system allocator: passes allocate per-chunk
/// buffers of a few hundred KiB, which glibc serves by mmap and page faults
/// or from its heap depending on its history (its dynamic mmap threshold),
/// making runs 10-20% slower and their speed depend on earlier allocations
/// (docs/benchmarks.md, "Allocator").
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Below this `--mem-budget`, freed memory goes back to the system at once
/// (mimalloc keeps it some milliseconds by default, and commits arenas
/// eagerly): the tens of MiB it would hold are then a large part of the
/// budget. At once costs about 10% in time (docs/architecture.md), so
/// larger budgets, where those MiB do not matter, keep the defaults.
const PROMPT_PURGE_BELOW: u64 = 512 << 20;

/// mimalloc's option numbers (mimalloc.h, `mi_option_e`, the same in its
/// v2 and v3): not exported as constants by libmimalloc-sys.
const MI_OPTION_ARENA_EAGER_COMMIT: libmimalloc_sys::mi_option_t = 4;
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// The environment mimalloc reads when it starts, for the same options.
const PROMPT_PURGE_ENV: [(&str, &str); 2] = [
    ("MIMALLOC_PURGE_DELAY", "0"),
    ("MIMALLOC_ARENA_EAGER_COMMIT", "0"),
];

/// Makes the allocator return freed memory at once when the budget is
/// small. mimalloc commits its first arena as it starts, before `main`,
/// so the options take full effect only from the environment: the
/// process replaces itself (same pid, arguments and descriptors) with
/// them set, once. If that fails the options are set here, which holds
/// the budget less tightly (measured in docs/architecture.md).
fn hold_small_budgets(budget: Option<u64>) {
    if budget.is_none_or(|b| b >= PROMPT_PURGE_BELOW) {
        return;
    }
    if std::env::var_os(PROMPT_PURGE_ENV[0].0).is_none()
        && let Ok(exe) = std::env::current_exe()
    {
        use std::os::unix::process::CommandExt;
        let mut again = std::process::Command::new(exe);
        again.args(std::env::args_os().skip(1));
        again.arg0(std::env::args_os().next().unwrap_or_default());
        for (k, v) in PROMPT_PURGE_ENV {
            again.env(k, v);
        }
        // returns only if the exec failed
        let _ = again.exec();
    }
    // SAFETY: sets two integer options, before any thread is started
    // (mimalloc's option calls are not thread-safe)
    unsafe {
        libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, 0);
        libmimalloc_sys::mi_option_set(MI_OPTION_ARENA_EAGER_COMMIT, 0);
    }
}

mod cli;

use cli::args::{Cli, EXIT_INTERRUPTED};

fn main() {
    // `--version` also names the kernels this CPU runs (the same bits
    // whichever, but not the same speed)
    let long_version = format!(
        "{} (kernels: {})",
        env!("CARGO_PKG_VERSION"),
        sssfactor::kernels::dispatched()
    );
    let long_version: &'static str = Box::leak(long_version.into_boxed_str());
    let matches = Cli::command().long_version(long_version).get_matches();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    hold_small_budgets(cli.command.mem_budget());
    // a compression resumes (with --resume), a target run too
    let resumable = matches!(
        &cli.command,
        cli::args::Command::Compress(_) | cli::args::Command::Sweep(_)
    );
    clean_up_on_signals(resumable);
    let result = sssfactor::threads::configure(cli.threads).and_then(|()| cli::commands::run(&cli));
    match result {
        Ok(()) => {}
        Err(
            e @ sssfactor::Error::Interrupted {
                checkpoint: Some(_),
            },
        ) => {
            eprintln!("{}", cli::words::describe(&e));
            eprintln!("resume with:\n  {}", resume_command());
            std::process::exit(EXIT_INTERRUPTED);
        }
        Err(e @ sssfactor::Error::Interrupted { checkpoint: None }) => {
            eprintln!("{}", cli::words::describe(&e));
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
            eprintln!("error: {}", cli::words::describe(&e));
            std::process::exit(1);
        }
    }
}

/// SIGINT and SIGTERM end the command without leaving a temporary file or
/// folder behind (every write in flight removed: `output::remove_in_flight`),
/// unless a checkpointed run holds them (it stops at the end of its unit of
/// work and saves its checkpoint). A compression stopped before its first
/// checkpoint (converting a capture folder) exits 75 like any interrupted
/// one, naming the command to run again; other commands 130 and 143.
fn clean_up_on_signals(resumable: bool) {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM]) else {
        eprintln!("warning: cannot handle SIGINT and SIGTERM");
        return;
    };
    std::thread::spawn(move || {
        for signal in signals.forever() {
            if cli::commands::signals_held() {
                continue;
            }
            sssfactor::output::remove_in_flight();
            if resumable {
                eprintln!(
                    "interrupted before the first checkpoint: nothing was saved, and no file \
                     is left half-written; run it again with:\n  {}",
                    resume_command()
                );
                std::process::exit(EXIT_INTERRUPTED);
            }
            std::process::exit(128 + signal);
        }
    });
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
