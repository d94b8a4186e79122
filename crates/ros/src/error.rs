//! The ROS crate's error type.

use std::path::PathBuf;

/// An error reading or writing ROS 2 messages and bags; each names the file, topic or message concerned.
#[derive(Debug, thiserror::Error)]
pub enum RosError {
    /// A message's CDR bytes do not decode as its type (or a message could not be encoded).
    #[error("{type_name}: {reason}")]
    Cdr {
        /// The ROS type name.
        type_name: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A decoded message cannot be used (an unsupported encoding, sizes that disagree, missing fields).
    #[error("{message}: {reason}")]
    Message {
        /// Which message: `bag.mcap: /topic #n`.
        message: String,
        /// What is wrong.
        reason: String,
    },
    /// The MCAP container is malformed, truncated or cannot be written.
    #[error("{path}: {reason}")]
    Bag {
        /// The bag file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Topics in a bag do not fit what was asked (none or several of a type, a topic of another type).
    #[error("{path}: {reason}")]
    Topics {
        /// The bag file.
        path: PathBuf,
        /// What is wrong, with the bag's topics listed.
        reason: String,
    },
    /// An image or camera could not be used.
    #[error(transparent)]
    Core(#[from] uwdepth_core::CoreError),
}

impl RosError {
    /// A [`RosError::Message`].
    pub fn message(message: impl Into<String>, reason: impl std::fmt::Display) -> Self {
        Self::Message { message: message.into(), reason: reason.to_string() }
    }

    /// A [`RosError::Bag`].
    pub fn bag(path: &std::path::Path, reason: impl std::fmt::Display) -> Self {
        Self::Bag { path: path.to_path_buf(), reason: reason.to_string() }
    }
}

/// The ROS crate's result type.
pub type Result<T, E = RosError> = std::result::Result<T, E>;
