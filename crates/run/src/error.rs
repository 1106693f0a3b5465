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
    Checkpoint(#[from] CheckpointError),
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

/// What is wrong with one entry of a checkpoint that loaded intact (its checksums
/// hold): written for another config or architecture, or by another version.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CheckpointError {
    /// The entry is not in the checkpoint.
    #[error("no entry `{key}`")]
    Missing {
        /// The entry's name.
        key: String,
    },
    /// The entry holds another kind of value than the one asked for (text where an
    /// integer is read).
    #[error("entry `{key}` is not {expected}")]
    WrongKind {
        /// The entry's name.
        key: String,
        /// The kind asked for ("an integer").
        expected: &'static str,
    },
    /// The entry holds a vector of another length than the state it restores.
    #[error("entry `{key}` holds {found} values where {expected} are needed")]
    Shape {
        /// The entry's name.
        key: String,
        /// The length the state needs.
        expected: usize,
        /// The length stored.
        found: usize,
    },
    /// The entry's values do not fit the state for another reason (an optimiser state
    /// for another network).
    #[error("entry `{key}`: {reason}")]
    Invalid {
        /// The entry's name.
        key: String,
        /// Why it does not fit.
        reason: String,
    },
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
