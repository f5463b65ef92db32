//! Progress bars on stderr: one per command, reused by every pass. Hidden
//! when stderr is not a terminal (indicatif's own check) or when asked.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use sssfactor::progress::Progress;

/// An indicatif bar as the library's [`Progress`]: a stage is the bar's
/// message, items are its position. Derefs to the bar for the command's own
/// messages and for clearing it.
pub struct Bar(ProgressBar);

impl Progress for Bar {
    fn stage(&self, name: &str) {
        self.0.set_message(name.to_string());
    }
    fn start(&self, total: u64, done: u64) {
        self.0.set_length(total);
        self.0.set_position(done);
    }
    fn advance(&self, n: u64) {
        self.0.inc(n);
    }
}

impl std::ops::Deref for Bar {
    type Target = ProgressBar;
    fn deref(&self) -> &ProgressBar {
        &self.0
    }
}

/// A bar counting rows, with the stage in its message.
pub fn rows_bar(quiet: bool) -> Bar {
    counting_bar(quiet, "rows")
}

/// A bar counting `what` (rows, images), with a rate per second.
pub fn counting_bar(quiet: bool, what: &str) -> Bar {
    if quiet {
        return Bar(ProgressBar::hidden());
    }
    let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr_with_hz(10));
    let template =
        format!("{{msg:<28}} [{{bar:30}}] {{pos}}/{{len}} {what} ({{per_sec}}, {{eta}})");
    bar.set_style(
        ProgressStyle::with_template(&template)
            .expect("a valid template")
            .progress_chars("=> "),
    );
    Bar(bar)
}
