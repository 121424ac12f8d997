//! The simulator's error type.

use thiserror::Error;

/// Errors from building or stepping a simulation.
#[derive(Debug, Error)]
pub enum SimError {
    /// A configuration value is invalid; the message names the field.
    #[error("invalid config: {0}")]
    InvalidConfig(String),
    /// An anatomy failed validation or could not be loaded.
    #[error(transparent)]
    Anatomy(#[from] crate::anatomy::AnatomyError),
    /// An action was non-finite or had the wrong shape.
    #[error("invalid action: {0}")]
    InvalidAction(String),
    /// The solver produced a non-finite state or lost definiteness.
    #[error("simulation diverged: {0}")]
    Diverged(String),
    /// A TOML config could not be parsed (message names the key and place).
    #[error("config {path}: {message}")]
    ConfigParse {
        /// File path or `<string>`.
        path: String,
        /// Parser message.
        message: String,
    },
    /// I/O error with the path.
    #[error("{path}: {source}")]
    Io {
        /// File path.
        path: String,
        /// Underlying error.
        source: std::io::Error,
    },
    /// Renderer error.
    #[error("render: {0}")]
    Render(String),
}
