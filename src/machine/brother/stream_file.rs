//! Reading the job a driver knits: `needles.jsonl`, given directly or as a plan folder.

use std::path::Path;

use super::error::DriverError;
use crate::machine::stream::NeedleStream;

/// Reads `file`, or `file/needles.jsonl` when `file` is a plan folder, and checks it
/// ([`NeedleStream::from_jsonl`]).
pub fn read_needle_stream(file: &Path) -> Result<NeedleStream, DriverError> {
    let path = if file.is_dir() {
        file.join("needles.jsonl")
    } else {
        file.to_path_buf()
    };
    let text = std::fs::read_to_string(&path).map_err(|e| DriverError::StreamFile {
        path: path.clone(),
        reason: format!("cannot read: {e}"),
    })?;
    NeedleStream::from_jsonl(&text).map_err(|e| DriverError::StreamFile {
        path: path.clone(),
        reason: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::brother::plan::tests::synthetic_stream;

    #[test]
    fn reads_a_plan_folder_and_names_the_file_in_errors() {
        let dir = tempfile::tempdir().unwrap();
        let s = synthetic_stream(3, 0, 20, Some);
        std::fs::write(dir.path().join("needles.jsonl"), s.to_jsonl()).unwrap();
        assert_eq!(read_needle_stream(dir.path()).unwrap(), s);
        let broken = s.to_jsonl().replacen("\"pass\":2", "\"pass\":\"two\"", 1);
        std::fs::write(dir.path().join("needles.jsonl"), broken).unwrap();
        match read_needle_stream(dir.path()) {
            Err(DriverError::StreamFile { path, reason }) => {
                assert!(path.ends_with("needles.jsonl"));
                assert!(reason.contains('4'), "{reason}");
            }
            other => panic!("{other:?}"),
        }
    }
}
