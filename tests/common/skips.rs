//! Checks that need an outside program (Chromium, Mitsuba 3, Blender,
//! qemu-user) and cannot run here. A skip must never pass unseen: where
//! the run asked for the tool (`SSSFACTOR_REQUIRE_<TOOL>=1`, which
//! .ci/run sets for every tool it installed) the skip is a failure;
//! elsewhere it says so on stderr and adds a line to
//! `target/tmp/skipped-checks.txt`, which .ci/run counts and prints after
//! the tests.

use std::io::Write;

/// Skips a check for want of `tool` (its require variable is
/// `SSSFACTOR_REQUIRE_<TOOL>`, the name upper-cased), saying `what` was
/// not checked; panics instead where the tool is required.
pub fn skipped(tool: &str, what: &str) {
    let var = format!("SSSFACTOR_REQUIRE_{}", tool.to_ascii_uppercase());
    assert!(
        std::env::var_os(&var).is_none(),
        "{var} is set but {tool} is not available: {what} cannot be checked"
    );
    let line = format!("{tool}: {what}");
    eprintln!("SKIPPED: {line}");
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("skipped-checks.txt");
    if let Ok(mut f) = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
    {
        // one write of a whole line: lines from tests running at once do
        // not interleave
        let _ = f.write_all(format!("{line}\n").as_bytes());
    }
}
