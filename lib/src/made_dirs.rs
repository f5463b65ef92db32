//! Folders a command made for its outputs: removed again, innermost first,
//! if they are still empty when it ends, on an error or an interruption
//! alike, so that a command that wrote nothing leaves nothing behind. A
//! folder that existed before is never touched.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Every folder made by a live [`MadeDirs`], outermost first per owner.
static MADE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// The folders one `create` made (outermost first), registered while it
/// lives so that a signal handler can remove them ([`remove_empty`]).
pub struct MadeDirs(Vec<PathBuf>);

impl MadeDirs {
    /// Creates `path` and the parents it lacks, remembering which.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let mut made = Vec::new();
        let mut p = Some(path);
        while let Some(dir) = p.filter(|d| !d.as_os_str().is_empty() && !d.exists()) {
            made.push(dir.to_path_buf());
            p = dir.parent();
        }
        made.reverse();
        std::fs::create_dir_all(path)?;
        MADE.lock()
            .unwrap_or_else(|e| e.into_inner())
            .extend(made.iter().cloned());
        Ok(MadeDirs(made))
    }
}

impl Drop for MadeDirs {
    fn drop(&mut self) {
        let mut live = MADE.lock().unwrap_or_else(|e| e.into_inner());
        live.retain(|p| !self.0.contains(p));
        drop(live);
        remove_innermost_first(&self.0);
    }
}

/// Removes every registered folder that is empty: what a signal handler
/// calls (through [`crate::output::remove_in_flight`]) before it ends the
/// process, after the writes in flight are gone.
pub fn remove_empty() {
    let live = std::mem::take(&mut *MADE.lock().unwrap_or_else(|e| e.into_inner()));
    remove_innermost_first(&live);
}

fn remove_innermost_first(dirs: &[PathBuf]) {
    // remove_dir refuses a folder that is not empty, and so its parents
    for dir in dirs.iter().rev() {
        let _ = std::fs::remove_dir(dir);
    }
}
