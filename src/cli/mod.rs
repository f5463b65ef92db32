//! The `sssfactor` command line, owned by the binary: the library knows
//! nothing of clap, indicatif or exit codes.
//!
//! - [`args`]: what the command line accepts (clap derive), with its long
//!   help in `help.rs` and its value parsers and enum mirrors in
//!   `values.rs`;
//! - [`bars`]: progress bars on stderr, the library's `Progress` drawn with
//!   indicatif;
//! - [`commands`]: what each subcommand does with the library, and the
//!   summary it prints (human text, or JSON with `--json`);
//! - [`words`]: the library's errors as this program says them (settings
//!   as flags).

pub mod args;
pub mod bars;
pub mod commands;
mod help;
mod values;
pub mod words;
