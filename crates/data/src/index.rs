//! Index CSVs: one sample per line, `rgb,depth,features`, no header (spec §2.1).

use std::collections::HashMap;
use std::collections::hash_map::Entry;
use std::path::{Path, PathBuf};

use crate::DataError;

/// The files of one sample.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SampleFiles {
    /// RGB image (TIFF, PNG or JPEG).
    pub rgb: PathBuf,
    /// Ground-truth depth (float32 TIFF m, 16-bit PNG mm or `.npy` m), if any.
    pub depth: Option<PathBuf>,
    /// Sparse-prior CSV, if any.
    pub features: Option<PathBuf>,
}

impl SampleFiles {
    /// The sample's name: the RGB file stem (`0000` for `rgb/0000.tiff`).
    pub fn stem(&self) -> String {
        self.rgb.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
    }

    fn paths(&self) -> impl Iterator<Item = &PathBuf> {
        std::iter::once(&self.rgb).chain(self.depth.iter()).chain(self.features.iter())
    }
}

/// An ordered list of samples and where it came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DatasetIndex {
    /// Display name of the source (index file or dataset root).
    pub source_name: String,
    /// The samples in order.
    pub samples: Vec<SampleFiles>,
}

impl DatasetIndex {
    /// Fails when two samples share a file stem: per-frame outputs are named by stem (`<stem>_depth.tif`), so the
    /// later one would overwrite the earlier one's (two `uwdepth synth` sequences both start at `frame_000000`; a
    /// folder may hold `0000.png` and `0000.tiff`). Every clash is listed.
    pub fn check_unique_stems(&self) -> Result<(), DataError> {
        check_unique_names(&self.source_name, self.samples.iter().map(|s| (s.stem(), s.rgb.as_path())))
    }

    /// Fails with every missing file listed at once.
    pub fn check_files_exist(&self) -> Result<(), DataError> {
        let missing: Vec<PathBuf> =
            self.samples.iter().flat_map(SampleFiles::paths).filter(|p| !p.is_file()).cloned().collect();
        if missing.is_empty() {
            Ok(())
        } else {
            Err(DataError::MissingFiles { source_name: self.source_name.clone(), missing })
        }
    }
}

/// Fails with [`DataError::NameClash`] when two `(output name, input)` pairs share a name, listing every clash.
pub fn check_unique_names<'a>(
    source_name: &str,
    items: impl IntoIterator<Item = (String, &'a Path)>,
) -> Result<(), DataError> {
    let mut first: HashMap<String, &Path> = HashMap::new();
    let mut clashes = Vec::new();
    for (name, input) in items {
        match first.entry(name) {
            Entry::Occupied(e) => clashes.push((e.key().clone(), e.get().to_path_buf(), input.to_path_buf())),
            Entry::Vacant(e) => {
                e.insert(input);
            }
        }
    }
    if clashes.is_empty() { Ok(()) } else { Err(DataError::NameClash { source_name: source_name.into(), clashes }) }
}

/// Reads an index CSV. Each non-blank line is `rgb,depth,features`; paths are relative to the CSV's folder
/// unless absolute. Fields may be empty for a missing depth or prior file (`img.png,,feat.csv`); the RGB is
/// required. A line with another number of fields is an error with its line number.
pub fn read_index_csv(path: &Path) -> Result<DatasetIndex, DataError> {
    let text =
        std::fs::read_to_string(path).map_err(|e| DataError::Core(uwdepth_core::CoreError::io(path, "read", e)))?;
    let base = path.parent().unwrap_or(Path::new(""));
    let resolve = |field: &str| {
        let p = Path::new(field);
        if p.is_absolute() { p.to_path_buf() } else { base.join(p) }
    };
    let mut samples = Vec::new();
    for (line_no, line) in uwdepth_core::io::text::numbered_lines(&text) {
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let err = |reason: String| DataError::Index { path: path.to_path_buf(), line: line_no, reason };
        let [rgb, depth, features] = fields[..] else {
            return Err(err(format!("{} fields, expected 3 (rgb,depth,features)", fields.len())));
        };
        if rgb.is_empty() {
            return Err(err("empty rgb path".into()));
        }
        let optional = |f: &str| (!f.is_empty()).then(|| resolve(f));
        samples.push(SampleFiles { rgb: resolve(rgb), depth: optional(depth), features: optional(features) });
    }
    if samples.is_empty() {
        return Err(DataError::Empty { source_name: path.display().to_string(), reason: "no lines".into() });
    }
    Ok(DatasetIndex { source_name: path.display().to_string(), samples })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str) -> uwdepth_testkit::ScratchFile {
        let p = uwdepth_testkit::ScratchFile::new(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn relative_and_absolute_paths() {
        let p = write("a.csv", "rgb/0.tiff,depth/0.tif,features/0.csv\n/abs/1.png,,\n\n");
        let idx = read_index_csv(&p).unwrap();
        let base = p.parent().unwrap();
        assert_eq!(idx.samples[0].rgb, base.join("rgb/0.tiff"));
        assert_eq!(idx.samples[0].features, Some(base.join("features/0.csv")));
        assert_eq!(idx.samples[1], SampleFiles { rgb: "/abs/1.png".into(), depth: None, features: None });
        assert_eq!(idx.samples[0].stem(), "0");
    }

    #[test]
    fn malformed_lines_name_the_line() {
        let p = write("b.csv", "a,b,c\na,b\n");
        let err = read_index_csv(&p).unwrap_err().to_string();
        assert!(err.contains("b.csv: line 2") && err.contains("2 fields"), "{err}");
        assert!(matches!(read_index_csv(&write("c.csv", "\n")), Err(DataError::Empty { .. })));
    }

    #[test]
    fn carriage_return_lines_and_a_byte_order_mark_are_read() {
        // A CR-only file used to be one line with three fields and more; a BOM ended up in the first path.
        let p = write("e.csv", "\u{feff}rgb/0.tiff,,\rrgb/1.tiff,,\r");
        let idx = read_index_csv(&p).unwrap();
        let base = p.parent().unwrap();
        assert_eq!(idx.samples.len(), 2);
        assert_eq!(idx.samples[0].rgb, base.join("rgb/0.tiff"));
        assert_eq!(idx.samples[1].stem(), "1");
        let err = read_index_csv(&write("f.csv", "a,,\r\nb,c\r\n")).unwrap_err().to_string();
        assert!(err.contains("line 2"), "{err}");
    }

    #[test]
    fn samples_sharing_a_stem_are_all_named() {
        let p = write("g.csv", "seq_a/0000.png,,\nseq_b/0000.png,,\nseq_b/0001.png,,\nseq_a/0001.tiff,,\n");
        let err = read_index_csv(&p).unwrap().check_unique_stems().unwrap_err();
        let DataError::NameClash { clashes, .. } = &err else { panic!("{err}") };
        assert_eq!(clashes.len(), 2);
        let text = err.to_string();
        assert!(text.contains("2 output name(s)") && text.contains("seq_a/0001.tiff"), "{text}");
        let unique = write("h.csv", "seq_a/0000.png,,\nseq_a/0001.png,,\n");
        read_index_csv(&unique).unwrap().check_unique_stems().unwrap();
    }

    #[test]
    fn every_missing_file_is_reported() {
        let p = write("d.csv", "x1.tiff,x1.tif,x1.csv\nx2.tiff,,\n");
        let err = read_index_csv(&p).unwrap().check_files_exist().unwrap_err();
        let DataError::MissingFiles { missing, .. } = &err else { panic!("{err}") };
        assert_eq!(missing.len(), 4);
        assert!(err.to_string().contains("4 file(s) missing"));
        assert!(err.to_string().contains("x2.tiff (no such file)"), "{err}");
        // A folder and a symlink loop are named as what they are, not as missing.
        let dir = uwdepth_testkit::ScratchDir::new("index-not-files");
        std::fs::create_dir(dir.join("folder.tiff")).unwrap();
        #[cfg(unix)]
        std::os::unix::fs::symlink(dir.join("loop.tiff"), dir.join("loop.tiff")).unwrap();
        std::fs::write(dir.join("i.csv"), "folder.tiff,,\nloop.tiff,,\n").unwrap();
        let err = read_index_csv(&dir.join("i.csv")).unwrap().check_files_exist().unwrap_err().to_string();
        assert!(err.contains("folder.tiff (a folder, not a file)"), "{err}");
        #[cfg(unix)]
        assert!(err.contains("loop.tiff (cannot be read:"), "{err}");
    }
}
