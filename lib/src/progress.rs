//! How long work reports how far it has got, without the library choosing a
//! display: every long call takes a `&dyn Progress`, which the caller
//! implements (the `sssfactor` binary draws indicatif bars on stderr; a
//! library user may log, forward to a GUI, or pass [`Quiet`]).
//!
//! Every method has a no-op default, so an implementation needs only what it
//! shows. Calls come from worker threads as well as the caller's, so
//! implementations are `Send + Sync`; they must be cheap (one call per block
//! of rows, never per value).

/// A sink for progress reports.
pub trait Progress: Send + Sync {
    /// A new stage of the work begins, named for a person ("gram pass").
    fn stage(&self, _name: &str) {}
    /// The stage counts `total` items (rows, images), `done` of them already
    /// (a resumed pass starts part way).
    fn start(&self, _total: u64, _done: u64) {}
    /// `n` more items are done.
    fn advance(&self, _n: u64) {}
    /// `passes` passes over the data of `rows` rows each will start from
    /// here on (at most that many when `at_most`: an iterative solver may
    /// converge sooner), for an estimate of the whole run's time. Said
    /// again when the plan changes.
    fn plan(&self, _passes: u64, _rows: u64, _at_most: bool) {}
}

/// Reports nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct Quiet;

impl Progress for Quiet {}
