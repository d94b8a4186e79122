//! Scratch folders for tests that write files: unique per process and call, removed when dropped, so test runs
//! leave nothing behind in the temporary folder (set `UWDEPTH_KEEP_SCRATCH` to keep them for a look).

use std::ops::Deref;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Scratch folders made so far by this process (part of each name, so equal names never share a folder).
static MADE: AtomicUsize = AtomicUsize::new(0);

/// A fresh, empty folder `uwdepth-<name>-<pid>-<n>` under the temporary folder, removed with its contents on drop.
#[derive(Debug)]
pub struct ScratchDir {
    path: PathBuf,
}

impl ScratchDir {
    /// Creates the folder.
    pub fn new(name: &str) -> Self {
        let n = MADE.fetch_add(1, Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!("uwdepth-{name}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).unwrap_or_else(|e| panic!("creating {}: {e}", path.display()));
        Self { path }
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Deref for ScratchDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.path
    }
}

impl AsRef<Path> for ScratchDir {
    fn as_ref(&self) -> &Path {
        &self.path
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        if std::env::var_os("UWDEPTH_KEEP_SCRATCH").is_none() {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// A path `name` inside a scratch folder of its own (the file is not created), removed on drop.
#[derive(Debug)]
pub struct ScratchFile {
    path: PathBuf,
    _dir: ScratchDir,
}

impl ScratchFile {
    /// A fresh folder named after the file, and the file's path in it.
    pub fn new(name: &str) -> Self {
        let dir = ScratchDir::new(&name.replace(['.', '/'], "-"));
        Self { path: dir.join(name), _dir: dir }
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Deref for ScratchFile {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.path
    }
}

impl AsRef<Path> for ScratchFile {
    fn as_ref(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scratch_folders_are_distinct_and_removed_on_drop() {
        let a = ScratchDir::new("t");
        let b = ScratchDir::new("t");
        assert_ne!(a.path(), b.path());
        std::fs::write(a.join("x.txt"), b"x").unwrap();
        let file = ScratchFile::new("y.csv");
        std::fs::write(&file, b"y").unwrap();
        let (kept_a, kept_file) = (a.to_path_buf(), file.to_path_buf());
        drop(a);
        drop(file);
        if std::env::var_os("UWDEPTH_KEEP_SCRATCH").is_none() {
            assert!(!kept_a.exists() && !kept_file.exists());
        }
        assert!(b.exists());
    }
}
