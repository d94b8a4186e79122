//! Reading the committed golden CSVs (`testdata/`) by column name, and the median the comparisons use.

use std::collections::BTreeMap;
use std::path::Path;

/// The record of a headed CSV whose leading fields are `key`, as column name → value.
///
/// # Panics
/// When the file cannot be read or no record starts with `key` (a test's golden data is missing).
pub fn csv_record(path: &Path, key: &[&str]) -> BTreeMap<String, f64> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let fields: Vec<&str> = lines
        .map(|l| l.split(',').collect::<Vec<&str>>())
        .find(|f| f.len() >= key.len() && f[..key.len()] == *key)
        .unwrap_or_else(|| panic!("{}: no record {key:?}", path.display()));
    header.iter().zip(&fields).filter_map(|(name, v)| v.parse().ok().map(|v| ((*name).to_string(), v))).collect()
}

/// The upper median (the middle value of an odd count, the upper of the two middle values of an even count).
pub fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}
