//! Output files written so that a reader never sees half of one: every JSON, SVG,
//! calibration and recording goes to a temporary sibling first and is renamed into
//! place when complete. Temporaries of writes in progress are registered, so that an
//! interrupted run (SIGINT, SIGTERM) removes them on its way out, and output paths can be
//! checked before the work that fills them starts.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

/// Temporary files of writes in progress, removed by [`remove_live_temporaries`].
static LIVE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn live() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    LIVE.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Forget a temporary that was renamed into place or removed.
pub fn settle_temporary(tmp: &Path) {
    live().retain(|p| p != tmp);
}

/// Remove every temporary of a write still in progress (the signal handler's work);
/// returns how many were removed.
pub fn remove_live_temporaries() -> usize {
    let paths = std::mem::take(&mut *live());
    paths
        .iter()
        .filter(|p| std::fs::remove_file(p).is_ok())
        .count()
}

/// On SIGINT or SIGTERM: remove the temporaries of unfinished writes and exit with 130,
/// leaving every output already in place untouched. Installed once by the command line.
pub fn remove_temporaries_on_interrupt() {
    let _ = ctrlc::set_handler(|| {
        remove_live_temporaries();
        std::process::exit(130);
    });
}

/// Check before any work that `path` can be written: its folder is created and a
/// temporary sibling can be created there (and is removed again).
pub fn check_writable(path: &Path) -> Result<(), WriteError> {
    create_parent(path)?;
    let tmp = temp_sibling(path);
    let probe = std::fs::File::create(&tmp);
    let _ = std::fs::remove_file(&tmp);
    settle_temporary(&tmp);
    probe.map(drop).map_err(|source| WriteError::Write {
        path: path.to_owned(),
        source,
    })
}

/// Check before any work that files can be written into the folder `dir`.
pub fn check_folder_writable(dir: &Path) -> Result<(), WriteError> {
    std::fs::create_dir_all(dir).map_err(|source| WriteError::Folder {
        path: dir.to_owned(),
        source,
    })?;
    check_writable(&dir.join(".dahm-write-check"))
}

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
    let tmp = PathBuf::from(tmp);
    live().push(tmp.clone());
    tmp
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
    let renamed = std::fs::rename(tmp, path).map_err(|source| {
        let _ = std::fs::remove_file(tmp);
        WriteError::Rename {
            path: path.to_owned(),
            source,
        }
    });
    settle_temporary(tmp);
    renamed
}

/// Write `contents` to `path` through a temporary sibling.
pub fn write_atomic(path: &Path, contents: &[u8]) -> Result<(), WriteError> {
    create_parent(path)?;
    let tmp = temp_sibling(path);
    std::fs::write(&tmp, contents).map_err(|source| {
        let _ = std::fs::remove_file(&tmp);
        settle_temporary(&tmp);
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
