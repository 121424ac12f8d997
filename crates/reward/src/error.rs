//! The one error type of the crate.

use std::path::PathBuf;

/// Everything that can go wrong when loading a reward config or evaluating the reward.
///
/// Callers (the Python bridge in particular) branch on the variant; every variant names the
/// offending field, key, row or path.
#[derive(Debug, thiserror::Error)]
pub enum RewardError {
    /// The TOML has a key the config does not know (`deny_unknown_fields`).
    #[error("unknown key `{key}` in reward config {origin}: {message}")]
    UnknownKey {
        /// The unknown key, as the TOML parser reported it.
        key: String,
        /// Where the TOML came from: a file path or `<string>`.
        origin: String,
        /// The parser's full message.
        message: String,
    },
    /// The TOML is malformed or a value has the wrong type (other than an unknown key).
    #[error("cannot parse reward config {origin}: {message}")]
    Parse {
        /// Where the TOML came from: a file path or `<string>`.
        origin: String,
        /// The parser's message.
        message: String,
    },
    /// The config file could not be read.
    #[error("cannot read reward config {}: {source}", path.display())]
    Io {
        /// The path that was read.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A risk coefficient λ is negative.
    #[error("risk coefficient `{field}` must be non-negative, got {value}")]
    NegativeLambda {
        /// Dotted config field, e.g. `risk.lambda_tau`.
        field: String,
        /// The value found.
        value: f64,
    },
    /// A base weight, terminal magnitude or threshold is negative where it must not be.
    #[error("`{field}` must be non-negative, got {value}")]
    Negative {
        /// Dotted config field or argument name.
        field: String,
        /// The value found.
        value: f64,
    },
    /// A number (config field or input) is NaN or infinite.
    #[error("`{field}` must be finite, got {value}")]
    NonFinite {
        /// Dotted config field or argument name, with the batch row where there is one (`xi[3]`).
        field: String,
        /// The value found.
        value: f64,
    },
    /// An input lies outside its domain (e.g. ξ outside [0, 1], negative contact count).
    #[error("`{field}` = {value} is outside {expected}")]
    OutOfRange {
        /// Argument name, with the batch row where there is one.
        field: String,
        /// The value found.
        value: f64,
        /// The allowed range, in words.
        expected: &'static str,
    },
    /// A probability vector is not a distribution over the four phases.
    #[error(
        "probabilities in row {row} are not a distribution: sum {sum}, min {min} \
         (need every entry finite and >= 0, and |sum - 1| <= 1e-5)"
    )]
    NotADistribution {
        /// Batch row (0 for a single call).
        row: usize,
        /// Sum of the row.
        sum: f64,
        /// Smallest entry of the row.
        min: f64,
    },
    /// Batch arguments have different lengths.
    #[error("batch length mismatch: `{name}` has {got} rows, expected {expected}")]
    LengthMismatch {
        /// Argument name.
        name: &'static str,
        /// Its length.
        got: usize,
        /// The length of the first argument.
        expected: usize,
    },
    /// A phase name or index that is not one of the four.
    #[error("unknown phase `{0}` (expected cruise, bifurcation, retraction, final_align or 0..=3)")]
    UnknownPhase(String),
}
