//! Progress on stderr: one report per command, reused by every pass. On a
//! terminal an indicatif bar; in a pipe or a log a plain line every few
//! seconds (`SSSFACTOR_PROGRESS_EVERY`, seconds, default 5), so a long run
//! is never silent there; nothing with `-q` or `--json`.
//!
//! Each shows the stage, the rows (or images) done of the pass, the rate
//! ("205 k rows/s") and the time left: for the whole run where the library
//! has said how many passes remain ([`Progress::plan`]), else for the pass.

use std::io::{IsTerminal, Write};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use sssfactor::progress::Progress;

/// The library's [`Progress`] as the command's report on stderr.
pub struct Bar {
    what: &'static str,
    draw: Option<ProgressBar>,
    /// Seconds between plain lines, where stderr is no terminal.
    every: Option<Duration>,
    state: Mutex<State>,
}

/// What the report knows of the run.
struct State {
    stage: String,
    total: u64,
    position: u64,
    pass_start: Instant,
    pass_first: u64,
    /// The last plan: passes of `rows` rows.
    plan: Option<Plan>,
    /// Rows done since the plan, and when it was made.
    run_rows: u64,
    run_start: Instant,
    last_line: Option<Instant>,
}

#[derive(Clone, Copy)]
struct Plan {
    rows: u64,
    at_most: bool,
    /// The passes planned, and how many of them have started.
    passes: u64,
    started: u64,
}

impl Plan {
    /// Passes planned that have not started.
    fn remaining(&self) -> u64 {
        self.passes.saturating_sub(self.started)
    }
}

impl Progress for Bar {
    fn stage(&self, name: &str) {
        let mut st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        st.stage = name.to_string();
        self.show(&mut st);
    }
    fn start(&self, total: u64, done: u64) {
        let mut st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        (st.total, st.position, st.pass_first) = (total, done, done);
        st.pass_start = Instant::now();
        if let Some(p) = st.plan.as_mut() {
            p.started += 1;
        }
        self.show(&mut st);
    }
    fn advance(&self, n: u64) {
        let mut st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        st.position += n;
        st.run_rows += n;
        self.show(&mut st);
    }
    fn plan(&self, passes: u64, rows: u64, at_most: bool) {
        let mut st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        st.plan = Some(Plan {
            rows,
            at_most,
            passes,
            started: 0,
        });
        st.run_rows = 0;
        st.run_start = Instant::now();
    }
}

impl Bar {
    fn new(quiet: bool, what: &'static str) -> Self {
        let now = Instant::now();
        let state = Mutex::new(State {
            stage: String::new(),
            total: 0,
            position: 0,
            pass_start: now,
            pass_first: 0,
            plan: None,
            run_rows: 0,
            run_start: now,
            // the first plain line comes one interval in: a short run is quiet
            last_line: Some(now),
        });
        let (draw, every) = if quiet {
            (None, None)
        } else if std::io::stderr().is_terminal() {
            let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr_with_hz(10));
            let template = "{msg:<28} [{bar:30}] {prefix}";
            bar.set_style(
                ProgressStyle::with_template(template)
                    .expect("a valid template")
                    .progress_chars("=> "),
            );
            (Some(bar), None)
        } else {
            (None, Some(log_interval()))
        };
        Bar {
            what,
            draw,
            every,
            state,
        }
    }

    /// Names what is being done now (a command's own step).
    pub fn set_message(&self, message: impl Into<String>) {
        self.stage(&message.into());
    }

    /// Clears the terminal bar (the command prints its summary next).
    pub fn finish_and_clear(&self) {
        if let Some(bar) = &self.draw {
            bar.finish_and_clear();
        }
    }

    /// Draws the state: the bar, or a plain line when one is due.
    fn show(&self, st: &mut State) {
        if let Some(bar) = &self.draw {
            bar.set_message(st.stage.clone());
            bar.set_length(st.total.max(1));
            bar.set_position(st.position.min(st.total));
            bar.set_prefix(self.counts(st));
            return;
        }
        let Some(every) = self.every else { return };
        let now = Instant::now();
        if st.last_line.is_some_and(|t| now.duration_since(t) < every) {
            return;
        }
        st.last_line = Some(now);
        let counts = self.counts(st);
        let line = format!(
            "sssfactor: [{}] {}{}{counts}\n",
            duration(st.run_start.elapsed().as_secs_f64()),
            st.stage,
            if counts.is_empty() { "" } else { ": " },
        );
        // a closed stderr is no reason to stop the work
        let _ = std::io::stderr().write_all(line.as_bytes());
    }

    /// "1,204/2,304 rows, pass 1 of 2, 205 k rows/s, 8 s left".
    fn counts(&self, st: &State) -> String {
        let mut parts = Vec::new();
        if st.total > 0 {
            parts.push(format!(
                "{}/{} {}",
                thousands(st.position),
                thousands(st.total),
                self.what
            ));
        }
        if let Some(p) = st.plan
            && p.started > 0
        {
            parts.push(if p.at_most {
                format!("pass {} of at most {}", p.started, p.passes)
            } else {
                format!("pass {} of {}", p.started, p.passes)
            });
        }
        // the pass's rate once it has run a while, else the run's
        let pass_seconds = st.pass_start.elapsed().as_secs_f64();
        let run_seconds = st.run_start.elapsed().as_secs_f64();
        let rate_now = if pass_seconds > 0.5 && st.position > st.pass_first {
            Some((st.position - st.pass_first) as f64 / pass_seconds)
        } else if run_seconds > 0.5 && st.run_rows > 0 {
            Some(st.run_rows as f64 / run_seconds)
        } else {
            None
        };
        if let Some(r) = rate_now
            && st.total > 0
        {
            parts.push(format!("{} {}/s", rate(r), self.what));
            let in_pass = st.total.saturating_sub(st.position);
            match st.plan {
                // the whole run at the run's rate since the plan (an
                // iterative solver's cap: at most that)
                Some(p) if st.run_rows > 0 => {
                    let run_rate = st.run_rows as f64 / run_seconds.max(1e-9);
                    let rows = in_pass + p.rows * p.remaining();
                    let left = duration(rows as f64 / run_rate);
                    parts.push(if p.at_most {
                        format!("at most {left} left")
                    } else {
                        format!("{left} left")
                    });
                }
                _ => parts.push(format!(
                    "{} left in this pass",
                    duration(in_pass as f64 / r)
                )),
            }
        }
        parts.join(", ")
    }
}

/// `SSSFACTOR_PROGRESS_EVERY` as a duration, or 5 s.
fn log_interval() -> Duration {
    std::env::var("SSSFACTOR_PROGRESS_EVERY")
        .ok()
        .and_then(|v| v.trim().parse::<f64>().ok())
        .filter(|v| v.is_finite() && *v >= 0.0)
        .map_or(Duration::from_secs(5), Duration::from_secs_f64)
}

/// A count with thousands separators: 40,000.
fn thousands(n: u64) -> String {
    let digits = n.to_string();
    let mut out = String::new();
    for (i, ch) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(ch);
    }
    out
}

/// A rate to three figures: 850, 205 k, 1.21 M.
fn rate(v: f64) -> String {
    let (scaled, unit) = if v >= 1e6 {
        (v / 1e6, " M")
    } else if v >= 1e3 {
        (v / 1e3, " k")
    } else {
        (v, "")
    };
    let digits = if scaled >= 100.0 {
        0
    } else if scaled >= 10.0 {
        1
    } else {
        2
    };
    format!("{scaled:.digits$}{unit}")
}

/// Seconds as a person reads them: 8 s, 2 min 05 s, 1 h 03 min.
fn duration(seconds: f64) -> String {
    if !seconds.is_finite() {
        return "?".into();
    }
    let s = seconds.round() as u64;
    match s {
        0..60 => format!("{s} s"),
        60..3600 => format!("{} min {:02} s", s / 60, s % 60),
        _ => format!("{} h {:02} min", s / 3600, s / 60 % 60),
    }
}

/// A report counting rows, with the stage in its message.
pub fn rows_bar(quiet: bool) -> Bar {
    Bar::new(quiet, "rows")
}

/// A report counting `what` (rows, images).
pub fn counting_bar(quiet: bool, what: &'static str) -> Bar {
    Bar::new(quiet, what)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_read_as_a_person_writes_them() {
        assert_eq!(thousands(0), "0");
        assert_eq!(thousands(999), "999");
        assert_eq!(thousands(40_000), "40,000");
        assert_eq!(thousands(1_234_567), "1,234,567");
        assert_eq!(rate(205_444.906_7), "205 k");
        assert_eq!(rate(1_210_000.0), "1.21 M");
        assert_eq!(rate(850.2), "850");
        assert_eq!(rate(12.345), "12.3");
        assert_eq!(duration(7.6), "8 s");
        assert_eq!(duration(125.0), "2 min 05 s");
        assert_eq!(duration(3780.0), "1 h 03 min");
    }
}
