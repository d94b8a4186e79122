//! Crash-safe file replacement: temporary file in the same folder, fsync, rename.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{CoreError, Result};

/// Writes `path` atomically: `write` fills a temporary file beside it, which is flushed, fsynced and renamed over
/// `path`. On any error the temporary file is removed and `path` is left as it was.
pub fn write_atomic(path: &Path, write: impl FnOnce(&mut BufWriter<File>) -> Result<()>) -> Result<()> {
    replace_via_temporary(path, |tmp| {
        let file = File::create(tmp).map_err(|e| CoreError::io(tmp, "create", e))?;
        let mut writer = BufWriter::new(file);
        write(&mut writer)?;
        writer.flush().map_err(|e| CoreError::io(tmp, "write", e))?;
        let file = writer.into_inner().map_err(|e| CoreError::io(tmp, "write", e.into_error()))?;
        file.sync_all().map_err(|e| CoreError::io(tmp, "fsync", e))
    })
}

/// Writes `path` atomically with a writer that only takes a path (a library's `save(path)`): `write` creates the
/// temporary file, which is then fsynced and renamed over `path`. On any error the temporary file is removed.
pub fn write_atomic_via_path(path: &Path, write: impl FnOnce(&Path) -> std::result::Result<(), String>) -> Result<()> {
    replace_via_temporary(path, |tmp| {
        write(tmp).map_err(|reason| CoreError::io(tmp, "write", std::io::Error::other(reason)))?;
        let file = File::open(tmp).map_err(|e| CoreError::io(tmp, "open", e))?;
        file.sync_all().map_err(|e| CoreError::io(tmp, "fsync", e))
    })
}

/// Runs `fill` on the temporary path of `path` (it must leave a complete, fsynced file), renames the file over
/// `path` and persists the rename. On any error the temporary file is removed and `path` is left as it was.
fn replace_via_temporary(path: &Path, fill: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = temporary_path(path);
    let result = fill(&tmp).and_then(|()| std::fs::rename(&tmp, path).map_err(|e| CoreError::io(path, "rename", e)));
    if result.is_err() {
        // Best effort: the temporary file may not exist if creating it failed.
        let _ = std::fs::remove_file(&tmp);
        return result;
    }
    // Persist the rename itself; some file systems do not support fsync on directories, so this is best effort.
    if let Some(Ok(d)) = path.parent().filter(|d| !d.as_os_str().is_empty()).map(File::open) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, |w| w.write_all(bytes).map_err(|e| CoreError::io(path, "write", e)))
}

/// `<dir>/.<name>.tmp-<pid>`: hidden, in the same folder (so the rename stays on one file system).
fn temporary_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_write_keeps_the_old_file_and_leaves_no_temporary() {
        let dir = uwdepth_testkit::ScratchDir::new("atomic");
        let path = dir.join("a.txt");
        write_bytes_atomic(&path, b"old").unwrap();
        let err = write_atomic(&path, |w| {
            w.write_all(b"partial").unwrap();
            Err(CoreError::Empty { path: path.clone() })
        });
        assert!(err.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
    }
}
