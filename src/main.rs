//! The `sssfactor` binary: parse, configure threads, run, exit code.

use clap::Parser;
use sssfactor::cli::Cli;

fn main() {
    let cli = Cli::parse();
    if let Some(n) = cli.threads {
        if n == 0 {
            eprintln!("error: --threads must be at least 1");
            std::process::exit(2);
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .expect("the global thread pool is configured once, first");
    }
    if let Err(e) = sssfactor::commands::run(&cli) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
