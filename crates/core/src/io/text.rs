//! Lines of the text files users give (prior CSVs, index CSVs, TUM trajectories), whatever wrote them: `\n`,
//! `\r\n` and old-Mac `\r` line ends are all line ends, and a UTF-8 byte-order mark before the first line is
//! dropped (spreadsheet programs write one; it used to end up in the first path or column name).

/// The UTF-8 byte-order mark.
const BYTE_ORDER_MARK: char = '\u{feff}';

/// The lines of `text` with their 1-based numbers, without their line ends. Like [`str::lines`], a final line
/// end does not start another (empty) line.
pub fn numbered_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    let text = text.strip_prefix(BYTE_ORDER_MARK).unwrap_or(text);
    Lines { rest: text }.enumerate().map(|(i, line)| (i + 1, line))
}

struct Lines<'a> {
    rest: &'a str,
}

impl<'a> Iterator for Lines<'a> {
    type Item = &'a str;

    fn next(&mut self) -> Option<&'a str> {
        if self.rest.is_empty() {
            return None;
        }
        let Some(end) = self.rest.find(['\n', '\r']) else {
            return Some(std::mem::take(&mut self.rest));
        };
        let line = &self.rest[..end];
        let terminator = if self.rest[end..].starts_with("\r\n") { 2 } else { 1 };
        self.rest = &self.rest[end + terminator..];
        Some(line)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines(text: &str) -> Vec<(usize, &str)> {
        numbered_lines(text).collect()
    }

    #[test]
    fn every_line_end_convention_splits_the_same() {
        let want = vec![(1, "a,b"), (2, ""), (3, "c")];
        assert_eq!(lines("a,b\n\nc\n"), want);
        assert_eq!(lines("a,b\r\n\r\nc\r\n"), want);
        assert_eq!(lines("a,b\r\rc\r"), want);
        assert_eq!(lines("a,b\n\r\nc"), want);
    }

    #[test]
    fn a_byte_order_mark_is_dropped_and_empty_text_has_no_line() {
        assert_eq!(lines("\u{feff}row,column\n1,2"), vec![(1, "row,column"), (2, "1,2")]);
        assert!(lines("").is_empty());
        assert_eq!(lines("\n"), vec![(1, "")]);
        assert_eq!(lines("x"), vec![(1, "x")]);
    }
}
