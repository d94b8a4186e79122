//! Crash-safe file replacement: temporary file in the same folder, fsync, rename.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{CoreError, Result};
use crate::kill_points;

/// Writes `path` atomically: `write` fills a temporary file beside it, which is flushed, fsynced and renamed over
/// `path`. On any error the temporary file is removed and `path` is left as it was.
pub fn write_atomic(path: &Path, write: impl FnOnce(&mut BufWriter<File>) -> Result<()>) -> Result<()> {
    replace_via_temporary(path, |tmp| {
        let file = File::create(tmp).map_err(|e| CoreError::io(tmp, "create", e))?;
        let mut writer = BufWriter::new(file);
        write(&mut writer)?;
        kill_points::reached(kill_points::ATOMIC_WRITTEN);
        writer.flush().map_err(|e| CoreError::io(tmp, "write", e))?;
        let file = writer.into_inner().map_err(|e| CoreError::io(tmp, "write", e.into_error()))?;
        file.sync_all().map_err(|e| CoreError::io(tmp, "fsync", e))?;
        kill_points::reached(kill_points::ATOMIC_FSYNCED);
        Ok(())
    })
}

/// Writes `path` atomically with a writer that only takes a path (a library's `save(path)`): `write` creates the
/// temporary file, which is then fsynced and renamed over `path`. On any error the temporary file is removed.
pub fn write_atomic_via_path(path: &Path, write: impl FnOnce(&Path) -> std::result::Result<(), String>) -> Result<()> {
    replace_via_temporary(path, |tmp| {
        write(tmp).map_err(|reason| CoreError::io(tmp, "write", std::io::Error::other(reason)))?;
        kill_points::reached(kill_points::ATOMIC_WRITTEN);
        let file = File::open(tmp).map_err(|e| CoreError::io(tmp, "open", e))?;
        file.sync_all().map_err(|e| CoreError::io(tmp, "fsync", e))?;
        kill_points::reached(kill_points::ATOMIC_FSYNCED);
        Ok(())
    })
}

/// Runs `fill` on the temporary path of `path` (it must leave a complete, fsynced file), renames the file over
/// `path` and persists the rename. On any error the temporary file is removed and `path` is left as it was.
fn replace_via_temporary(path: &Path, fill: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = temporary_path(path);
    kill_points::reached(kill_points::ATOMIC_BEGIN);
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
    kill_points::reached(kill_points::ATOMIC_RENAMED);
    Ok(())
}

/// Writes `bytes` to `path` atomically.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, |w| w.write_all(bytes).map_err(|e| CoreError::io(path, "write", e)))
}

/// A file written over a long time (a bag of a whole dive) that appears under its name only when complete: it is
/// written as a temporary file beside the target, and [`commit`](Self::commit) fsyncs it and renames it over the
/// target. Dropped without `commit` (an error, a panic unwinding), the temporary file is removed and the target is
/// left as it was.
#[derive(Debug)]
pub struct AtomicFile {
    writer: Option<BufWriter<File>>,
    tmp: PathBuf,
    path: PathBuf,
}

impl AtomicFile {
    /// Creates the temporary file of `path`.
    pub fn create(path: &Path) -> Result<Self> {
        let tmp = temporary_path(path);
        let file = File::create(&tmp).map_err(|e| CoreError::io(&tmp, "create", e))?;
        Ok(Self { writer: Some(BufWriter::new(file)), tmp, path: path.to_path_buf() })
    }

    /// The target path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Flushes, fsyncs and renames the file over the target.
    pub fn commit(mut self) -> Result<()> {
        let tmp = self.tmp.clone();
        let writer = self.writer.take().ok_or_else(|| CoreError::io(&tmp, "write", closed()))?;
        let file = writer.into_inner().map_err(|e| CoreError::io(&tmp, "write", e.into_error()))?;
        file.sync_all().map_err(|e| CoreError::io(&tmp, "fsync", e))?;
        drop(file);
        replace_via_temporary(&self.path, |_| Ok(()))
    }

    fn writer(&mut self) -> std::io::Result<&mut BufWriter<File>> {
        self.writer.as_mut().ok_or_else(closed)
    }
}

fn closed() -> std::io::Error {
    std::io::Error::other("the file was already committed")
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.writer()?.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.writer()?.flush()
    }
}

impl std::io::Seek for AtomicFile {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.writer()?.seek(pos)
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            // Not committed: best effort, the target keeps its old content.
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// A file that a library writes by path over a long time (a Rerun recording's file sink) and that appears under
/// its name only when complete: the library writes [`temporary`](Self::temporary), hidden beside the target, and
/// [`commit`](Self::commit) fsyncs it and renames it over the target. Dropped without `commit`, the temporary file
/// is removed and the target is left as it was.
#[derive(Debug)]
pub struct AtomicPath {
    tmp: PathBuf,
    path: PathBuf,
    committed: bool,
}

impl AtomicPath {
    /// The temporary path of `path` (nothing is created yet).
    pub fn new(path: &Path) -> Self {
        Self { tmp: temporary_path(path), path: path.to_path_buf(), committed: false }
    }

    /// Where the writer writes.
    pub fn temporary(&self) -> &Path {
        &self.tmp
    }

    /// The target path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Fsyncs the temporary file (the writer must have closed it) and renames it over the target.
    pub fn commit(mut self) -> Result<()> {
        let file = File::open(&self.tmp).map_err(|e| CoreError::io(&self.tmp, "open", e))?;
        file.sync_all().map_err(|e| CoreError::io(&self.tmp, "fsync", e))?;
        drop(file);
        let result = replace_via_temporary(&self.path, |_| Ok(()));
        self.committed = result.is_ok();
        result
    }
}

impl Drop for AtomicPath {
    fn drop(&mut self) {
        if !self.committed {
            // Best effort: the writer may never have created it.
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// The marker between a temporary file's target name and its writer's process id.
const TEMPORARY_MARKER: &str = ".tmp-";

/// `<dir>/.<name>.tmp-<pid>`: hidden, in the same folder (so the rename stays on one file system).
fn temporary_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}{TEMPORARY_MARKER}{}", std::process::id()))
}

/// The writer's process id of a temporary file name `.<name>.tmp-<pid>`, if it is one.
fn temporary_writer(file_name: &str) -> Option<u32> {
    let rest = file_name.strip_prefix('.')?;
    let (name, pid) = rest.rsplit_once(TEMPORARY_MARKER)?;
    if name.is_empty() {
        return None;
    }
    pid.parse().ok()
}

/// Removes the temporary files that killed writers left in `dir` (a run killed during a checkpoint write leaves
/// `.step_*.tmp-<pid>` files of up to 190 MB), and returns them. A file is removed only when its writer's process
/// no longer exists, which is known only where `/proc` lists processes (Linux); elsewhere nothing is removed. A
/// folder that does not exist has none.
pub fn remove_stale_temporaries(dir: &Path) -> Result<Vec<PathBuf>> {
    let proc = Path::new("/proc");
    if !proc.join("self").exists() {
        return Ok(Vec::new());
    }
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(CoreError::io(dir, "list", e)),
    };
    let mut removed = Vec::new();
    for entry in entries.flatten() {
        let Some(pid) = temporary_writer(&entry.file_name().to_string_lossy()) else {
            continue;
        };
        if pid == std::process::id() || proc.join(pid.to_string()).exists() {
            continue;
        }
        let path = entry.path();
        std::fs::remove_file(&path).map_err(|e| CoreError::io(&path, "remove", e))?;
        removed.push(path);
    }
    removed.sort();
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_atomic_file_appears_only_when_committed() {
        let dir = uwdepth_testkit::ScratchDir::new("atomic-file");
        let path = dir.join("a.bin");
        write_bytes_atomic(&path, b"old").unwrap();
        let mut file = AtomicFile::create(&path).unwrap();
        file.write_all(b"new content").unwrap();
        std::io::Seek::seek(&mut file, std::io::SeekFrom::Start(0)).unwrap();
        file.write_all(b"N").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        file.commit().unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"New content");
        let mut dropped = AtomicFile::create(&path).unwrap();
        dropped.write_all(b"lost").unwrap();
        drop(dropped);
        assert_eq!(std::fs::read(&path).unwrap(), b"New content");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary file is left");
    }

    #[test]
    fn an_atomic_path_appears_only_when_committed() {
        let dir = uwdepth_testkit::ScratchDir::new("atomic-path");
        let path = dir.join("a.rrd");
        write_bytes_atomic(&path, b"old").unwrap();
        let target = AtomicPath::new(&path);
        assert_eq!(target.path(), path);
        std::fs::write(target.temporary(), b"new").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        target.commit().unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        let dropped = AtomicPath::new(&path);
        std::fs::write(dropped.temporary(), b"lost").unwrap();
        drop(dropped);
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary file is left");
        let never_written = AtomicPath::new(&dir.join("b.rrd"));
        assert!(never_written.commit().is_err(), "committing a file the writer never made is an error");
    }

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

    #[test]
    fn temporaries_of_dead_writers_are_removed_live_ones_and_other_files_kept() {
        assert_eq!(temporary_writer(".step_000010.safetensors.tmp-4242"), Some(4242));
        assert_eq!(temporary_writer("step.tmp-1"), None);
        assert_eq!(temporary_writer(".tmp-1"), None);
        assert_eq!(temporary_writer(".a.tmp-x"), None);
        let dir = uwdepth_testkit::ScratchDir::new("atomic-stale");
        // Process ids above the kernel's limit (at most 2^22) never exist.
        let dead = dir.join(".step_000010.safetensors.tmp-99999999");
        let ours = dir.join(format!(".state.json.tmp-{}", std::process::id()));
        let kept = dir.join("state.json");
        for p in [&dead, &ours, &kept] {
            std::fs::write(p, b"x").unwrap();
        }
        let removed = remove_stale_temporaries(&dir).unwrap();
        if Path::new("/proc/self").exists() {
            assert_eq!(removed, vec![dead.clone()]);
            assert!(!dead.exists());
        }
        assert!(ours.exists() && kept.exists());
        assert!(remove_stale_temporaries(&dir.join("no-such-folder")).unwrap().is_empty());
    }
}
