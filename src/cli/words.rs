//! How the binary words the library's errors: a setting an error is about
//! named as the flag that sets it, and the memory budget as `--mem-budget`.
//! (The library names no flag; every message the user sees passes here.)

use sssfactor::{Error, Setting};

/// The flag that sets `setting` on this command line.
pub fn flag(setting: Setting) -> &'static str {
    match setting {
        Setting::Terms | Setting::Rank => "-T",
        Setting::Degree => "-P",
        Setting::Tolerance => "--tolerance",
        Setting::MaxIterations => "--max-iterations",
        Setting::Oversampling => "--oversampling",
        Setting::Quantize => "--quantize",
        Setting::NmfTolerance => "--nmf-tolerance",
        Setting::NmfIterations => "--nmf-iterations",
        Setting::Threads => "--threads",
        Setting::Kernel => "--kernel",
        Setting::Resume => "--resume",
        Setting::TargetRmse => "--target-rmse",
        Setting::TargetPsnr => "--target-psnr",
        Setting::MaxBytes => "--max-bytes",
        Setting::Caller(name) => name,
    }
}

/// `e` as this program says it.
pub fn describe(e: &Error) -> String {
    match e {
        Error::Option { option, reason } => format!("invalid {}: {reason}", flag(*option)),
        Error::Budget {
            budget,
            needed,
            what,
        } => format!(
            "--mem-budget {budget} bytes is too small: this stage needs at least {needed} bytes \
             ({what})"
        ),
        e => e.to_string(),
    }
}
