//! Module checkpoints written atomically: a temporary file in the same directory, then a
//! rename, so a crash never leaves a half-written checkpoint behind.

use std::path::Path;

use burn::module::Module;

use crate::error::NnError;

fn checkpoint_error(path: &Path, message: impl ToString) -> NnError {
    NnError::Checkpoint {
        path: path.display().to_string(),
        message: message.to_string(),
    }
}

/// Saves `module`'s parameters (Burn's burnpack format) to `path` atomically.
pub fn save_atomic<M: Module>(module: M, path: &Path) -> Result<(), NnError> {
    let file_name = path
        .file_name()
        .ok_or_else(|| checkpoint_error(path, "not a file path"))?
        .to_string_lossy()
        .to_string();
    let temp = path.with_file_name(format!(".{file_name}.{}.tmp", std::process::id()));
    module
        .save_file(&temp)
        .map_err(|e| checkpoint_error(&temp, format!("{e:?}")))?;
    std::fs::rename(&temp, path).map_err(|e| {
        let _ = std::fs::remove_file(&temp);
        checkpoint_error(path, e)
    })
}

/// Loads parameters saved by [`save_atomic`] into `module` (same architecture).
pub fn load<M: Module>(module: M, path: &Path) -> Result<M, NnError> {
    if !path.exists() {
        return Err(checkpoint_error(path, "no such file"));
    }
    module
        .try_load_file(path)
        .map_err(|e| checkpoint_error(path, format!("{e:?}")))
}
