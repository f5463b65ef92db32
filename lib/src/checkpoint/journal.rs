//! A journal of a run made of steps (a target search: a sweep, then fits
//! of candidate files one after another), so that an interrupted run
//! resumes without doing its finished steps again.
//!
//! Each step is deterministic given the steps before it, and its result
//! is small (a fitted file of kilobytes to megabytes). So the journal keeps
//! each finished step's result, in order, in one checkpoint file rewritten
//! (atomically) after every step; a resumed run takes the same steps from
//! the start, and each one the journal holds is read back instead of being
//! done. The results are the same bytes, so the run ends with the bytes an
//! uninterrupted run writes. A step interrupted part way is done again from
//! its start: the journal loses at most one step's work.
//!
//! Steps are matched by position and key: a resumed run that asks for
//! another step than the one recorded at that position is refused (the
//! run is not the one that was interrupted).

use std::cell::{Cell, RefCell};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use serde_json::{Value, json};

use super::{Array, Checkpointer, Counts, Record, Resume, Stage};
use crate::error::{Error, Result};

/// The most steps a journal holds: no search takes this many (a target
/// run fits tens of files), and a forged count is refused before anything
/// is allocated for it.
const MOST_STEPS: usize = 1 << 16;

/// A finished step: its key, its small values and its bytes.
struct Step {
    key: String,
    meta: Value,
    bytes: Vec<u8>,
}

/// The finished steps of a run, replayed on resume and recorded as they
/// finish (see the module's documentation).
pub struct Journal {
    ckpt: Checkpointer,
    steps: RefCell<Vec<Step>>,
    /// The position of the next step the run takes.
    next: Cell<usize>,
    /// Passes over the data the recorded steps made, and bytes read.
    counts: Cell<Counts>,
}

impl Journal {
    /// A journal written through `ckpt` at the end of every step (each one
    /// of its units, whatever its interval), continuing the steps of `resume`, a checkpoint of stage
    /// [`Stage::Search`].
    pub fn new(mut ckpt: Checkpointer, resume: Option<Resume>) -> Result<Journal> {
        // every step's end writes the journal: a step is seconds to minutes
        ckpt.every = std::time::Duration::ZERO;
        let (steps, counts) = match resume {
            None => (Vec::new(), Counts::default()),
            Some(r) => (steps_of(r.record)?, r.counts),
        };
        Ok(Journal {
            ckpt,
            steps: RefCell::new(steps),
            next: Cell::new(0),
            counts: Cell::new(counts),
        })
    }

    /// No journal: every step is done; a stop request (`stop`) still ends
    /// the run at the end of a unit of work.
    pub fn disabled(stop: Arc<AtomicBool>) -> Journal {
        Journal {
            ckpt: Checkpointer::disabled(stop),
            steps: RefCell::new(Vec::new()),
            next: Cell::new(0),
            counts: Cell::new(Counts::default()),
        }
    }

    /// A checkpointer for the work inside a step: no checkpoint of its own,
    /// but stopped by the journal's stop request at its next unit.
    pub fn inner(&self) -> Checkpointer {
        Checkpointer::disabled(self.ckpt.stop_flag())
    }

    /// Steps read back from the checkpoint rather than done (so far).
    pub fn replayed(&self) -> usize {
        self.next.get().min(self.steps.borrow().len())
    }

    /// Steps the checkpoint held when the run resumed, and the last one's
    /// key, for a person ("resuming after 5 steps, the last ...").
    pub fn position(&self) -> Option<(usize, String)> {
        let steps = self.steps.borrow();
        steps.last().map(|s| (steps.len(), s.key.clone()))
    }

    /// The step `key`: read back if the journal holds it (`load` of its
    /// small values and bytes, or why they are not this step's), else done
    /// (`run`, which also says the passes over the data and bytes it read)
    /// and recorded (`save`: its small values and bytes), after which a
    /// stop request ends the run with [`Error::Interrupted`], the step
    /// kept.
    pub fn step<T>(
        &self,
        key: &str,
        run: impl FnOnce(&Checkpointer) -> Result<(T, Counts)>,
        save: impl FnOnce(&T) -> (Value, Vec<u8>),
        load: impl FnOnce(&Value, &[u8]) -> std::result::Result<T, String>,
    ) -> Result<T> {
        let at = self.next.get();
        self.next.set(at + 1);
        if let Some(done) = self.steps.borrow().get(at) {
            if done.key != key {
                return Err(self.invalid(format!(
                    "step {} of the run was '{}', this run's is '{key}' \
                     (the checkpoint is another run's)",
                    at + 1,
                    done.key
                )));
            }
            return load(&done.meta, &done.bytes)
                .map_err(|e| self.invalid(format!("step {} ('{key}'): {e}", at + 1)));
        }
        let (value, cost) = run(&self.inner())?;
        let total = self.counts.get();
        let total = Counts {
            passes: total.passes + cost.passes,
            bytes_read: total.bytes_read + cost.bytes_read,
        };
        self.counts.set(total);
        if self.ckpt.path().is_some() {
            let (meta, bytes) = save(&value);
            self.steps.borrow_mut().push(Step {
                key: key.to_string(),
                meta,
                bytes,
            });
        }
        let steps = self.steps.borrow();
        self.ckpt.unit(total, || record(&steps))?;
        Ok(value)
    }

    /// `result`, where it is a stop inside a step or between steps (work
    /// that writes no checkpoint of its own), as the journal's
    /// interruption: its checkpoint written with the steps finished so far
    /// (none, before the first: the run then starts over, but is resumed
    /// like any other) and named.
    pub fn saved<T>(&self, result: Result<T>) -> Result<T> {
        match result {
            Err(Error::Interrupted { checkpoint: None }) if self.ckpt.path().is_some() => {
                let steps = self.steps.borrow();
                // a stop was requested: the unit writes and ends the run
                self.ckpt.unit(self.counts.get(), || record(&steps))?;
                Err(Error::Interrupted {
                    checkpoint: self.ckpt.path().map(Into::into),
                })
            }
            other => other,
        }
    }

    /// [`Error::Interrupted`], the journal saved as [`Journal::saved`]
    /// does, if a stop was requested since the last unit of work (work
    /// after the last step that watches no stop request of its own).
    pub fn stop_requested(&self) -> Result<()> {
        self.saved(self.inner().interrupted())
    }

    /// Whether a stop was requested (SIGINT, SIGTERM): a run that fails
    /// after one keeps its journal for `--resume`.
    pub fn stop_was_requested(&self) -> bool {
        self.ckpt.stop.load(std::sync::atomic::Ordering::SeqCst)
    }

    /// Removes the journal's checkpoint (the run succeeded).
    pub fn remove(&self) -> Result<()> {
        self.ckpt.remove()
    }

    fn invalid(&self, reason: String) -> Error {
        Error::Checkpoint {
            path: self.ckpt.path().map(Into::into).unwrap_or_default(),
            reason,
        }
    }
}

/// The record of `steps`: their keys, small values and lengths as meta,
/// their bytes one after another in one section.
fn record(steps: &[Step]) -> Record<'static> {
    let meta: Vec<Value> = steps
        .iter()
        .map(|s| json!({"key": s.key, "meta": s.meta, "bytes": s.bytes.len()}))
        .collect();
    let bytes: Vec<u8> = steps.iter().flat_map(|s| s.bytes.iter().copied()).collect();
    Record {
        stage: Stage::Search,
        meta: json!({ "steps": meta }),
        arrays: vec![("steps", Array::U8(bytes.into()))],
    }
}

/// The steps of a loaded record, each checked: a key, and lengths that
/// add up to the section's.
fn steps_of(mut loaded: super::Loaded) -> Result<Vec<Step>> {
    if loaded.stage != Stage::Search {
        return Err(loaded.invalid(format!(
            "a checkpoint of stage '{}', not a target search's",
            loaded.stage
        )));
    }
    let listed: Vec<Value> = loaded.meta("steps")?;
    if listed.len() > MOST_STEPS {
        return Err(loaded.invalid(format!("{} steps is beyond any search's", listed.len())));
    }
    let mut lens = Vec::with_capacity(listed.len());
    let mut total = 0u64;
    for (i, s) in listed.iter().enumerate() {
        let (Some(key), Some(len)) = (s["key"].as_str(), s["bytes"].as_u64()) else {
            return Err(loaded.invalid(format!("step {} lacks its key or its bytes", i + 1)));
        };
        total = total.saturating_add(len);
        lens.push((key.to_string(), s["meta"].clone(), len as usize));
    }
    let total = usize::try_from(total).map_err(|_| loaded.invalid("steps beyond memory"))?;
    let all = loaded.bytes("steps", total)?;
    let mut at = 0;
    Ok(lens
        .into_iter()
        .map(|(key, meta, len)| {
            let bytes = all[at..at + len].to_vec();
            at += len;
            Step { key, meta, bytes }
        })
        .collect())
}
