//! Every file the program reads is opened here.
//!
//! * **Regular files only.** What a path names is looked at (following
//!   symlinks) before it is opened, and again on the open handle: a
//!   directory, character or block device, FIFO or socket is refused by
//!   name. `/dev/zero` given as a dataset, or a `capture.json` that is a
//!   symlink to it, never reaches a reader that would fill memory from it;
//!   a FIFO is opened non-blocking, so a race that swaps one in cannot hang
//!   the open.
//! * **Bounded reads.** A file read whole ([`read`]) has a limit the caller
//!   states (a manifest, a scene, a model within the memory budget); a
//!   larger file is refused before its bytes are read, and a file that
//!   grows while read is refused too.
//! * **Inputs are never outputs.** Every file opened here is recorded by
//!   identity (device and inode, so a symlink, a hard link or another
//!   spelling of the path is the same file), and [`crate::output`] refuses
//!   to replace a recorded file, `--force` or not. A caller can record its
//!   inputs before opening them ([`record`]), so that the check also holds
//!   for outputs checked before the inputs are read. This set is the one
//!   piece of process-wide state the library keeps; it only ever refuses a
//!   write.

use std::collections::HashMap;
use std::fs::{File, Metadata};
use std::io::Read;
use std::os::unix::fs::{FileTypeExt, MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use crate::error::{Error, Result};

/// The most a text input read whole may hold (a capture manifest, a
/// scene): 64 MiB, about ten times the manifest of a 256 x 256-light capture.
pub const TEXT_LIMIT: u64 = 64 << 20;

/// The most a scene file (TOML) may hold: 1 MiB. A TOML document is
/// parsed whole into a tree about a hundred times its text (a 1 MiB scene
/// of empty arrays peaks near 120 MB), so the limit of other text would
/// let 60 MB of `[]` reach 5 GB; a scene of the most lights a scene may
/// have ([`crate::render::scene::MAX_LIGHTS`]) is about 20 KB.
pub const SCENE_LIMIT: u64 = 1 << 20;

/// The files read so far: (device, inode) and the path they were read as.
static READ: Mutex<Option<HashMap<(u64, u64), PathBuf>>> = Mutex::new(None);

/// Opens an input file for reading (see the module docs) and records it.
pub fn open(path: &Path) -> Result<File> {
    let file = open_unrecorded(path)?;
    let meta = file.metadata().map_err(|e| Error::io(path, e))?;
    remember(&meta, path);
    Ok(file)
}

/// [`open`] without recording the file: for a file the caller itself
/// rewrites (a checkpoint is read, then replaced by the run it resumes).
pub fn open_unrecorded(path: &Path) -> Result<File> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    regular(path, &meta)?;
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(|e| Error::io(path, e))?;
    // what was opened, not what the path named a moment before
    let meta = file.metadata().map_err(|e| Error::io(path, e))?;
    regular(path, &meta)?;
    Ok(file)
}

/// Reads a whole input file of at most `limit` bytes; `what` says what
/// the file was meant to be, in the error for a larger one.
pub fn read(path: &Path, limit: u64, what: &str) -> Result<Vec<u8>> {
    read_from(open(path)?, path, limit, what)
}

/// [`read`] without recording the file (see [`open_unrecorded`]).
pub fn read_unrecorded(path: &Path, limit: u64, what: &str) -> Result<Vec<u8>> {
    read_from(open_unrecorded(path)?, path, limit, what)
}

/// [`read`] of a UTF-8 text file.
pub fn read_to_string(path: &Path, limit: u64, what: &str) -> Result<String> {
    String::from_utf8(read(path, limit, what)?).map_err(|e| {
        Error::io(
            path,
            std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!(
                    "not a text file (invalid UTF-8 at byte {}): expected {what}",
                    e.utf8_error().valid_up_to()
                ),
            ),
        )
    })
}

fn read_from(file: File, path: &Path, limit: u64, what: &str) -> Result<Vec<u8>> {
    let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let too_big = |len: u64| {
        Error::io(
            path,
            std::io::Error::new(
                std::io::ErrorKind::FileTooLarge,
                format!(
                    "{} is more than {} allows for {what}",
                    crate::budget::human(len),
                    crate::budget::human(limit)
                ),
            ),
        )
    };
    if len > limit {
        return Err(too_big(len));
    }
    let mut bytes = Vec::with_capacity(len as usize);
    file.take(limit.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > limit {
        return Err(too_big(bytes.len() as u64));
    }
    Ok(bytes)
}

/// Records `path` as an input before it is opened (nothing if it does
/// not exist yet, or is a folder: a folder's files are recorded as they
/// are opened).
pub fn record(path: &Path) {
    if let Ok(meta) = std::fs::metadata(path)
        && meta.is_file()
    {
        remember(&meta, path);
    }
}

/// The input that `path` is the same file as, if it is one. An entry
/// whose path no longer names the file it was read as (deleted, or
/// replaced) is stale and dropped: its inode may have been reused by a new
/// file (a long-running process, such as a test harness, reads and
/// deletes many files).
pub fn recorded_as(path: &Path) -> Option<PathBuf> {
    let meta = std::fs::metadata(path).ok()?;
    let key = (meta.dev(), meta.ino());
    let mut read = READ.lock().unwrap_or_else(|e| e.into_inner());
    let map = read.as_mut()?;
    let input = map.get(&key)?.clone();
    if std::fs::metadata(&input).is_ok_and(|m| (m.dev(), m.ino()) == key) {
        Some(input)
    } else {
        map.remove(&key);
        None
    }
}

/// A recorded input inside the folder `dir` (which a command is about to
/// replace as a whole), if there is one.
pub fn recorded_under(dir: &Path) -> Option<PathBuf> {
    let dir = std::fs::canonicalize(dir).ok()?;
    let read = READ.lock().unwrap_or_else(|e| e.into_inner());
    read.as_ref()?
        .values()
        .find(|p| std::fs::canonicalize(p).is_ok_and(|r| r.starts_with(&dir)))
        .cloned()
}

fn remember(meta: &Metadata, path: &Path) {
    let mut read = READ.lock().unwrap_or_else(|e| e.into_inner());
    read.get_or_insert_with(HashMap::new)
        .entry((meta.dev(), meta.ino()))
        .or_insert_with(|| path.to_path_buf());
}

/// Refuses what is not a regular file, saying what it is.
fn regular(path: &Path, meta: &Metadata) -> Result<()> {
    let t = meta.file_type();
    if t.is_file() {
        return Ok(());
    }
    let reason = if t.is_dir() && path.join("capture.json").is_file() {
        "is a capture folder, where a file was wanted: convert it into a dataset \
         first (sssfactor convert DIR -o DATA.npy --kernel K)"
            .to_string()
    } else {
        format!(
            "is {}, not a regular file: sssfactor reads inputs only from files",
            kind(t)
        )
    };
    Err(Error::io(
        path,
        std::io::Error::new(std::io::ErrorKind::InvalidInput, reason),
    ))
}

/// An input error's reason without its path, for callers that name the
/// file themselves ("missing (no such file)" for a file that is not there).
pub fn reason(e: &Error) -> String {
    match e {
        Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            "missing (no such file)".into()
        }
        Error::Io { source, .. } => source.to_string(),
        other => other.to_string(),
    }
}

/// What a path names, in words ("a directory", "a regular file", "missing"),
/// for messages that say what a command was given.
pub fn describe(path: &Path) -> &'static str {
    std::fs::metadata(path).map_or("missing", |m| kind(m.file_type()))
}

/// A file type in words.
fn kind(t: std::fs::FileType) -> &'static str {
    if t.is_file() {
        "a regular file"
    } else if t.is_dir() {
        "a directory"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_fifo() {
        "a FIFO (named pipe)"
    } else if t.is_socket() {
        "a socket"
    } else {
        "not a regular file"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_fifos_and_folders_are_refused_by_name() {
        for (path, kind) in [
            ("/dev/zero", "a character device"),
            ("/dev/urandom", "a character device"),
            ("/", "a directory"),
        ] {
            let err = read(Path::new(path), 1 << 20, "a test")
                .unwrap_err()
                .to_string();
            assert!(err.contains(path) && err.contains(kind), "{err}");
        }
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("pipe");
        let c = std::ffi::CString::new(fifo.as_os_str().as_encoded_bytes()).unwrap();
        #[allow(unsafe_code)]
        // SAFETY: a valid NUL-terminated path; mkfifo only creates a node
        let made = unsafe { libc::mkfifo(c.as_ptr(), 0o600) };
        assert_eq!(made, 0);
        let err = open(&fifo).unwrap_err().to_string();
        assert!(err.contains("FIFO"), "{err}");
        let link = dir.path().join("zero.npy");
        std::os::unix::fs::symlink("/dev/zero", &link).unwrap();
        let err = open(&link).unwrap_err().to_string();
        assert!(
            err.contains("zero.npy") && err.contains("character device"),
            "{err}"
        );
    }

    #[test]
    fn reads_are_bounded_and_inputs_recorded_by_identity() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("a.txt");
        std::fs::write(&file, vec![b'x'; 100]).unwrap();
        let err = read(&file, 99, "a scene").unwrap_err().to_string();
        assert!(err.contains("a.txt") && err.contains("a scene"), "{err}");
        assert_eq!(read(&file, 100, "a scene").unwrap().len(), 100);
        let link = dir.path().join("b.txt");
        std::os::unix::fs::symlink(&file, &link).unwrap();
        let hard = dir.path().join("c.txt");
        std::fs::hard_link(&file, &hard).unwrap();
        assert_eq!(recorded_as(&link).as_deref(), Some(file.as_path()));
        assert_eq!(recorded_as(&hard).as_deref(), Some(file.as_path()));
        let other = dir.path().join("d.txt");
        std::fs::write(&other, b"y").unwrap();
        assert_eq!(recorded_as(&other), None);
        // an entry whose path no longer names its file is stale (once
        // deleted, an inode may be reused by a new file): here the inode
        // lives on under another name, which the entry no longer claims
        let gone = dir.path().join("e.txt");
        std::fs::write(&gone, b"z").unwrap();
        read(&gone, 10, "a test").unwrap();
        assert!(recorded_as(&gone).is_some());
        let moved = dir.path().join("f.txt");
        std::fs::rename(&gone, &moved).unwrap();
        assert_eq!(recorded_as(&moved), None);
    }
}
