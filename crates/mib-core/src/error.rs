//! The one error type of mib-core: everything that can go wrong while reading, writing or
//! processing motion, with enough context (file, line, joint) to act on it.

use std::path::PathBuf;

/// Errors returned by mib-core.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The file could not be read or written.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error (printed in this error's message, not as its source).
        error: std::io::Error,
    },
    /// A mask sidecar (`*.mask.json`) is malformed or does not fit its clip.
    #[error("{}: {message}", path.display())]
    Sidecar {
        /// The sidecar file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The BVH text is malformed.
    #[error("{}{}: {message}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Parse {
        /// The file (`<memory>` for in-memory input).
        path: PathBuf,
        /// 1-based line number, when known.
        line: Option<usize>,
        /// What was wrong.
        message: String,
    },
    /// The skeleton uses a feature mib does not support.
    #[error("{}: joint '{joint}': {message}", path.display())]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// The joint concerned.
        joint: String,
        /// What is unsupported.
        message: String,
    },
    /// The skeleton's humanoid roles could not be found, or a joint map is invalid.
    #[error("{0}")]
    Humanoid(String),
    /// Two pieces of data that must agree do not (frame counts, joint counts, masks).
    #[error("mismatch: {0}")]
    Mismatch(String),
    /// An argument is outside its valid range.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
}

impl Error {
    pub(crate) fn parse(
        path: &std::path::Path,
        line: Option<usize>,
        message: impl Into<String>,
    ) -> Self {
        Error::Parse {
            path: path.to_path_buf(),
            line,
            message: message.into(),
        }
    }
}

/// Result alias for mib-core.
pub type Result<T, E = Error> = std::result::Result<T, E>;
