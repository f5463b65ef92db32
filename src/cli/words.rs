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
        Setting::TargetRenderPsnr => "--target-render-psnr",
        Setting::MaxBytes => "--max-bytes",
        Setting::MaxAbsError => "--max-abs-error",
        Setting::Caller(name) => name,
    }
}

/// `text` safe for a terminal: control characters (an escape sequence in a
/// file or channel name from a capture manifest would clear the screen or
/// retitle the window of whoever reads the message) shown as `\u{1b}`;
/// line breaks and tabs kept.
pub fn printable(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        if c.is_control() && c != '\n' && c != '\t' {
            out.extend(c.escape_unicode());
        } else {
            out.push(c);
        }
    }
    out
}

/// `e` as this program says it (printable: [`printable`]).
pub fn describe(e: &Error) -> String {
    printable(&worded(e))
}

fn worded(e: &Error) -> String {
    match e {
        Error::Option { option, reason } => format!("invalid {}: {reason}", flag(*option)),
        Error::Missing { option, reason } => format!("{} is needed: {reason}", flag(*option)),
        Error::Budget {
            budget,
            needed,
            what,
        } => format!(
            "--mem-budget {} is too small: this stage needs at least {needed} bytes, {} \
             ({what}): run with --mem-budget {} or more",
            sssfactor::budget::human(*budget),
            sssfactor::budget::human(*needed),
            enough(*needed)
        ),
        // only the aligner, which every command with --nonfinite runs,
        // meets a non-finite value
        e @ Error::BadValue { what, .. }
            if what.starts_with("NaN") || what.starts_with("infinite") =>
        {
            format!("{e} (--nonfinite zero reads NaN and infinite values as 0, and counts them)")
        }
        e => e.to_string(),
    }
}

/// A `--mem-budget` value of at least `bytes`, as a user would type it:
/// whole MiB (`349M`), or whole GiB from 16 GiB.
fn enough(bytes: u64) -> String {
    const MIB: u64 = 1 << 20;
    const GIB: u64 = 1 << 30;
    if bytes >= 16 * GIB {
        format!("{}G", bytes.div_ceil(GIB))
    } else {
        format!("{}M", bytes.div_ceil(MIB).max(1))
    }
}

#[cfg(test)]
mod tests {
    use super::{enough, printable};

    #[test]
    fn the_budget_suggested_is_enough_and_typed_as_a_user_would() {
        assert_eq!(enough(15_716_364), "15M");
        assert_eq!(enough(15 << 20), "15M");
        assert_eq!(enough((15 << 20) + 1), "16M");
        assert_eq!(enough(1), "1M");
        assert_eq!(enough(20 << 30), "20G");
    }

    #[test]
    fn control_characters_are_shown_not_sent() {
        let name = "img\u{1b}[2J\u{1b}]0;PWNED\u{7}.exr";
        let shown = printable(name);
        assert!(!shown.chars().any(|c| c.is_control()), "{shown}");
        assert!(shown.contains("\\u{1b}[2J"), "{shown}");
        assert_eq!(printable("a\tb\nc é"), "a\tb\nc é");
    }
}
