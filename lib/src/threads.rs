//! Threads are the caller's to configure, once, before any work: the
//! library never changes a global setting as a side effect of a call.
//!
//! Two pools matter. Rows are processed by rayon's global pool (its size
//! does not change any result: chunks are folded in row order). Dense
//! linear algebra on small matrices (eigensolvers, QR, SVD of the K x K
//! or (T + oversampling)-wide blocks) goes through faer, whose routines
//! take their parallelism from a process-wide setting: left at faer's
//! default they split work across rayon's threads, which makes the last
//! bits of a result depend on the thread count. [`configure`] makes them
//! sequential (the rows around them are already parallel), which is what
//! makes the results bit-identical for any `--threads`.

use crate::error::{Error, Result, Setting};

/// `--threads` may ask for at most this many threads per core: more only
/// costs memory (each thread's stack and buffers) and time to start.
pub const MAX_PER_CORE: usize = 4;

/// The cores this process may run on.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Uses `threads` worker threads for rows (all cores when `None`) and
/// sequential dense kernels. Call it once, before the first compression;
/// a second call with `Some` fails (rayon's pool is built once).
pub fn configure(threads: Option<usize>) -> Result<()> {
    if let Some(n) = threads {
        if n == 0 {
            return Err(Error::Option {
                option: Setting::Threads,
                reason: "must be at least 1".into(),
            });
        }
        let most = MAX_PER_CORE * cores();
        if n > most {
            return Err(Error::Option {
                option: Setting::Threads,
                reason: format!(
                    "{n} is more than {MAX_PER_CORE} per core ({most} on this machine's {} cores)",
                    cores()
                ),
            });
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .map_err(|e| Error::Option {
                option: Setting::Threads,
                reason: format!("cannot start {n} worker threads: {e}"),
            })?;
    }
    faer::set_global_parallelism(faer::Par::Seq);
    Ok(())
}
