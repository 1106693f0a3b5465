//! Atomic file writes: a crash leaves either the old file or the new one, never a torn
//! one, and a failed write (a full disk) leaves the old file and no temporary behind.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::RunError;

/// Writes `contents` to `path` through a temporary file in the same directory,
/// flushed to disk (fsync) and renamed over `path`; the directory entry is synced too.
pub fn write_atomic(path: &Path, contents: &[u8]) -> Result<(), RunError> {
    write_atomic_with(path, contents, None, |file, bytes| file.write_all(bytes))
}

/// [`write_atomic`], and the file that `path` held before moves to `previous` (it
/// replaces what `previous` held): after a crash at any point, `path` or `previous`
/// holds a complete file — both but the newest, the newest alone, or, between the two
/// renames, only `previous`.
pub fn write_atomic_keeping_previous(
    path: &Path,
    contents: &[u8],
    previous: &Path,
) -> Result<(), RunError> {
    write_atomic_with(path, contents, Some(previous), |file, bytes| {
        file.write_all(bytes)
    })
}

/// The temporary file [`write_atomic`] writes before renaming it to `path`.
fn temporary(path: &Path) -> Result<PathBuf, RunError> {
    let file_name = path
        .file_name()
        .ok_or_else(|| RunError::io(path, "not a file path"))?
        .to_string_lossy();
    Ok(path.with_file_name(format!(".{file_name}.{}.tmp", std::process::id())))
}

/// The atomic write, with the bytes written by `write` (tests inject failures there).
fn write_atomic_with(
    path: &Path,
    contents: &[u8],
    previous: Option<&Path>,
    write: impl FnOnce(&mut File, &[u8]) -> std::io::Result<()>,
) -> Result<(), RunError> {
    let temp = temporary(path)?;
    let written = File::create(&temp).and_then(|mut file| {
        write(&mut file, contents)?;
        file.sync_all()
    });
    if let Err(e) = written {
        let _ = std::fs::remove_file(&temp);
        return Err(RunError::io(&temp, e));
    }
    if let Some(previous) = previous
        && path.exists()
        && let Err(e) = std::fs::rename(path, previous)
    {
        let _ = std::fs::remove_file(&temp);
        return Err(RunError::io(previous, e));
    }
    std::fs::rename(&temp, path).map_err(|e| {
        let _ = std::fs::remove_file(&temp);
        RunError::io(path, e)
    })?;
    // The renames themselves are durable once the directory is synced (best effort:
    // not every filesystem lets a directory be opened for syncing).
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
        && let Ok(d) = File::open(dir)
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

    #[test]
    fn keeps_the_previous_file() {
        let tmp = tempfile::tempdir().unwrap();
        let (path, previous) = (tmp.path().join("a"), tmp.path().join("a.prev"));
        write_atomic_keeping_previous(&path, b"one", &previous).unwrap();
        assert!(!previous.exists());
        write_atomic_keeping_previous(&path, b"two", &previous).unwrap();
        write_atomic_keeping_previous(&path, b"three", &previous).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"three");
        assert_eq!(std::fs::read(&previous).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 2);
    }

    #[test]
    fn a_failed_write_leaves_the_old_files_and_no_temporary() {
        let tmp = tempfile::tempdir().unwrap();
        let (path, previous) = (tmp.path().join("a"), tmp.path().join("a.prev"));
        write_atomic_keeping_previous(&path, b"one", &previous).unwrap();
        write_atomic_keeping_previous(&path, b"two", &previous).unwrap();
        // The disk fills half-way through the next write.
        let error = write_atomic_with(&path, b"three, longer", Some(&previous), |file, bytes| {
            file.write_all(&bytes[..4])?;
            Err(std::io::Error::from_raw_os_error(28))
        })
        .unwrap_err();
        assert!(
            error.to_string().contains("No space left on device"),
            "{error}"
        );
        assert_eq!(std::fs::read(&path).unwrap(), b"two");
        assert_eq!(std::fs::read(&previous).unwrap(), b"one");
        assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 2);
    }
}
