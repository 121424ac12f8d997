//! The `vlpr-anatomy` JSON format (see `docs/anatomy-format.md`) and [`load_anatomy`].

use super::error::line_column;
use super::{Anatomy, AnatomyError, Attach, Branch, Target};
use nalgebra::Vector3;
use serde::Deserialize;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// The `format` value of an anatomy JSON file.
pub const FORMAT_NAME: &str = "vlpr-anatomy";
/// The `version` this code reads and writes.
pub const FORMAT_VERSION: u64 = 1;

#[derive(Deserialize)]
struct Header {
    format: Option<String>,
    version: Option<u64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileAnatomy {
    #[allow(dead_code)]
    format: String,
    #[allow(dead_code)]
    version: u64,
    name: String,
    wire: String,
    insertion: FileInsertion,
    branches: Vec<FileBranch>,
    targets: Vec<FileTarget>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileInsertion {
    point_mm: [f64; 3],
    direction: [f64; 3],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileBranch {
    name: String,
    #[serde(default)]
    parent: Option<String>,
    #[serde(default)]
    attach_arc_mm: Option<f64>,
    points_mm: Vec<[f64; 3]>,
    radii_mm: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileTarget {
    name: String,
    branch: String,
    arc_mm: f64,
}

/// A branch described by names, before parents are resolved (shared with the Slicer loader).
pub(crate) struct NamedBranch {
    pub name: String,
    pub parent: Option<String>,
    pub attach_arc_mm: Option<f64>,
    pub points_mm: Vec<Vector3<f64>>,
    pub radii_mm: Vec<f64>,
}

/// Orders named branches so that the single root comes first and parents precede children
/// (otherwise keeping the given order), resolving parent names to indices.
pub(crate) fn resolve_tree(named: Vec<NamedBranch>) -> Result<Vec<Branch>, AnatomyError> {
    let n = named.len();
    if n == 0 {
        return Err(AnatomyError::NoBranches);
    }
    for (i, b) in named.iter().enumerate() {
        if let Some(first) = named.iter().take(i).position(|o| o.name == b.name) {
            return Err(AnatomyError::DuplicateBranch {
                name: b.name.clone(),
                first,
                second: i,
            });
        }
    }
    let mut parent_of: Vec<Option<usize>> = Vec::with_capacity(n);
    for b in &named {
        match &b.parent {
            None => parent_of.push(None),
            Some(p) => match named.iter().position(|o| &o.name == p) {
                Some(j) => parent_of.push(Some(j)),
                None => {
                    return Err(AnatomyError::DanglingParent {
                        branch: b.name.clone(),
                        parent: p.clone(),
                    });
                }
            },
        }
    }
    let name = |i: usize| named.get(i).map_or_else(String::new, |b| b.name.clone());
    // `parent_of` and `new_index` have one entry per branch.
    let parent = |i: usize| parent_of.get(i).copied().flatten();
    let roots: Vec<usize> = (0..n).filter(|&i| parent(i).is_none()).collect();
    if let Some(&second) = roots.get(1) {
        return Err(AnatomyError::MissingParent {
            branch: name(second),
            index: second,
        });
    }
    // Place the root, then repeatedly every branch whose parent is placed, in file order.
    let mut new_index: Vec<Option<usize>> = vec![None; n];
    let mut order: Vec<usize> = Vec::with_capacity(n);
    if let Some(&r) = roots.first()
        && let Some(slot) = new_index.get_mut(r)
    {
        *slot = Some(0);
        order.push(r);
    }
    loop {
        let before = order.len();
        for i in 0..n {
            let placed = |j: usize| new_index.get(j).is_some_and(Option::is_some);
            if !placed(i)
                && let Some(p) = parent(i)
                && placed(p)
                && let Some(slot) = new_index.get_mut(i)
            {
                *slot = Some(order.len());
                order.push(i);
            }
        }
        if order.len() == before {
            break;
        }
    }
    if order.len() < n {
        // Something unplaced: follow parent links from it until a branch repeats.
        let start = new_index.iter().position(Option::is_none).unwrap_or(0);
        let mut seen: Vec<usize> = vec![start];
        let mut cur = start;
        while let Some(p) = parent(cur) {
            if let Some(k) = seen.iter().position(|&s| s == p) {
                let mut cycle: Vec<String> = seen.iter().skip(k).map(|&i| name(i)).collect();
                cycle.push(name(p));
                return Err(AnatomyError::Cycle { cycle });
            }
            seen.push(p);
            cur = p;
        }
        // Unreachable in practice (no root means every chain cycles), but never panic.
        return Err(AnatomyError::Cycle {
            cycle: seen.iter().map(|&i| name(i)).collect(),
        });
    }
    let mut slots: Vec<Option<NamedBranch>> = named.into_iter().map(Some).collect();
    let mut out = Vec::with_capacity(n);
    for &i in &order {
        let Some(b) = slots.get_mut(i).and_then(Option::take) else {
            continue;
        };
        let attach = match (parent(i), b.attach_arc_mm) {
            (None, None) => None,
            (None, Some(_)) => return Err(AnatomyError::RootAttachArc { branch: b.name }),
            (Some(p), Some(arc_mm)) => Some(Attach {
                parent: new_index.get(p).copied().flatten().unwrap_or(0),
                arc_mm,
            }),
            (Some(_), None) => {
                return Err(AnatomyError::MissingAttachArc {
                    branch: b.name,
                    parent: b.parent.unwrap_or_default(),
                });
            }
        };
        out.push(Branch::new(b.name, b.points_mm, b.radii_mm, attach));
    }
    Ok(out)
}

fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

impl Anatomy {
    /// Parses an anatomy from `vlpr-anatomy` JSON text, resolves parents by name (any order in the
    /// file), normalises the insertion direction and validates.
    pub fn from_json_str(text: &str) -> Result<Anatomy, AnatomyError> {
        // The header first, so a wrong format or version is reported as such.
        if let Ok(h) = serde_json::from_str::<Header>(text) {
            match h.format.as_deref() {
                Some(FORMAT_NAME) => {}
                other => {
                    return Err(AnatomyError::WrongFormat {
                        path: None,
                        found: other.unwrap_or("<missing>").to_string(),
                    });
                }
            }
            if let Some(v) = h.version
                && v != FORMAT_VERSION
            {
                return Err(AnatomyError::UnsupportedVersion {
                    path: None,
                    found: v,
                });
            }
        }
        let file: FileAnatomy =
            serde_json::from_str(text).map_err(|e| AnatomyError::from_json(&e, None))?;
        let named = file
            .branches
            .into_iter()
            .map(|b| NamedBranch {
                name: b.name,
                parent: b.parent,
                attach_arc_mm: b.attach_arc_mm,
                points_mm: b.points_mm.into_iter().map(v3).collect(),
                radii_mm: b.radii_mm,
            })
            .collect();
        let branches = resolve_tree(named)?;
        let mut targets = Vec::with_capacity(file.targets.len());
        for t in file.targets {
            let Some(branch) = branches.iter().position(|b| b.name == t.branch) else {
                return Err(AnatomyError::TargetBranchMissing {
                    target: t.name,
                    branch: t.branch,
                });
            };
            targets.push(Target {
                name: t.name,
                branch,
                arc_mm: t.arc_mm,
            });
        }
        let mut a = Anatomy {
            name: file.name,
            branches,
            insertion_mm: v3(file.insertion.point_mm),
            insertion_dir: v3(file.insertion.direction),
            targets,
            wire: file.wire,
        };
        a.normalize_and_validate()?;
        Ok(a)
    }

    /// Reads [`from_json_str`](Self::from_json_str) from a file; errors name the file.
    pub fn from_json_file(path: impl AsRef<Path>) -> Result<Anatomy, AnatomyError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| AnatomyError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Anatomy::from_json_str(&text).map_err(|e| e.in_file(path))
    }

    /// Writes the anatomy as `vlpr-anatomy` JSON (one point per line, numbers rounded to 1e-12 mm so
    /// that write → read → write gives the same bytes).
    /// Validates first: an invalid anatomy (e.g. a NaN, which JSON cannot hold) is an error.
    pub fn to_json_string(&self) -> Result<String, AnatomyError> {
        self.validate()?;
        let q = |s: &str| serde_json::to_string(s).unwrap_or_else(|_| "\"\"".to_string());
        let v = |p: &Vector3<f64>| format!("[{}, {}, {}]", num(p.x), num(p.y), num(p.z));
        let mut o = String::new();
        let _ = writeln!(o, "{{");
        let _ = writeln!(o, "  \"format\": {},", q(FORMAT_NAME));
        let _ = writeln!(o, "  \"version\": {FORMAT_VERSION},");
        let _ = writeln!(o, "  \"name\": {},", q(&self.name));
        let _ = writeln!(o, "  \"wire\": {},", q(&self.wire));
        let _ = writeln!(
            o,
            "  \"insertion\": {{\"point_mm\": {}, \"direction\": {}}},",
            v(&self.insertion_mm),
            v(&self.insertion_dir)
        );
        let _ = writeln!(o, "  \"branches\": [");
        for (bi, b) in self.branches.iter().enumerate() {
            let (parent, arc) = match &b.attach {
                Some(a) => (
                    self.branches
                        .get(a.parent)
                        .map_or("null".to_string(), |p| q(&p.name)),
                    num(a.arc_mm),
                ),
                None => ("null".to_string(), "null".to_string()),
            };
            let _ = writeln!(o, "    {{");
            let _ = writeln!(o, "      \"name\": {},", q(&b.name));
            let _ = writeln!(o, "      \"parent\": {parent},");
            let _ = writeln!(o, "      \"attach_arc_mm\": {arc},");
            let _ = writeln!(o, "      \"points_mm\": [");
            for (i, p) in b.points_mm.iter().enumerate() {
                let sep = if i + 1 < b.points_mm.len() { "," } else { "" };
                let _ = writeln!(o, "        {}{sep}", v(p));
            }
            let _ = writeln!(o, "      ],");
            let radii: Vec<String> = b.radii_mm.iter().map(|&r| num(r)).collect();
            let _ = writeln!(o, "      \"radii_mm\": [{}]", radii.join(", "));
            let sep = if bi + 1 < self.branches.len() {
                ","
            } else {
                ""
            };
            let _ = writeln!(o, "    }}{sep}");
        }
        let _ = writeln!(o, "  ],");
        let _ = writeln!(o, "  \"targets\": [");
        for (ti, t) in self.targets.iter().enumerate() {
            let branch = self
                .branches
                .get(t.branch)
                .map_or(String::new(), |b| b.name.clone());
            let sep = if ti + 1 < self.targets.len() { "," } else { "" };
            let _ = writeln!(
                o,
                "    {{\"name\": {}, \"branch\": {}, \"arc_mm\": {}}}{sep}",
                q(&t.name),
                q(&branch),
                num(t.arc_mm)
            );
        }
        let _ = writeln!(o, "  ]");
        let _ = writeln!(o, "}}");
        Ok(o)
    }

    /// Writes [`to_json_string`](Self::to_json_string) to `path` atomically: a temporary file in
    /// the same folder is written, synced and renamed over `path`, so readers never see half a file.
    pub fn write_json_file(&self, path: impl AsRef<Path>) -> Result<(), AnatomyError> {
        let path = path.as_ref();
        let text = self.to_json_string().map_err(|e| e.in_file(path))?;
        write_atomic(path, text.as_bytes())
    }
}

/// A finite float rounded to 1e-12 (mm) with trailing zeros trimmed, so that the text re-parses to
/// exactly the same value (serde_json's fast path is exact below 2^53 significand and 10^22) and a
/// second write gives the same bytes. Values at or above 1e7 use the shortest round-trip form.
fn num(x: f64) -> String {
    if x.abs() >= 1e7 {
        return format!("{x}");
    }
    let s = format!("{x:.12}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        &s
    };
    if s == "-0" || s.is_empty() {
        "0".to_string()
    } else {
        s.to_string()
    }
}

static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Writes `bytes` to `path` via a temporary sibling file and a rename.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), AnatomyError> {
    let io_err = |source| AnatomyError::Io {
        path: path.to_path_buf(),
        source,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let file_name = path
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_else(|| "anatomy".into());
    let tmp = dir.join(format!(
        ".{file_name}.tmp-{}-{}",
        std::process::id(),
        TMP_COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(io_err(e));
    }
    Ok(())
}

/// Loads an anatomy from a path: a `.json` file is read as `vlpr-anatomy` JSON, a folder as 3D
/// Slicer `.mrk.json` curves plus `anatomy.toml` (see [`super::load_slicer_folder`]).
pub fn load_anatomy(path: impl AsRef<Path>) -> Result<Anatomy, AnatomyError> {
    let path = path.as_ref();
    if path.is_dir() {
        return super::slicer::load_slicer_folder(path, &super::SlicerOptions::default());
    }
    let is_json = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"));
    if !is_json {
        return Err(AnatomyError::UnsupportedPath {
            path: path.to_path_buf(),
        });
    }
    Anatomy::from_json_file(path)
}

/// [`load_anatomy`], also returning what a Slicer import did (empty for JSON files, which are
/// taken exactly as written).
pub fn load_anatomy_with_report(
    path: impl AsRef<Path>,
) -> Result<(Anatomy, super::ImportReport), AnatomyError> {
    let path = path.as_ref();
    if path.is_dir() {
        return super::slicer::load_slicer_folder_with_report(
            path,
            &super::SlicerOptions::default(),
        );
    }
    load_anatomy(path).map(|a| (a, super::ImportReport::default()))
}

/// Converts a toml error to [`AnatomyError::Toml`] / [`AnatomyError::UnknownKey`].
pub(crate) fn toml_error(e: &toml::de::Error, text: &str, path: &Path) -> AnatomyError {
    let (line, column) = e.span().map_or((0, 0), |s| line_column(text, s.start));
    let message = e.message().to_string();
    if let Some(rest) = message.strip_prefix("unknown field `")
        && let Some(end) = rest.find('`')
    {
        return AnatomyError::UnknownKey {
            path: Some(path.to_path_buf()),
            key: rest[..end].to_string(),
            line,
            column,
        };
    }
    AnatomyError::Toml {
        path: path.to_path_buf(),
        line,
        column,
        message,
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::anatomy::{AnatomyKind, generate};

    #[test]
    fn round_trip_string() {
        for k in AnatomyKind::ALL {
            let a = generate(k, Some(3));
            let text = a.to_json_string().unwrap();
            let b = Anatomy::from_json_str(&text).unwrap();
            assert_eq!(a.branches.len(), b.branches.len());
            assert_eq!(b.to_json_string().unwrap(), text);
            let c = Anatomy::from_json_str(&b.to_json_string().unwrap()).unwrap();
            assert_eq!(b, c, "second round trip is exact");
        }
    }

    #[test]
    fn cycle_and_dangling_are_reported() {
        let mk = |name: &str, parent: Option<&str>| NamedBranch {
            name: name.into(),
            parent: parent.map(Into::into),
            attach_arc_mm: parent.map(|_| 0.0),
            points_mm: vec![Vector3::zeros(), Vector3::x()],
            radii_mm: vec![1.0, 1.0],
        };
        let e =
            resolve_tree(vec![mk("r", None), mk("a", Some("b")), mk("b", Some("a"))]).unwrap_err();
        assert!(matches!(e, AnatomyError::Cycle { .. }), "{e}");
        let e = resolve_tree(vec![mk("r", None), mk("a", Some("zz"))]).unwrap_err();
        assert!(e.to_string().contains("`zz`"), "{e}");
        let ok = resolve_tree(vec![mk("c", Some("a")), mk("a", Some("r")), mk("r", None)]).unwrap();
        let names: Vec<&str> = ok.iter().map(|b| b.name.as_str()).collect();
        assert_eq!(names, ["r", "a", "c"]);
        assert_eq!(ok[2].attach.as_ref().unwrap().parent, 1);
    }
}
