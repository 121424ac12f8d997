//! Errors of the renderer.

use std::path::PathBuf;

/// Everything that can go wrong when building a [`super::Renderer`], rendering, or writing a PNG.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// A [`super::RenderConfig`] field is out of range or not finite.
    #[error("invalid render config: `{field}` {reason}")]
    InvalidConfig {
        /// The offending field, as spelled in the config file.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A render config file is not valid TOML or has an unknown key or a wrong type.
    #[error("render config {path}: {message}")]
    ConfigParse {
        /// The file (or `<string>`).
        path: String,
        /// The parser's message (names the key and line).
        message: String,
    },
    /// The anatomy has no renderable geometry (no points, non-finite points, zero extent...).
    #[error("anatomy cannot be rendered: {0}")]
    InvalidAnatomy(String),
    /// The wire has no nodes, so there is no tip to report.
    #[error("wire has no nodes")]
    EmptyWire,
    /// A wire node is NaN or infinite.
    #[error("wire node {index} is not finite")]
    NonFiniteWire {
        /// Index of the first bad node (0 = tip).
        index: usize,
    },
    /// The wire radius is not finite and positive.
    #[error("wire radius must be finite and > 0 mm, got {0}")]
    InvalidWireRadius(f64),
    /// An image buffer does not match its stated size.
    #[error("image buffer has {got} bytes, expected {expected} for {width}x{height}")]
    BufferSize {
        /// Stated width, px.
        width: usize,
        /// Stated height, px.
        height: usize,
        /// `width * height`.
        expected: usize,
        /// Actual buffer length.
        got: usize,
    },
    /// Reading or writing a file failed.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The file (or temporary file) involved.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The PNG encoder failed.
    #[error("PNG encoding failed for {path}: {source}")]
    Png {
        /// The destination file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: png::EncodingError,
    },
}
