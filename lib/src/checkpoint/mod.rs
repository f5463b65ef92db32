//! Checkpoints: exactly enough of an interrupted compression to finish it,
//! writing the bytes an uninterrupted run writes.
//!
//! A compression is a sequence of passes over the data. The *unit* of work
//! is one block of a pass (at most 8 MiB of input: milliseconds to a second
//! of work), plus one unit when the factorization is complete. At the end of
//! each unit, a stage (a solver, or the fitting pass) can describe its whole
//! state as a [`Record`]: the partial sums of the pass in progress, the row
//! it has reached, and whatever the earlier passes produced. Because passes
//! fold their chunks in row order and a resumed pass starts at a chunk
//! boundary, continuing from a record gives the same bits as never stopping.
//!
//! The [`Checkpointer`] decides when a record is written: when `every` has
//! passed since the last one (30 s by default, so at most about that much
//! work is lost to a crash) and at least 20 times the last write's duration
//! (so writing stays under 5% of the run even for a huge state), and always
//! when a stop was requested (SIGINT, SIGTERM), after which the run ends
//! with [`Error::Interrupted`]. Files are
//! `.sssf` containers (raw sections) written atomically; their header
//! carries the run's *identity* — input fingerprint, every option that
//! affects the result, the program version — and a resume is refused,
//! naming the differences, if the identity of the new run differs.

pub mod journal;
mod record;

use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

pub use record::{Array, Loaded, Record, Stage};

use crate::container as file;
use crate::error::{Error, Result, Setting};

/// The `format` of a checkpoint's header.
pub const FORMAT: &str = "sssf-checkpoint";
/// Version of the checkpoint layout; older or newer ones are refused.
/// 2: the identity is `pipeline::Identity`'s JSON (1 keyed it by flags).
pub const VERSION: u64 = 2;
/// Default time between checkpoints.
pub const DEFAULT_EVERY: Duration = Duration::from_secs(30);
/// Checkpoints are at least this many times their own write time apart.
pub const COST_RATIO: u32 = 20;

/// Counters of the run that a checkpoint carries on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// Passes over the data completed.
    pub passes: usize,
    /// Bytes read so far, the pass in progress included.
    pub bytes_read: u64,
}

/// A checkpoint read back for `--resume`.
pub struct Resume {
    pub record: Loaded,
    pub counts: Counts,
    /// How many checkpoints the run had written.
    pub sequence: u64,
    /// What the interrupted run had read of its input, in order from the
    /// first row, by content (absent for a source that cannot tell):
    /// checked against the input before the run goes on
    /// ([`crate::dataset::ReadDigest`]).
    pub content: Option<crate::dataset::ContentRead>,
}

impl Resume {
    /// Where the run resumes, for a person: the stage and the place in it
    /// ("stage rank1, term 5, iteration 36, row 1024, after 40 passes").
    pub fn position(&self) -> String {
        let meta = &self.record.meta;
        let get = |key: &str| meta.get(key).and_then(Value::as_u64);
        let mut parts = vec![format!("stage {}", self.record.stage.name())];
        // rank1 counts its terms from 0
        if let Some(t) = get("term") {
            parts.push(format!("term {}", t + 1));
        }
        if let Some(i) = get("iteration") {
            parts.push(format!("iteration {i}"));
        }
        if let Some(p) = get("pass") {
            parts.push(format!("pass {p}"));
        }
        if let Some(r) = get("next_row") {
            parts.push(format!("row {r}"));
        }
        parts.push(format!(
            "after {} pass{} over the data",
            self.counts.passes,
            if self.counts.passes == 1 { "" } else { "es" }
        ));
        parts.join(", ")
    }
}

/// When and where a run's checkpoints go.
pub struct Checkpointer {
    path: Option<PathBuf>,
    identity: Value,
    every: Duration,
    stop: Arc<AtomicBool>,
    last: Cell<Instant>,
    sequence: Cell<u64>,
    written: Cell<usize>,
    write_time: Cell<Duration>,
    last_cost: Cell<Duration>,
    units: Cell<u64>,
    stop_after: Option<u64>,
    /// The checkpoint file this run wrote or loaded last, locked (flock,
    /// exclusive) while the run lives: another run of the same output sees
    /// it is in use ([`in_use`]) rather than taking it for an interrupted
    /// run's. The kernel drops the lock when the process ends, however.
    held: std::cell::RefCell<Option<std::fs::File>>,
    /// What the run has read of its input by content, recorded in each
    /// checkpoint (`content`).
    reading: Option<std::sync::Arc<crate::dataset::ReadDigest>>,
}

/// Whether a live process holds the checkpoint at `path` (its run is
/// still writing it). False for a missing file or one nobody locks.
pub fn in_use(path: &Path) -> bool {
    std::fs::File::open(path).is_ok_and(|f| {
        matches!(
            try_lock_patiently(&f, false),
            Err(std::fs::TryLockError::WouldBlock)
        )
    })
}

/// How long a lock is tried again before the file counts as another
/// run's: a process that forks (a test harness starting a command beside a
/// run of its own) hands its child the locked descriptor until the child
/// executes, so a lock released a moment ago may still be held for that
/// moment.
const FORK_GRACE: Duration = Duration::from_millis(250);

/// `file.try_lock()` (exclusive) or `try_lock_shared()`, tried again for
/// [`FORK_GRACE`] while it would block.
fn try_lock_patiently(
    file: &std::fs::File,
    exclusive: bool,
) -> std::result::Result<(), std::fs::TryLockError> {
    let start = Instant::now();
    loop {
        let tried = if exclusive {
            file.try_lock()
        } else {
            file.try_lock_shared()
        };
        match tried {
            Err(std::fs::TryLockError::WouldBlock) if start.elapsed() < FORK_GRACE => {
                std::thread::sleep(Duration::from_millis(10));
            }
            other => return other,
        }
    }
}

impl Checkpointer {
    /// Checkpoints to `path` every `every`, and when `stop` becomes true.
    pub fn new(path: PathBuf, identity: Value, every: Duration, stop: Arc<AtomicBool>) -> Self {
        Checkpointer {
            path: Some(path),
            identity,
            every,
            stop,
            last: Cell::new(Instant::now()),
            sequence: Cell::new(0),
            written: Cell::new(0),
            write_time: Cell::new(Duration::ZERO),
            last_cost: Cell::new(Duration::ZERO),
            units: Cell::new(0),
            stop_after: None,
            held: std::cell::RefCell::new(None),
            reading: None,
        }
    }

    /// Records in each checkpoint what `digest` says the run has read of
    /// its input (a source that cannot say gives None: nothing recorded).
    pub fn reading(mut self, digest: Option<std::sync::Arc<crate::dataset::ReadDigest>>) -> Self {
        self.reading = digest;
        self
    }

    /// Locks the checkpoint file now at `path` for this run (see `held`);
    /// refused if another live run holds it.
    fn hold(&self, path: &Path) -> Result<()> {
        let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        match try_lock_patiently(&file, true) {
            Ok(()) => {
                *self.held.borrow_mut() = Some(file);
                Ok(())
            }
            Err(std::fs::TryLockError::WouldBlock) => Err(Error::CheckpointInUse {
                path: path.to_path_buf(),
            }),
            Err(std::fs::TryLockError::Error(e)) => Err(Error::io(path, e)),
        }
    }

    /// Requests a stop at the end of the `units`-th unit of this process,
    /// as a signal arriving then would (a time-limited job's last unit;
    /// tests use it to interrupt a run at an exact point).
    pub fn stop_after(mut self, units: u64) -> Self {
        self.stop_after = Some(units);
        self
    }

    /// No checkpoints; a stop request still ends the run at a unit's end.
    pub fn disabled(stop: Arc<AtomicBool>) -> Self {
        Checkpointer {
            path: None,
            ..Checkpointer::new(PathBuf::new(), Value::Null, Duration::MAX, stop)
        }
    }

    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// The flag a stop request sets (SIGINT, SIGTERM): work that writes no
    /// checkpoint of its own watches it through
    /// [`Checkpointer::disabled`] of the same flag.
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        self.stop.clone()
    }

    /// Units of work this process completed.
    pub fn units(&self) -> u64 {
        self.units.get()
    }

    /// Checkpoints this process wrote, and the time it spent writing them.
    pub fn written(&self) -> (usize, Duration) {
        (self.written.get(), self.write_time.get())
    }

    /// Marks the end of a unit of work. Writes `make()` if a checkpoint is
    /// due; if a stop was requested, returns [`Error::Interrupted`] after
    /// writing it.
    pub fn unit<'a>(&self, counts: Counts, make: impl FnOnce() -> Record<'a>) -> Result<()> {
        self.units.set(self.units.get() + 1);
        if self.stop_after.is_some_and(|n| self.units.get() >= n) {
            self.stop.store(true, Ordering::SeqCst);
        }
        let stop = self.stop.load(Ordering::SeqCst);
        if let Some(path) = &self.path
            && (stop || self.last.get().elapsed() >= self.gap())
        {
            let start = Instant::now();
            self.write(path, counts, &make())?;
            self.last_cost.set(start.elapsed());
            self.written.set(self.written.get() + 1);
            self.write_time.set(self.write_time.get() + start.elapsed());
            self.last.set(Instant::now());
        }
        if stop {
            return Err(Error::Interrupted {
                checkpoint: self.path.clone(),
            });
        }
        Ok(())
    }

    /// [`Error::Interrupted`] if a stop was requested, for work after the
    /// last unit (a stage that writes no checkpoint of its own: a resume
    /// redoes it from the last one written, named if there is one).
    pub fn interrupted(&self) -> Result<()> {
        if self.stop.load(Ordering::SeqCst) {
            return Err(Error::Interrupted {
                checkpoint: self.path.clone().filter(|p| p.exists()),
            });
        }
        Ok(())
    }

    /// The time to wait after a checkpoint: `every`, but, unless `every` is
    /// zero, at least [`COST_RATIO`] times what the last write took, so that
    /// writing never takes more than about 5% of a run however large the
    /// state grows.
    fn gap(&self) -> Duration {
        if self.every.is_zero() {
            Duration::ZERO
        } else {
            self.every.max(self.last_cost.get() * COST_RATIO)
        }
    }

    fn write(&self, path: &Path, counts: Counts, record: &Record<'_>) -> Result<()> {
        let sequence = self.sequence.get() + 1;
        let sections: serde_json::Map<String, Value> = record
            .arrays
            .iter()
            .map(|(name, a)| (name.to_string(), json!(a.byte_len())))
            .collect();
        let header = json!({
            "format": FORMAT,
            "version": VERSION,
            "identity": self.identity,
            "sequence": sequence,
            "passes": counts.passes,
            "bytes_read": counts.bytes_read,
            "stage": record.stage,
            "meta": record.meta,
            "sections": sections,
            "content": self.reading.as_ref().map(|d| {
                let read = d.so_far();
                json!({"rows": read.rows, "xxh3": format!("{:016x}", read.xxh3)})
            }),
        });
        let header_json = serde_json::to_vec(&header).expect("JSON values serialize");
        let kept = crate::output::write_atomic_kept(path, |w| {
            file::write_raw_container(w, &header_json, &record.sections())
                .map_err(|e| Error::io(path, e))
        })?;
        self.sequence.set(sequence);
        // the temporary file's lock, now the checkpoint's (see `held`)
        *self.held.borrow_mut() = Some(kept);
        Ok(())
    }

    /// Reads the checkpoint for a resume and checks that it belongs to this
    /// run: same format version and identity.
    pub fn load(&self) -> Result<Resume> {
        let path = self.path.as_deref().ok_or_else(|| Error::Option {
            option: Setting::Resume,
            reason: "cannot be combined with --no-checkpoint".into(),
        })?;
        let (header, sections) = read(path)?;
        let bad = |reason: String| Error::Checkpoint {
            path: path.to_path_buf(),
            reason,
        };
        let diffs = differences(&header["identity"], &self.identity);
        if !diffs.is_empty() {
            return Err(Error::CheckpointMismatch {
                path: path.to_path_buf(),
                differences: diffs.join("; "),
            });
        }
        // no run counts this far; a larger count is forged, and would wrap
        const MOST: u64 = 1 << 48;
        let int = |key: &str| {
            let n = header[key]
                .as_u64()
                .ok_or_else(|| bad(format!("header lacks the count '{key}'")))?;
            if n > MOST {
                return Err(bad(format!("the count '{key}' = {n} is beyond any run's")));
            }
            Ok(n)
        };
        let counts = Counts {
            passes: int("passes")? as usize,
            bytes_read: int("bytes_read")?,
        };
        let sequence = int("sequence")?;
        let stage: Stage = serde_json::from_value(header["stage"].clone())
            .map_err(|_| bad(format!("header's stage {} is not a stage", header["stage"])))?;
        let content = match &header["content"] {
            Value::Null => None,
            c => {
                let rows = c["rows"].as_u64().filter(|&n| n <= MOST);
                let xxh3 = c["xxh3"]
                    .as_str()
                    .and_then(|h| u64::from_str_radix(h, 16).ok());
                match (rows, xxh3) {
                    (Some(rows), Some(xxh3)) => Some(crate::dataset::ContentRead {
                        rows: rows as usize,
                        xxh3,
                    }),
                    _ => return Err(bad(format!("header's content {c} is not rows and a hash"))),
                }
            }
        };
        // this run's from now on: another live run's is refused here
        self.hold(path)?;
        self.sequence.set(sequence);
        Ok(Resume {
            record: Loaded::new(path, stage, header["meta"].clone(), sections),
            counts,
            sequence,
            content,
        })
    }

    /// Removes the checkpoint (the run succeeded) and any temporary file a
    /// killed write left beside it.
    pub fn remove(&self) -> Result<()> {
        if let Some(path) = &self.path {
            if self.held.borrow().is_none() && in_use(path) {
                return Err(Error::CheckpointInUse { path: path.clone() });
            }
            crate::output::remove_stale_temps(path)?;
            match std::fs::remove_file(path) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(Error::io(path, e));
                }
                _ => {}
            }
        }
        Ok(())
    }
}

type Sections = Vec<(String, file::ElemType, Vec<u8>)>;

/// Whether `path` is a checkpoint: a container whose header says it is
/// one (its preamble and header read, nothing else; whether it is intact
/// is for [`Checkpointer::load`] to say). Only such a file may be resumed,
/// refused as an earlier run's, or removed: any other file at a
/// checkpoint's path is the user's.
pub fn is_checkpoint(path: &Path) -> bool {
    use std::io::Read;
    let Ok(file) = crate::input::open_unrecorded(path) else {
        return false;
    };
    // the preamble and at most a MiB of header
    let mut prefix = Vec::new();
    if file
        .take(file::PREAMBLE_LEN as u64 + (1 << 20))
        .read_to_end(&mut prefix)
        .is_err()
    {
        return false;
    }
    looks_like_checkpoint(&prefix)
}

/// [`is_checkpoint`] of a file's first bytes (its preamble and header).
pub fn looks_like_checkpoint(prefix: &[u8]) -> bool {
    if prefix.len() < file::PREAMBLE_LEN || prefix[..8] != file::MAGIC {
        return false;
    }
    let header_len = u32::from_le_bytes(prefix[12..16].try_into().expect("4")) as usize;
    let Some(header) = prefix.get(file::PREAMBLE_LEN..file::PREAMBLE_LEN + header_len) else {
        return false;
    };
    serde_json::from_slice::<Value>(header).is_ok_and(|h| h["format"] == FORMAT)
}

/// Reads and verifies a checkpoint file: its header and sections.
fn read(path: &Path) -> Result<(Value, Sections)> {
    // not recorded as an input: the run that resumes it replaces it
    let bytes = crate::input::read_unrecorded(path, u64::MAX, "a checkpoint")?;
    let bad = |reason: String| Error::Checkpoint {
        path: path.to_path_buf(),
        reason,
    };
    let expected = |_, json: &[u8], name: &str, elem| {
        if !matches!(
            elem,
            file::ElemType::F32 | file::ElemType::F64 | file::ElemType::U32 | file::ElemType::U8
        ) {
            return Err(format!(
                "section '{name}': element type {elem:?} is not a checkpoint's"
            ));
        }
        let header: Value =
            serde_json::from_slice(json).map_err(|e| format!("header is not JSON: {e}"))?;
        header["sections"][name]
            .as_u64()
            .ok_or_else(|| format!("section '{name}' is not listed in the header"))
    };
    // a checkpoint's sections are stored raw (write_raw_container): a
    // compressed one is forged, and could claim any decoded size
    let table = file::read_table(path, &bytes, &[file::MAJOR], &expected)?;
    if let Some(e) = table.entries.iter().find(|e| e.codec != file::CODEC_RAW) {
        return Err(bad(format!(
            "section '{}' is compressed (codec {}); checkpoints store sections raw",
            e.name, e.codec
        )));
    }
    // raw sections decode to no more than the file holds
    let sections = file::decode_sections(path, &bytes, &table, bytes.len() as u64)?;
    let header: Value = serde_json::from_slice(&table.header_json)
        .map_err(|e| bad(format!("header is not JSON: {e}")))?;
    if header["format"] != FORMAT {
        return Err(bad(format!(
            "not a checkpoint (format {}, expected \"{FORMAT}\")",
            header["format"]
        )));
    }
    if header["version"] != VERSION {
        return Err(bad(format!(
            "checkpoint version {}, this build reads version {VERSION}",
            header["version"]
        )));
    }
    let sections = sections
        .into_iter()
        .map(|s| (s.name, s.elem, s.raw))
        .collect();
    Ok((header, sections))
}

/// The header of a checkpoint file, verified (for tools and tests).
pub fn read_header(path: &Path) -> Result<Value> {
    read(path).map(|(h, _)| h)
}

/// What differs between two identities, key by key, as "key: was A, now B".
pub fn differences(saved: &Value, now: &Value) -> Vec<String> {
    let mut out = Vec::new();
    diff_into("", saved, now, &mut out);
    out
}

fn diff_into(prefix: &str, saved: &Value, now: &Value, out: &mut Vec<String>) {
    match (saved, now) {
        (Value::Object(a), Value::Object(b)) => {
            let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
            keys.sort();
            keys.dedup();
            for key in keys {
                let name = if prefix.is_empty() {
                    key.clone()
                } else {
                    format!("{prefix} {key}")
                };
                let missing = Value::String("(absent)".into());
                diff_into(
                    &name,
                    a.get(key).unwrap_or(&missing),
                    b.get(key).unwrap_or(&missing),
                    out,
                );
            }
        }
        (a, b) if a != b => out.push(format!("{prefix}: was {a}, now {b}")),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn differences_name_each_changed_key() {
        let a = json!({"-T": 15, "input": {"bytes": 10, "mtime_ns": 1}, "--seed": 0});
        let b = json!({"-T": 8, "input": {"bytes": 10, "mtime_ns": 2}, "--shift": "2d"});
        assert_eq!(
            differences(&a, &b),
            vec![
                "--seed: was 0, now \"(absent)\"",
                "--shift: was \"(absent)\", now \"2d\"",
                "-T: was 15, now 8",
                "input mtime_ns: was 1, now 2",
            ]
        );
        assert!(differences(&a, &a).is_empty());
    }

    #[test]
    fn json_floats_round_trip_bit_for_bit() {
        let mut state = 0x1234_5678_9abc_def0u64;
        for _ in 0..10_000 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let x = f64::from_bits(state);
            if !x.is_finite() {
                continue;
            }
            let text = serde_json::to_string(&json!(x)).unwrap();
            let back: f64 = serde_json::from_str(&text).unwrap();
            assert_eq!(back.to_bits(), x.to_bits(), "{text}");
        }
    }
}
