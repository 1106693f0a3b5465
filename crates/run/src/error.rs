//! What can go wrong in a run directory or checkpoint.

/// A run-directory, checkpoint or metrics failure, with the file it concerns.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Reading or writing a file failed.
    #[error("{path}: {message}")]
    Io {
        /// The file or directory.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// A checkpoint lacks an entry or holds one of the wrong kind or size.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// A checkpoint whose bytes are not what was written: a checksum does not match, or
    /// the file is truncated or not a checkpoint.
    #[error("{path}: corrupt checkpoint: {message}")]
    Corrupt {
        /// The file.
        path: String,
        /// What does not match.
        message: String,
    },
    /// A run directory that does not match the run asked for.
    #[error("{0}")]
    Mismatch(String),
}

impl RunError {
    /// A corrupt checkpoint at `path`.
    pub fn corrupt(path: &std::path::Path, message: impl ToString) -> Self {
        Self::Corrupt {
            path: path.display().to_string(),
            message: message.to_string(),
        }
    }

    /// An I/O error on `path`.
    pub fn io(path: &std::path::Path, message: impl ToString) -> Self {
        Self::Io {
            path: path.display().to_string(),
            message: message.to_string(),
        }
    }
}
