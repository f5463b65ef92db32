//! Progress bars on stderr: one per command, reused by every pass. Hidden
//! when stderr is not a terminal (indicatif's own check) or when asked.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A bar counting rows, with the stage in its message.
pub fn rows_bar(quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr_with_hz(10));
    bar.set_style(
        ProgressStyle::with_template("{msg:<28} [{bar:30}] {pos}/{len} rows ({per_sec}, {eta})")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar
}
