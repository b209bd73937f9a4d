//! The one error type of the bag module: every variant names the file it is about.

use std::path::{Path, PathBuf};

/// Result of the bag module.
pub type BagResult<T> = Result<T, BagError>;

/// What went wrong reading or writing a bag, and in which file.
///
/// `Truncated` and `Corrupt` describe damaged data: the reader hands out every message before the
/// damage and returns one of these last, so a caller can decide whether a partial bag is
/// acceptable (see [`BagError::is_damage`]).
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// The operating system refused a read, write or open.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The file ends before the MCAP structure does (a recording that was cut off).
    #[error("{}: truncated at byte {offset}: {reason}", path.display())]
    Truncated {
        path: PathBuf,
        /// Where the intact part of the file ends.
        offset: u64,
        reason: String,
    },
    /// The bytes at `offset` are not valid MCAP (bad CRC, impossible length, unknown ids...).
    #[error("{}: corrupt at byte {offset}: {reason}", path.display())]
    Corrupt {
        path: PathBuf,
        /// Start of the first record that could not be used.
        offset: u64,
        reason: String,
    },
    /// Valid, but uses a feature this reader does not implement (sqlite3 storage, file
    /// compression, an unknown chunk compression).
    #[error("{}: unsupported: {reason}", path.display())]
    Unsupported { path: PathBuf, reason: String },
    /// `metadata.yaml`, a QoS profile string or a `rosbag2` metadata record is malformed.
    #[error("{}: invalid bag metadata: {reason}", path.display())]
    Metadata { path: PathBuf, reason: String },
    /// The MCAP writer failed.
    #[error("{}: writing MCAP failed: {source}", path.display())]
    Mcap {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },
    /// The caller asked for something impossible (an existing output path, a duplicate topic,
    /// a topic id from another writer...).
    #[error("{}: {reason}", path.display())]
    Usage { path: PathBuf, reason: String },
}

impl BagError {
    /// The file or directory the error is about.
    pub fn path(&self) -> &Path {
        match self {
            BagError::Io { path, .. }
            | BagError::Truncated { path, .. }
            | BagError::Corrupt { path, .. }
            | BagError::Unsupported { path, .. }
            | BagError::Metadata { path, .. }
            | BagError::Mcap { path, .. }
            | BagError::Usage { path, .. } => path,
        }
    }

    /// True for damaged data (`Truncated` or `Corrupt`): everything intact was already read.
    /// A tool with `--allow-truncated` accepts exactly these.
    pub fn is_damage(&self) -> bool {
        matches!(self, BagError::Truncated { .. } | BagError::Corrupt { .. })
    }

    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        BagError::Io { path: path.to_path_buf(), source }
    }

    pub(crate) fn metadata(path: &Path, reason: impl Into<String>) -> Self {
        BagError::Metadata { path: path.to_path_buf(), reason: reason.into() }
    }

    pub(crate) fn usage(path: &Path, reason: impl Into<String>) -> Self {
        BagError::Usage { path: path.to_path_buf(), reason: reason.into() }
    }

    pub(crate) fn mcap(path: &Path, source: mcap::McapError) -> Self {
        BagError::Mcap { path: path.to_path_buf(), source }
    }
}
