//! The files a command reads and the folders it makes: opening an input
//! dataset in the layout the command line names, an output folder that
//! goes again if the command leaves it empty, a written file's size.

use std::path::{Path, PathBuf};

use crate::cli::args::{InputLayout, NonFinite};
use sssfactor::dataset::{FullWindow, Layout, NpyDataset, RowSource, ZeroNonFinite};
use sssfactor::error::{Error, Result, Setting};
use sssfactor::made_dirs::MadeDirs;

/// An output folder a command makes: removed again when the command ends
/// with it still empty (an option refused after it was made leaves nothing
/// behind); a folder that existed before is left as it was.
/// (An interruption removes them too: `sssfactor::made_dirs`.)
pub(crate) struct OutputDir {
    path: PathBuf,
    _made: MadeDirs,
}

impl OutputDir {
    pub fn create(path: &Path) -> Result<Self> {
        let made = MadeDirs::create(path).map_err(|e| Error::io(path, e))?;
        Ok(OutputDir {
            path: path.to_path_buf(),
            _made: made,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

pub(crate) fn file_len(path: &Path) -> Result<u64> {
    std::fs::metadata(path)
        .map(|m| m.len())
        .map_err(|e| Error::io(path, e))
}

/// Opens an input dataset in the layout the command line names, reading
/// non-finite values as zero if asked to.
pub(crate) fn open_input(path: &Path, layout: &InputLayout) -> Result<ZeroNonFinite<'static>> {
    if path.join("capture.json").is_file() {
        return Err(Error::Npy {
            path: path.into(),
            reason: "a capture folder, not a dataset: convert it first \
                     (sssfactor convert DIR -o DATA.npy --kernel K)"
                .into(),
        });
    }
    let source = open_layout(path, layout)?;
    Ok(ZeroNonFinite::new(
        source,
        layout.nonfinite == NonFinite::Zero,
    ))
}

pub(crate) fn open_layout(path: &Path, layout: &InputLayout) -> Result<Box<dyn RowSource>> {
    match (layout.layout, &layout.kernel) {
        (Layout::Offset, None) => Ok(Box::new(NpyDataset::open(path)?)),
        (Layout::Offset, Some(_)) => Err(Error::Option {
            option: Setting::Kernel,
            reason: "applies to --layout full only (an offset dataset has its kernel in its shape)"
                .into(),
        }),
        (Layout::Full, None) => Err(Error::Option {
            option: Setting::Kernel,
            reason: "--layout full needs the window to cut, e.g. --kernel 31".into(),
        }),
        (Layout::Full, Some(kernel)) => Ok(Box::new(FullWindow::new(
            NpyDataset::open_layout(path, Layout::Full)?,
            *kernel,
        )?)),
    }
}
