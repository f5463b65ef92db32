//! A testing aid: a run that stops at a named point and waits there, so
//! that a test can kill or signal the process exactly at that point
//! instead of racing it.
//!
//! With `SSSFACTOR_PAUSE_AT=POINT` (or `POINT#N`) and
//! `SSSFACTOR_PAUSE_MARK=FILE` in its environment, the N-th time (the first
//! without `#N`) the process reaches POINT it creates FILE and waits until
//! FILE is removed, for at most [`LIMIT`], then goes on. The points:
//!
//! - `write:NAME`: an atomic write of a file named NAME, its temporary
//!   file filled and flushed, before it is synced and renamed into place
//!   (`write:out.sssf.ckpt#3` is the third checkpoint write);
//! - `written:NAME`: just after that rename;
//! - `krylov:product`: before each of the krylov solver's products over
//!   the aligned means in memory, and before the check for a stop request
//!   that precedes it (`#2` is the second product);
//! - `sweep:chunk`: after each chunk of a sweep's pass, before the check
//!   for a stop request that follows it.
//!
//! Without the variables, as always outside tests, reaching a point costs a
//! look at a value read once.

use std::path::PathBuf;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The longest a run waits at a point: a test that died leaves its run to
/// finish, not hang.
pub const LIMIT: Duration = Duration::from_secs(120);

struct Plan {
    point: String,
    nth: u64,
    mark: PathBuf,
}

fn plan() -> Option<&'static Plan> {
    static PLAN: OnceLock<Option<Plan>> = OnceLock::new();
    PLAN.get_or_init(|| {
        let at = std::env::var("SSSFACTOR_PAUSE_AT").ok()?;
        let mark = PathBuf::from(std::env::var_os("SSSFACTOR_PAUSE_MARK")?);
        let (point, nth) = match at.rsplit_once('#') {
            Some((point, n)) => (point.to_string(), n.parse().ok().filter(|&n| n > 0)?),
            None => (at, 1),
        };
        Some(Plan { point, nth, mark })
    })
    .as_ref()
}

/// Reaches the point `kind:name` (see the module docs).
pub fn at(kind: &str, name: &str) {
    let Some(plan) = plan() else { return };
    let matches = plan
        .point
        .strip_prefix(kind)
        .and_then(|rest| rest.strip_prefix(':'))
        == Some(name);
    if !matches {
        return;
    }
    static HITS: AtomicU64 = AtomicU64::new(0);
    if HITS.fetch_add(1, Ordering::SeqCst) + 1 != plan.nth {
        return;
    }
    if let Err(e) = std::fs::write(&plan.mark, std::process::id().to_string()) {
        eprintln!(
            "warning: cannot create the pause mark {}: {e}",
            plan.mark.display()
        );
        return;
    }
    let start = Instant::now();
    while plan.mark.exists() && start.elapsed() < LIMIT {
        std::thread::sleep(Duration::from_millis(1));
    }
}
