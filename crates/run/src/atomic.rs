//! Atomic file writes: a crash leaves either the old file or the new one, never a torn
//! one.

use std::io::Write;
use std::path::Path;

use crate::error::RunError;

/// Writes `contents` to `path` through a temporary file in the same directory,
/// flushed to disk (fsync) and renamed over `path`; the directory entry is synced too.
pub fn write_atomic(path: &Path, contents: &[u8]) -> Result<(), RunError> {
    let file_name = path
        .file_name()
        .ok_or_else(|| RunError::io(path, "not a file path"))?
        .to_string_lossy();
    let temp = path.with_file_name(format!(".{file_name}.{}.tmp", std::process::id()));
    {
        let mut file = std::fs::File::create(&temp).map_err(|e| RunError::io(&temp, e))?;
        file.write_all(contents)
            .map_err(|e| RunError::io(&temp, e))?;
        file.sync_all().map_err(|e| RunError::io(&temp, e))?;
    }
    std::fs::rename(&temp, path).map_err(|e| {
        let _ = std::fs::remove_file(&temp);
        RunError::io(path, e)
    })?;
    // The rename itself is durable once the directory is synced (best effort: not
    // every filesystem lets a directory be opened for syncing).
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
        && let Ok(d) = std::fs::File::open(dir)
    {
        let _ = d.sync_all();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_the_file_and_leaves_no_temporary() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("a.txt");
        write_atomic(&path, b"one").unwrap();
        write_atomic(&path, b"two").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 1);
        assert!(write_atomic(&tmp.path().join("missing/a.txt"), b"x").is_err());
    }
}
