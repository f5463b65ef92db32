//! Files appear complete or not at all.
//!
//! Every file the program writes goes to a temporary file in the destination
//! directory, is flushed and fsynced, then renamed over the destination; the
//! directory is fsynced so the rename survives a crash. A failure at any step
//! removes the temporary file and leaves the destination as it was. Without
//! `overwrite`, an existing destination is refused (checked up front, and
//! again atomically at the rename), so two runs racing for one output never
//! interleave bytes: one wins, the other gets an error.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Refuses early if `path` exists and may not be overwritten, or if its
/// directory does not exist.
pub fn check_destination(path: &Path, overwrite: bool) -> Result<()> {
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

/// Writes `path` through `fill`, atomically (see the module docs).
pub fn write_atomic(
    path: &Path,
    overwrite: bool,
    fill: impl FnOnce(&mut dyn Write) -> Result<()>,
) -> Result<()> {
    check_destination(path, overwrite)?;
    let dir = parent_dir(path);
    let tmp = tempfile::Builder::new()
        .prefix(&format!(
            ".{}.",
            path.file_name()
                .map(|n| n.to_string_lossy())
                .unwrap_or_default()
        ))
        .suffix(".tmp")
        .permissions(std::os::unix::fs::PermissionsExt::from_mode(0o644))
        .tempfile_in(&dir)
        .map_err(|e| Error::io(&dir, e))?;
    let mut writer = BufWriter::with_capacity(1 << 20, tmp);
    fill(&mut writer)?;
    let tmp = writer
        .into_inner()
        .map_err(|e| Error::io(path, e.into_error()))?;
    tmp.as_file().sync_all().map_err(|e| Error::io(path, e))?;
    if overwrite {
        tmp.persist(path).map_err(|e| Error::io(path, e.error))?;
    } else {
        tmp.persist_noclobber(path)
            .map_err(|e| Error::io(path, e.error))?;
    }
    if let Ok(d) = std::fs::File::open(&dir) {
        let _ = d.sync_all();
    }
    Ok(())
}
