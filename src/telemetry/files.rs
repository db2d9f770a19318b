//! Output files written so that a reader never sees half of one: every JSON, SVG,
//! calibration and recording goes to a temporary sibling first and is renamed into
//! place when complete.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// An output that could not be written; one line naming the path.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error("{}: cannot create folder: {source}", path.display())]
    Folder {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: cannot write: {source}", path.display())]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: cannot rename into place: {source}", path.display())]
    Rename {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: cannot encode JSON: {source}", path.display())]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
}

/// The temporary sibling `path` is written as before it is renamed: unique per process and
/// write (`x.json.<pid>.<n>.tmp`), so two runs writing one path never share a temporary
/// file; the last to finish wins with a complete file.
pub fn temp_sibling(path: &Path) -> PathBuf {
    static WRITES: AtomicU64 = AtomicU64::new(0);
    let n = WRITES.fetch_add(1, Ordering::Relaxed);
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".{}.{n}.tmp", std::process::id()));
    PathBuf::from(tmp)
}

/// Create the folder `path` goes into.
pub fn create_parent(path: &Path) -> Result<(), WriteError> {
    match path.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(dir) => std::fs::create_dir_all(dir).map_err(|source| WriteError::Folder {
            path: dir.to_owned(),
            source,
        }),
        None => Ok(()),
    }
}

/// Move a complete temporary file into place (removing it if that fails).
pub fn rename_into_place(tmp: &Path, path: &Path) -> Result<(), WriteError> {
    std::fs::rename(tmp, path).map_err(|source| {
        let _ = std::fs::remove_file(tmp);
        WriteError::Rename {
            path: path.to_owned(),
            source,
        }
    })
}

/// Write `contents` to `path` through a temporary sibling.
pub fn write_atomic(path: &Path, contents: &[u8]) -> Result<(), WriteError> {
    create_parent(path)?;
    let tmp = temp_sibling(path);
    std::fs::write(&tmp, contents).map_err(|source| {
        let _ = std::fs::remove_file(&tmp);
        WriteError::Write {
            path: tmp.clone(),
            source,
        }
    })?;
    rename_into_place(&tmp, path)
}

/// Write `value` as pretty JSON to `path` through a temporary sibling.
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), WriteError> {
    let text = serde_json::to_string_pretty(value).map_err(|source| WriteError::Json {
        path: path.to_owned(),
        source,
    })?;
    write_atomic(path, text.as_bytes())
}
