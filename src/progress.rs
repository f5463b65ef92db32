//! Progress bars on stderr: one per command, reused by every pass. Hidden
//! when stderr is not a terminal (indicatif's own check) or when asked.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A bar counting rows, with the stage in its message.
pub fn rows_bar(quiet: bool) -> ProgressBar {
    counting_bar(quiet, "rows")
}

/// A bar counting `what` (rows, images), with a rate per second.
pub fn counting_bar(quiet: bool, what: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr_with_hz(10));
    let template =
        format!("{{msg:<28}} [{{bar:30}}] {{pos}}/{{len}} {what} ({{per_sec}}, {{eta}})");
    bar.set_style(
        ProgressStyle::with_template(&template)
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar
}
