//! Where a compression's time goes: wall seconds of each stage, and inside
//! the streamed passes the seconds each kind of work took summed over the
//! threads that did it (the reader's copies, the workers' alignment, and
//! the consumer's waits for the reader: a pass bound by its input waits).
//!
//! Cheap enough to be always on: one clock read per chunk of rows.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Thread-seconds of the work inside passes, added from any thread.
#[derive(Debug, Default)]
pub struct PassClock {
    read_ns: AtomicU64,
    align_ns: AtomicU64,
    stalled_ns: AtomicU64,
}

/// What a [`PassClock`] has counted, in seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct PassTimes {
    /// The reader thread copying rows out of the input.
    pub read_thread_seconds: f64,
    /// Workers aligning rows (finding each row's maximum and shift).
    pub align_thread_seconds: f64,
    /// The pass waiting for the reader (all workers idle).
    pub stalled_seconds: f64,
}

impl PassClock {
    pub fn add_read(&self, d: Duration) {
        self.read_ns
            .fetch_add(d.as_nanos() as u64, Ordering::Relaxed);
    }
    pub fn add_align(&self, d: Duration) {
        self.align_ns
            .fetch_add(d.as_nanos() as u64, Ordering::Relaxed);
    }
    pub fn add_stall(&self, d: Duration) {
        self.stalled_ns
            .fetch_add(d.as_nanos() as u64, Ordering::Relaxed);
    }

    pub fn times(&self) -> PassTimes {
        let s = |a: &AtomicU64| a.load(Ordering::Relaxed) as f64 * 1e-9;
        PassTimes {
            read_thread_seconds: s(&self.read_ns),
            align_thread_seconds: s(&self.align_ns),
            stalled_seconds: s(&self.stalled_ns),
        }
    }
}

/// Runs `f`, adding its wall time to `total`.
pub fn timed<T>(total: &mut f64, f: impl FnOnce() -> T) -> T {
    let start = Instant::now();
    let out = f();
    *total += start.elapsed().as_secs_f64();
    out
}
