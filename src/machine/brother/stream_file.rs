//! Reading `needles.jsonl` for the driver: a header line, then one pass per line.
// TODO(lead): switch to `NeedleStream::from_jsonl` once the machine branch lands; this reader
// only exists so the driver and its tests do not wait for it.

use std::path::Path;

use super::error::DriverError;
use crate::machine::stream::{NeedleStream, Pass, StreamHeader};

/// Parses the text of a `needles.jsonl` file (`path` is for error messages).
pub fn parse_needle_stream(text: &str, path: &Path) -> Result<NeedleStream, DriverError> {
    let err = |line: usize, reason: String| DriverError::StreamFile {
        path: path.to_path_buf(),
        line,
        reason,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, first) = lines
        .next()
        .ok_or_else(|| err(1, "the file is empty".into()))?;
    let header: StreamHeader =
        serde_json::from_str(first).map_err(|e| err(1, format!("bad header: {e}")))?;
    let passes = lines
        .map(|(i, l)| serde_json::from_str::<Pass>(l).map_err(|e| err(i + 1, e.to_string())))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(NeedleStream { header, passes })
}

/// Reads `file`, or `file/needles.jsonl` when `file` is a plan folder.
pub fn read_needle_stream(file: &Path) -> Result<NeedleStream, DriverError> {
    let path = if file.is_dir() {
        file.join("needles.jsonl")
    } else {
        file.to_path_buf()
    };
    let text = std::fs::read_to_string(&path).map_err(|e| DriverError::StreamFile {
        path: path.clone(),
        line: 0,
        reason: format!("cannot read: {e}"),
    })?;
    parse_needle_stream(&text, &path)
}

/// Writes a stream in the `needles.jsonl` layout (tests and the mock CLI's demo jobs).
pub fn to_jsonl(stream: &NeedleStream) -> String {
    let mut out = String::new();
    // Serialising plain data structs cannot fail.
    out.push_str(&serde_json::to_string(&stream.header).unwrap_or_default());
    out.push('\n');
    for p in &stream.passes {
        out.push_str(&serde_json::to_string(p).unwrap_or_default());
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::brother::plan::tests::synthetic_stream;

    #[test]
    fn round_trip_and_line_numbers_in_errors() {
        let s = synthetic_stream(3, 0, 20, Some);
        let text = to_jsonl(&s);
        assert_eq!(parse_needle_stream(&text, Path::new("x")).unwrap(), s);
        let broken = text.replacen("\"pass\":2", "\"pass\":\"two\"", 1);
        match parse_needle_stream(&broken, Path::new("x")) {
            Err(DriverError::StreamFile { line, .. }) => assert_eq!(line, 4),
            other => panic!("{other:?}"),
        }
    }
}
