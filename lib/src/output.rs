//! Files appear complete or not at all.
//!
//! Every file the program writes goes to a temporary file in the destination
//! directory, is flushed and fsynced, then renamed over the destination; the
//! directory is fsynced so the rename survives a crash. A failure at any step
//! removes the temporary file and leaves the destination as it was. Without
//! `overwrite`, an existing destination is refused (checked up front, and
//! again atomically at the rename), so two runs racing for one output never
//! interleave bytes: one wins, the other gets an error.
//!
//! A command that writes several files writes them as one [`Batch`]: each
//! is staged under its temporary name, and only when every one is written
//! are they all renamed into place; a failure (a full disk, a refused
//! name) removes them all, so the destinations hold all the new files or
//! none of them.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The directory a file is (to be) in: `.` for a bare name.
pub fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Refuses early if `path` exists and may not be overwritten, if it is a
/// file this process reads (see [`crate::input`]: never, whatever
/// `overwrite` says), or if its directory does not exist.
pub fn check_destination(path: &Path, overwrite: bool) -> Result<()> {
    not_an_input(path)?;
    let dir = parent_dir(path);
    if !dir.is_dir() {
        return Err(Error::io(
            path,
            std::io::Error::new(
                std::io::ErrorKind::NotFound,
                format!("directory {} does not exist", dir.display()),
            ),
        ));
    }
    if path.is_dir() {
        return Err(Error::io(
            path,
            std::io::Error::new(
                std::io::ErrorKind::IsADirectory,
                "is a folder: an output file never replaces one",
            ),
        ));
    }
    if !overwrite && path.exists() {
        return Err(Error::io(
            path,
            std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                "already exists (pass --force to overwrite)",
            ),
        ));
    }
    Ok(())
}

/// [`check_destination`] of each of a command's outputs, named as the
/// caller names them (`("-o", path)`), and that no two are one file
/// (through any spelling or link): all checked before anything is written.
pub fn check_destinations(outputs: &[(&str, &Path)], overwrite: bool) -> Result<()> {
    for (i, (name, path)) in outputs.iter().enumerate() {
        if let Some((other, _)) = outputs[..i]
            .iter()
            .find(|(_, earlier)| same_destination(earlier, path))
        {
            return Err(Error::OutputTwice {
                path: path.to_path_buf(),
                first: other.to_string(),
                second: name.to_string(),
            });
        }
    }
    for (_, path) in outputs {
        check_destination(path, overwrite)?;
    }
    Ok(())
}

/// Whether two output paths name one file: the same canonical folder and
/// name, or one existing file through a link.
pub fn same_destination(a: &Path, b: &Path) -> bool {
    let place = |p: &Path| {
        let dir = std::fs::canonicalize(parent_dir(p)).unwrap_or_else(|_| parent_dir(p));
        dir.join(p.file_name().unwrap_or_default())
    };
    if place(a) == place(b) {
        return true;
    }
    matches!(
        (std::fs::canonicalize(a), std::fs::canonicalize(b)),
        (Ok(x), Ok(y)) if x == y
    )
}

fn not_an_input(path: &Path) -> Result<()> {
    match crate::input::recorded_as(path) {
        Some(input) => Err(Error::InputAsOutput {
            output: path.into(),
            input,
        }),
        None => Ok(()),
    }
}

/// Outputs larger than this are checked against the free space of their
/// disk before any byte is written.
pub const ROOM_CHECKED_ABOVE: u64 = 1 << 30;

/// Refuses, before it starts, a write of `bytes` to `path` larger than
/// [`ROOM_CHECKED_ABOVE`] that its disk has no room for (a file system that
/// cannot say is not refused).
pub fn check_room(path: &Path, bytes: u64) -> Result<()> {
    if bytes <= ROOM_CHECKED_ABOVE {
        return Ok(());
    }
    let dir = parent_dir(path);
    let Ok(fs) = rustix::fs::statvfs(&dir) else {
        return Ok(());
    };
    let free = fs.f_bavail.saturating_mul(fs.f_frsize);
    if bytes > free {
        return Err(Error::io(
            path,
            std::io::Error::new(
                std::io::ErrorKind::StorageFull,
                format!(
                    "needs {} ({bytes} bytes) and its disk has {} free: nothing written",
                    crate::budget::human(bytes),
                    crate::budget::human(free)
                ),
            ),
        ));
    }
    Ok(())
}

/// The temporary files and folders of writes in flight (see [`InFlight`]).
static IN_FLIGHT: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

/// A temporary file or folder a write holds until it is renamed into place:
/// registered while it lives, so that a caller's signal handler can remove
/// it before the process exits ([`remove_in_flight`]).
pub struct InFlight(PathBuf);

impl InFlight {
    pub fn new(path: &Path) -> Self {
        let mut live = IN_FLIGHT.lock().unwrap_or_else(|e| e.into_inner());
        live.push(path.to_path_buf());
        InFlight(path.to_path_buf())
    }
}

impl Drop for InFlight {
    fn drop(&mut self) {
        let mut live = IN_FLIGHT.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(i) = live.iter().position(|p| *p == self.0) {
            live.swap_remove(i);
        }
    }
}

/// Removes the temporary file or folder of every write in flight: what a
/// signal handler calls before it ends the process (those writes never
/// finish). A write that has renamed its file into place has nothing left
/// to remove.
pub fn remove_in_flight() {
    let live = std::mem::take(&mut *IN_FLIGHT.lock().unwrap_or_else(|e| e.into_inner()));
    for path in live {
        let _ = match std::fs::symlink_metadata(&path) {
            Ok(m) if m.is_dir() => std::fs::remove_dir_all(&path),
            Ok(_) => std::fs::remove_file(&path),
            Err(_) => Ok(()),
        };
    }
    // and the output folders a command made that are left empty
    crate::made_dirs::remove_empty();
}

/// A file written and synced under its temporary name, waiting for its
/// batch to commit.
struct Staged {
    file: std::fs::File,
    tmp: tempfile::TempPath,
    dest: PathBuf,
    overwrite: bool,
    _in_flight: InFlight,
}

/// The batch open in this process, if any (see [`Batch`]).
static BATCH: std::sync::Mutex<Option<Vec<Staged>>> = std::sync::Mutex::new(None);

/// Several outputs written as one: while a batch is open, every atomic
/// write of the process is staged (written, synced, checked) instead of
/// renamed into place; [`Batch::commit`] renames them all, and a batch
/// dropped without committing (an error on the way) removes them all.
/// One batch at a time: opening a second is refused.
pub struct Batch {
    committed: bool,
}

impl Batch {
    pub fn open() -> Result<Batch> {
        let mut open = BATCH.lock().unwrap_or_else(|e| e.into_inner());
        if open.is_some() {
            return Err(Error::io(
                Path::new("."),
                std::io::Error::other("a batch of outputs is open already"),
            ));
        }
        *open = Some(Vec::new());
        Ok(Batch { committed: false })
    }

    /// Renames every staged file into place, in the order written.
    pub fn commit(mut self) -> Result<()> {
        self.committed = true;
        let staged = BATCH
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take()
            .unwrap_or_default();
        // what could refuse a rename, before any: all or none
        for s in &staged {
            not_an_input(&s.dest)?;
            if s.dest.is_dir() || (!s.overwrite && s.dest.exists()) {
                check_destination(&s.dest, s.overwrite)?;
            }
        }
        let mut dirs: Vec<PathBuf> = Vec::new();
        for s in staged {
            not_an_input(&s.dest)?;
            rename_into_place(s.tmp, &s.dest, s.overwrite)?;
            drop(s.file);
            let dir = parent_dir(&s.dest);
            if !dirs.contains(&dir) {
                dirs.push(dir);
            }
            let name = s
                .dest
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or_default();
            crate::pause::at("written", name);
        }
        for dir in dirs {
            if let Ok(d) = std::fs::File::open(&dir) {
                let _ = d.sync_all();
            }
        }
        Ok(())
    }
}

impl Drop for Batch {
    fn drop(&mut self) {
        if !self.committed {
            // the staged files' TempPaths remove them
            BATCH.lock().unwrap_or_else(|e| e.into_inner()).take();
        }
    }
}

/// Renames a staged temporary file over `dest` (refusing an existing one
/// that appeared meanwhile without `overwrite`).
fn rename_into_place(tmp: tempfile::TempPath, dest: &Path, overwrite: bool) -> Result<()> {
    let renamed = if overwrite {
        tmp.persist(dest)
    } else {
        tmp.persist_noclobber(dest)
    };
    renamed.map_err(|e| persist_error(dest, e.error))
}

/// Renames a written temporary file over `dest`, its lock held through the
/// rename.
/// Renames `tmp` to `dest`; the file, still open (and locked where it was).
fn persist_file(
    tmp: tempfile::NamedTempFile,
    dest: &Path,
    overwrite: bool,
) -> Result<std::fs::File> {
    let renamed = if overwrite {
        tmp.persist(dest)
    } else {
        tmp.persist_noclobber(dest)
    };
    renamed.map_err(|e| persist_error(dest, e.error))
}

fn persist_error(dest: &Path, e: std::io::Error) -> Error {
    if e.kind() == std::io::ErrorKind::AlreadyExists {
        Error::io(
            dest,
            std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                "appeared while this command ran (another run wrote it); \
                 it is left as it is (pass --force to overwrite)",
            ),
        )
    } else {
        Error::io(dest, e)
    }
}

/// Writes `path` through `fill`, atomically (see the module docs).
pub fn write_atomic(
    path: &Path,
    overwrite: bool,
    fill: impl FnOnce(&mut dyn Write) -> Result<()>,
) -> Result<()> {
    write_atomic_via(path, overwrite, |file| Box::new(file), fill)
}

/// [`write_atomic`] with the temporary file seen through `wrap`: tests use
/// it to make writes fail midway, as a full disk would.
/// [`write_atomic`] of bytes already in memory (a table, a plot, an image).
pub fn write_file_atomic(path: &Path, overwrite: bool, bytes: &[u8]) -> Result<()> {
    write_atomic(path, overwrite, |w| {
        w.write_all(bytes).map_err(|e| Error::io(path, e))
    })
}

pub fn write_atomic_via(
    path: &Path,
    overwrite: bool,
    wrap: impl for<'f> FnOnce(&'f mut std::fs::File) -> Box<dyn Write + 'f>,
    fill: impl FnOnce(&mut dyn Write) -> Result<()>,
) -> Result<()> {
    write_atomic_inner(path, overwrite, wrap, fill, false).map(drop)
}

/// [`write_atomic`] (never staged in a batch) returning the renamed file,
/// still open and locked by this process: its lock, held from the
/// temporary file's creation on, never lapses across the rename (a
/// checkpoint's writer keeps it: [`crate::checkpoint::in_use`]).
pub fn write_atomic_kept(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> Result<()>,
) -> Result<std::fs::File> {
    let kept = write_atomic_inner(path, true, |file| Box::new(file), fill, true)?;
    Ok(kept.expect("a kept write returns its file"))
}

fn write_atomic_inner(
    path: &Path,
    overwrite: bool,
    wrap: impl for<'f> FnOnce(&'f mut std::fs::File) -> Box<dyn Write + 'f>,
    fill: impl FnOnce(&mut dyn Write) -> Result<()>,
    keep: bool,
) -> Result<Option<std::fs::File>> {
    check_destination(path, overwrite)?;
    // what a killed write to this path left (never a live one's: locked)
    let _ = remove_stale_temps(path);
    let dir = parent_dir(path);
    let mut tmp = tempfile::Builder::new()
        .prefix(&temp_prefix(path))
        .suffix(".tmp")
        .permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666))
        .tempfile_in(&dir)
        .map_err(|e| Error::io(&dir, e))?;
    let in_flight = InFlight::new(tmp.path());
    // held until the file is renamed or removed: a live write's temporary
    // file is locked, a killed one's is not (see remove_stale_temps)
    // (a file system without locks, or one our own file is locked on by a
    // racing cleaner, writes on unlocked: the rename is still atomic)
    let _ = tmp.as_file().try_lock();
    {
        // on any error below, dropping `tmp` removes the temporary file
        let mut writer = BufWriter::with_capacity(1 << 20, wrap(tmp.as_file_mut()));
        fill(&mut writer)?;
        writer.flush().map_err(|e| Error::io(path, e))?;
    }
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default();
    crate::pause::at("write", name);
    tmp.as_file().sync_all().map_err(|e| Error::io(path, e))?;
    // again at the rename: an input may have been opened since the check
    not_an_input(path)?;
    if !keep {
        let mut batch = BATCH.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(staged) = batch.as_mut() {
            // the lock stays held with the file until the batch commits
            let (file, tmp) = tmp.into_parts();
            staged.push(Staged {
                file,
                tmp,
                dest: path.to_path_buf(),
                overwrite,
                _in_flight: in_flight,
            });
            return Ok(None);
        }
    }
    let file = persist_file(tmp, path, overwrite)?;
    drop(in_flight);
    if let Ok(d) = std::fs::File::open(&dir) {
        let _ = d.sync_all();
    }
    crate::pause::at("written", name);
    Ok(keep.then_some(file))
}

/// The name prefix of the temporary files of writes to `path`.
fn temp_prefix(path: &Path) -> String {
    format!(
        ".{}.",
        path.file_name()
            .map(|n| n.to_string_lossy())
            .unwrap_or_default()
    )
}

/// Removes temporary files that a killed write to `path` left behind
/// (`.NAME.XXXXXX.tmp` in its directory). A file is stale when nobody holds
/// its lock: every write holds an exclusive lock on its temporary file from
/// creation to rename, and the kernel drops a killed process's locks, so a
/// concurrent run's file in flight is left alone. (The only window is the
/// microseconds between a writer creating its file and locking it.)
pub fn remove_stale_temps(path: &Path) -> Result<()> {
    let dir = parent_dir(path);
    let prefix = temp_prefix(path);
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        // tempfile's default: six random characters between prefix and suffix
        if name.len() == prefix.len() + 6 + 4 && name.starts_with(&prefix) && name.ends_with(".tmp")
        {
            if !entry.file_type().is_ok_and(|t| t.is_file()) {
                continue;
            }
            let Ok(file) = std::fs::File::open(entry.path()) else {
                continue;
            };
            if file.try_lock().is_err() {
                continue; // a live write's
            }
            match std::fs::remove_file(entry.path()) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(Error::io(entry.path(), e));
                }
                _ => {}
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A writer that fails once `room` bytes are written, as a full disk does.
    struct FullDisk<'f> {
        inner: &'f mut std::fs::File,
        room: usize,
    }

    impl Write for FullDisk<'_> {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if buf.len() > self.room {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::StorageFull,
                    "No space left on device",
                ));
            }
            self.room -= buf.len();
            self.inner.write(buf)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            self.inner.flush()
        }
    }

    fn leftovers(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect()
    }

    #[test]
    fn a_full_disk_leaves_the_destination_as_it_was() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("out.bin");
        std::fs::write(&dest, b"previous result").unwrap();
        let big = vec![7u8; 3 << 20];
        let err = write_atomic_via(
            &dest,
            true,
            |f| {
                Box::new(FullDisk {
                    inner: f,
                    room: 1 << 20,
                })
            },
            |w| w.write_all(&big).map_err(|e| Error::io(&dest, e)),
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("out.bin") && err.contains("No space left"),
            "{err}"
        );
        assert_eq!(std::fs::read(&dest).unwrap(), b"previous result");
        assert_eq!(
            leftovers(dir.path()),
            ["out.bin"],
            "the temporary file is removed"
        );
    }

    #[test]
    fn missing_parents_and_existing_outputs_are_refused_up_front() {
        let dir = tempfile::tempdir().unwrap();
        let err = write_atomic(&dir.path().join("no/such/dir/out.bin"), false, |_| Ok(()))
            .unwrap_err()
            .to_string();
        assert!(err.contains("does not exist"), "{err}");
        let dest = dir.path().join("out.bin");
        write_atomic(&dest, false, |w| {
            w.write_all(b"one").map_err(|e| Error::io(&dest, e))
        })
        .unwrap();
        let err = write_atomic(&dest, false, |w| {
            w.write_all(b"two").map_err(|e| Error::io(&dest, e))
        })
        .unwrap_err()
        .to_string();
        assert!(err.contains("--force"), "{err}");
        assert_eq!(std::fs::read(&dest).unwrap(), b"one");
    }

    #[test]
    fn racing_writers_without_overwrite_leave_one_complete_file() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("out.bin");
        let results: Vec<bool> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..4u8)
                .map(|i| {
                    let dest = &dest;
                    s.spawn(move || {
                        write_atomic(dest, false, |w| {
                            w.write_all(&vec![i; 1 << 20])
                                .map_err(|e| Error::io(dest, e))
                        })
                        .is_ok()
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        assert!(results.iter().any(|&ok| ok));
        let bytes = std::fs::read(&dest).unwrap();
        assert_eq!(bytes.len(), 1 << 20);
        assert!(
            bytes.iter().all(|&b| b == bytes[0]),
            "one writer's bytes, whole"
        );
        assert_eq!(leftovers(dir.path()), ["out.bin"]);
    }
}
