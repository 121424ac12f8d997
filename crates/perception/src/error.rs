//! The one error type of the crate.

/// Everything perception and registration can reject. Each variant names what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PerceptionError {
    /// The frame has no pixels (zero width or height).
    #[error("empty frame: {width}x{height} px")]
    EmptyFrame {
        /// Stated width, px.
        width: usize,
        /// Stated height, px.
        height: usize,
    },
    /// A pixel buffer does not hold `width * height * channels` bytes.
    #[error(
        "frame buffer has {got} bytes, expected {expected} for {width}x{height} with {channels} channel(s)"
    )]
    BufferSize {
        /// Stated width, px.
        width: usize,
        /// Stated height, px.
        height: usize,
        /// Channels per pixel (1 gray, 3 RGB).
        channels: usize,
        /// `width * height * channels`.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// The frame's size differs from the size of the registered view (or the pipeline's prior).
    #[error(
        "frame is {got_width}x{got_height} px but the registered view is {view_width}x{view_height} px"
    )]
    FrameSizeMismatch {
        /// Width of the frame, px.
        got_width: usize,
        /// Height of the frame, px.
        got_height: usize,
        /// Width of the view, px.
        view_width: usize,
        /// Height of the view, px.
        view_height: usize,
    },
    /// The anatomy given to the registration has no usable centreline.
    #[error("view has no anatomy: {0}")]
    NoAnatomy(String),
    /// The target index is not one of the anatomy's targets.
    #[error("target index {index} out of range: the anatomy has {count} targets")]
    TargetOutOfRange {
        /// Requested target.
        index: usize,
        /// Number of targets.
        count: usize,
    },
    /// The camera model is degenerate (non-finite, zero pixel spacing, axes not orthonormal).
    #[error("invalid camera model: {0}")]
    InvalidCamera(String),
    /// The learned tip check's weights were refused.
    #[error(transparent)]
    Verifier(#[from] crate::verify::VerifierError),
    /// A configuration field is out of range.
    #[error("invalid perception config: `{field}` {reason}")]
    InvalidConfig {
        /// The field, as spelled in the config.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A configuration file could not be read or parsed (unknown key, wrong type, bad TOML).
    #[error("{path}: {reason}")]
    ConfigFile {
        /// The file.
        path: String,
        /// What is wrong with it (the reader's or the TOML parser's message).
        reason: String,
    },
    /// A robot-state value is not finite.
    #[error("robot state `{field}` is not finite: {value}")]
    NonFiniteRobotState {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A tip state given to [`crate::Registration::observation_for`] has a non-finite value or a
    /// zero-length direction.
    #[error("invalid tip state: `{field}` {reason}")]
    InvalidTipState {
        /// The field of the `TipState`.
        field: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
}
