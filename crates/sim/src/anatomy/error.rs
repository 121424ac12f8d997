//! Typed errors for anatomy validation and loading. Every variant names the problem and the place:
//! a branch name and point index, a target name, or a file path with a line and column.

use std::path::PathBuf;

/// Why an anatomy is invalid or could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum AnatomyError {
    /// The anatomy has no branches at all.
    #[error("anatomy has no branches")]
    NoBranches,
    /// A branch has fewer than two centreline points.
    #[error("branch `{branch}` has {count} point(s); at least 2 are needed")]
    TooFewPoints {
        /// Branch name.
        branch: String,
        /// Number of points it has.
        count: usize,
    },
    /// A branch has a different number of radii than points.
    #[error("branch `{branch}` has {points} points but {radii} radii")]
    LengthMismatch {
        /// Branch name.
        branch: String,
        /// Number of points.
        points: usize,
        /// Number of radii.
        radii: usize,
    },
    /// A branch's `cum_arc_mm` does not match its points (edited without [`super::Branch::new`]).
    #[error(
        "branch `{branch}`: cum_arc_mm is stale (point {point}); rebuild the branch with Branch::new"
    )]
    StaleArcLengths {
        /// Branch name.
        branch: String,
        /// First point index where it disagrees.
        point: usize,
    },
    /// A centreline coordinate is NaN or infinite.
    #[error("branch `{branch}` point {point}: coordinate is not finite ({value:?})")]
    NonFiniteCoordinate {
        /// Branch name.
        branch: String,
        /// Point index within the branch.
        point: usize,
        /// The offending point.
        value: [f64; 3],
    },
    /// A radius is NaN or infinite.
    #[error("branch `{branch}` point {point}: radius is not finite ({radius_mm})")]
    NonFiniteRadius {
        /// Branch name.
        branch: String,
        /// Point index within the branch.
        point: usize,
        /// The offending radius, mm.
        radius_mm: f64,
    },
    /// A radius is zero or negative.
    #[error("branch `{branch}` point {point}: radius must be > 0, got {radius_mm} mm")]
    NonPositiveRadius {
        /// Branch name.
        branch: String,
        /// Point index within the branch.
        point: usize,
        /// The offending radius, mm.
        radius_mm: f64,
    },
    /// Two branches share a name.
    #[error("branch name `{name}` is used by more than one branch (indices {first} and {second})")]
    DuplicateBranch {
        /// The repeated name.
        name: String,
        /// Index of the first branch with it.
        first: usize,
        /// Index of the second branch with it.
        second: usize,
    },
    /// Two targets share a name.
    #[error("target name `{name}` is used by more than one target")]
    DuplicateTarget {
        /// The repeated name.
        name: String,
    },
    /// The root (branch 0) has a parent.
    #[error("root branch `{branch}` (index 0) must not have a parent")]
    RootHasParent {
        /// Root branch name.
        branch: String,
    },
    /// A branch other than the root has no parent (more than one root).
    #[error(
        "branch `{branch}` (index {index}) has no parent, but only the root (index 0) may lack one"
    )]
    MissingParent {
        /// Branch name.
        branch: String,
        /// Its index.
        index: usize,
    },
    /// A branch names a parent that does not exist.
    #[error("branch `{branch}` names parent `{parent}`, which does not exist")]
    DanglingParent {
        /// Child branch name.
        branch: String,
        /// The parent as given (a name, or an index written as a number).
        parent: String,
    },
    /// A parent comes at or after its child in the branch list.
    #[error(
        "branch `{branch}` (index {index}) has parent `{parent}` at index {parent_index}; parents must come first"
    )]
    ParentAfterChild {
        /// Child branch name.
        branch: String,
        /// Child index.
        index: usize,
        /// Parent branch name.
        parent: String,
        /// Parent index.
        parent_index: usize,
    },
    /// Parent links form a cycle.
    #[error("parent links form a cycle: {}", cycle.join(" -> "))]
    Cycle {
        /// Branch names around the cycle.
        cycle: Vec<String>,
    },
    /// A child's attach arc length lies outside the parent.
    #[error(
        "branch `{branch}` attaches to `{parent}` at arc {arc_mm} mm, outside the parent's [0, {parent_length_mm:.3}] mm"
    )]
    AttachArcOutside {
        /// Child branch name.
        branch: String,
        /// Parent branch name.
        parent: String,
        /// Attach arc, mm.
        arc_mm: f64,
        /// Parent length, mm.
        parent_length_mm: f64,
    },
    /// A child's first point is not on the parent's centreline at the attach arc.
    #[error(
        "branch `{branch}` point 0 is {distance_mm:.3} mm from `{parent}`'s centreline at arc {arc_mm} mm (tolerance {tolerance_mm} mm)"
    )]
    AttachOffCentreline {
        /// Child branch name.
        branch: String,
        /// Parent branch name.
        parent: String,
        /// Attach arc, mm.
        arc_mm: f64,
        /// Distance from the parent's centreline point, mm.
        distance_mm: f64,
        /// Allowed distance, mm.
        tolerance_mm: f64,
    },
    /// A child that must attach somewhere has no attach arc length (file formats).
    #[error("branch `{branch}` has parent `{parent}` but no attach_arc_mm")]
    MissingAttachArc {
        /// Child branch name.
        branch: String,
        /// Parent branch name.
        parent: String,
    },
    /// The root branch has an attach arc length (file formats).
    #[error("root branch `{branch}` has no parent but an attach_arc_mm; it must be null")]
    RootAttachArc {
        /// Root branch name.
        branch: String,
    },
    /// The anatomy has no targets.
    #[error("anatomy has no targets; at least one is needed")]
    NoTargets,
    /// A target names a branch that does not exist.
    #[error("target `{target}` names branch `{branch}`, which does not exist")]
    TargetBranchMissing {
        /// Target name.
        target: String,
        /// The branch as given.
        branch: String,
    },
    /// A target's arc length lies outside its branch.
    #[error(
        "target `{target}` at arc {arc_mm} mm lies outside branch `{branch}` ([0, {length_mm:.3}] mm)"
    )]
    TargetArcOutside {
        /// Target name.
        target: String,
        /// Branch name.
        branch: String,
        /// Target arc, mm.
        arc_mm: f64,
        /// Branch length, mm.
        length_mm: f64,
    },
    /// The insertion point is not finite.
    #[error("insertion point is not finite ({value:?})")]
    NonFiniteInsertion {
        /// The offending point.
        value: [f64; 3],
    },
    /// The insertion direction is not finite or has zero length.
    #[error("insertion direction must be finite and non-zero, got {value:?}")]
    BadInsertionDirection {
        /// The offending direction.
        value: [f64; 3],
    },
    /// A JSON document did not parse (syntax, wrong type, missing field).
    #[error("{}:{line}:{column}: invalid JSON: {message}", display_path(path))]
    Json {
        /// File path, if read from a file.
        path: Option<PathBuf>,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The parser's message.
        message: String,
    },
    /// A document has a key the format does not define.
    #[error("{}:{line}:{column}: unknown key `{key}`", display_path(path))]
    UnknownKey {
        /// File path, if read from a file.
        path: Option<PathBuf>,
        /// The unknown key.
        key: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
    },
    /// The `format` field is not `"vlpr-anatomy"`.
    #[error("{}: format is `{found}`, expected `vlpr-anatomy`", display_path(path))]
    WrongFormat {
        /// File path, if read from a file.
        path: Option<PathBuf>,
        /// The format found.
        found: String,
    },
    /// The `version` field is not supported.
    #[error(
        "{}: format version {found} is not supported (supported: 1)",
        display_path(path)
    )]
    UnsupportedVersion {
        /// File path, if read from a file.
        path: Option<PathBuf>,
        /// The version found.
        found: u64,
    },
    /// A TOML side file did not parse.
    #[error("{}:{line}:{column}: invalid TOML: {message}", path.display())]
    Toml {
        /// File path.
        path: PathBuf,
        /// 1-based line (0 when unknown).
        line: usize,
        /// 1-based column (0 when unknown).
        column: usize,
        /// The parser's message.
        message: String,
    },
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// File or folder path.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A 3D Slicer markups file is not usable (no curve, wrong units, bad radius data, ...).
    #[error("{}: {message}", path.display())]
    Slicer {
        /// The markups file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A Slicer curve has no radius measurement.
    #[error("{}: curve `{curve}` has no `Radius` measurement with controlPointValues", path.display())]
    SlicerMissingRadius {
        /// The markups file.
        path: PathBuf,
        /// Curve name.
        curve: String,
    },
    /// A Slicer folder does not have exactly one root curve.
    #[error("{}: expected exactly one root curve (one not starting on another curve), found {}: [{}]", path.display(), roots.len(), roots.join(", "))]
    SlicerRoots {
        /// The folder.
        path: PathBuf,
        /// Names of the curves that attach to nothing.
        roots: Vec<String>,
    },
    /// A Slicer folder has no `anatomy.toml`; the message carries a filled-in template of it.
    #[error("{}: not found. A Slicer folder needs this side file: it names the insertion and the targets (the curves alone do not say where the wire enters or where it should go). Write one like this:\n\n{template}", path.display())]
    SlicerNoSideFile {
        /// The missing file.
        path: PathBuf,
        /// A template of the file, with the folder's curves listed.
        template: String,
    },
    /// A path is neither a `.json` file nor a folder.
    #[error("{}: expected a .json anatomy file or a folder of Slicer .mrk.json curves", path.display())]
    UnsupportedPath {
        /// The path given.
        path: PathBuf,
    },
    /// A validation error found in a file's content.
    #[error("{}: {source}", path.display())]
    InFile {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: Box<AnatomyError>,
    },
}

impl AnatomyError {
    /// The innermost error, unwrapping [`AnatomyError::InFile`].
    pub fn root_cause(&self) -> &AnatomyError {
        match self {
            AnatomyError::InFile { source, .. } => source.root_cause(),
            other => other,
        }
    }

    /// Wraps this error with the file it came from (no-op for errors that already name one).
    pub(crate) fn in_file(self, path: &std::path::Path) -> Self {
        match self {
            AnatomyError::Json {
                path: None,
                line,
                column,
                message,
            } => AnatomyError::Json {
                path: Some(path.to_path_buf()),
                line,
                column,
                message,
            },
            AnatomyError::UnknownKey {
                path: None,
                key,
                line,
                column,
            } => AnatomyError::UnknownKey {
                path: Some(path.to_path_buf()),
                key,
                line,
                column,
            },
            AnatomyError::WrongFormat { path: None, found } => AnatomyError::WrongFormat {
                path: Some(path.to_path_buf()),
                found,
            },
            AnatomyError::UnsupportedVersion { path: None, found } => {
                AnatomyError::UnsupportedVersion {
                    path: Some(path.to_path_buf()),
                    found,
                }
            }
            e @ (AnatomyError::Json { .. }
            | AnatomyError::UnknownKey { .. }
            | AnatomyError::WrongFormat { .. }
            | AnatomyError::UnsupportedVersion { .. }
            | AnatomyError::Toml { .. }
            | AnatomyError::Io { .. }
            | AnatomyError::Slicer { .. }
            | AnatomyError::SlicerMissingRadius { .. }
            | AnatomyError::SlicerRoots { .. }
            | AnatomyError::SlicerNoSideFile { .. }
            | AnatomyError::UnsupportedPath { .. }
            | AnatomyError::InFile { .. }) => e,
            e => AnatomyError::InFile {
                path: path.to_path_buf(),
                source: Box::new(e),
            },
        }
    }

    /// Builds a [`AnatomyError::Json`] or [`AnatomyError::UnknownKey`] from a serde_json error.
    pub(crate) fn from_json(e: &serde_json::Error, path: Option<PathBuf>) -> Self {
        let message = e.to_string();
        // serde_json's message is "unknown field `KEY`, expected ... at line L column C".
        if let Some(rest) = message.strip_prefix("unknown field `")
            && let Some(end) = rest.find('`')
        {
            return AnatomyError::UnknownKey {
                path,
                key: rest[..end].to_string(),
                line: e.line(),
                column: e.column(),
            };
        }
        let message = match message.rfind(" at line ") {
            Some(i) => message[..i].to_string(),
            None => message,
        };
        AnatomyError::Json {
            path,
            line: e.line(),
            column: e.column(),
            message,
        }
    }
}

fn display_path(path: &Option<PathBuf>) -> String {
    match path {
        Some(p) => p.display().to_string(),
        None => "<string>".to_string(),
    }
}

/// 1-based line and column of a byte offset in a text.
pub(crate) fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let mut line = 1;
    let mut col = 1;
    for (i, ch) in text.char_indices() {
        if i >= offset {
            break;
        }
        if ch == '\n' {
            line += 1;
            col = 1;
        } else {
            col += 1;
        }
    }
    (line, col)
}
