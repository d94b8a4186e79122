//! Fuzzing the index CSV reader (and the missing-file check on what it returns): mutated index files and random
//! bytes give `Ok` or a typed error, never a panic or a hang (uwdepth_testkit::fuzz).
#![allow(clippy::unwrap_used)]

use uwdepth_data::index::read_index_csv;
use uwdepth_testkit::examples_dir;
use uwdepth_testkit::fuzz::fuzz_file_parser;

/// Inputs (the README's reliability table quotes this count).
const INPUTS: usize = 20_000;

#[test]
fn index_csvs() {
    let seeds = vec![
        std::fs::read(examples_dir().join("dataset.csv")).unwrap(),
        b"\xef\xbb\xbfimgs/a.png,,\r\nimgs/b.png,depth/b.tif,\r\n".to_vec(),
    ];
    let report = fuzz_file_parser("index-csv", &seeds, "csv", INPUTS, 4, |path| {
        let index = read_index_csv(path)?;
        // The named files do not exist here: the checks must report that, not panic.
        assert!(index.check_files_exist().is_err());
        let _ = index.check_unique_stems();
        Ok::<(), uwdepth_data::DataError>(())
    });
    assert!(report.accepted > 0 && report.refused > 0, "{report:?}");
}
