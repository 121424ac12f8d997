//! 3D Slicer `.mrk.json` curve folders, as public endovascular benchmarks ship centrelines.
//!
//! A folder holds one or more `*.mrk.json` files (each `Curve` markup in them is a branch, named by
//! its `name`, else the file stem) and a side file `anatomy.toml` with the name, wire, insertion and
//! targets. Points are converted to RAS (LPS `x` and `y` negated) unless `coordinate_system_out =
//! "LPS"`; lengths to mm. A curve whose first point lies within `attach_tolerance_mm` (default 2) of
//! another curve's centreline becomes that curve's child at the nearest arc length, and its first
//! point is moved onto that centreline point. The one curve that is nobody's child is the root.

use super::error::line_column;
use super::io::{NamedBranch, resolve_tree, toml_error};
use super::{Anatomy, AnatomyError, Branch, Target};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Default distance within which a curve's first point attaches to another curve, mm.
pub const DEFAULT_SLICER_ATTACH_TOLERANCE_MM: f64 = 2.0;

/// Options for [`load_slicer_folder`].
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlicerOptions {
    /// Overrides `attach_tolerance_mm` of `anatomy.toml` (and its default of 2 mm) when set.
    pub attach_tolerance_mm: Option<f64>,
}

/// `anatomy.toml` in a Slicer folder.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SideFile {
    #[serde(default)]
    name: Option<String>,
    #[serde(default)]
    wire: Option<String>,
    insertion: SideInsertion,
    #[serde(default)]
    targets: Vec<SideTarget>,
    #[serde(default)]
    attach_tolerance_mm: Option<f64>,
    #[serde(default)]
    coordinate_system_out: Option<String>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SideInsertion {
    point_mm: [f64; 3],
    direction: [f64; 3],
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SideTarget {
    name: String,
    branch: String,
    arc_mm: f64,
}

// Slicer files carry many keys; only these are read, the rest are ignored.
#[derive(Debug, Deserialize)]
struct MarkupsFile {
    #[serde(default)]
    markups: Vec<Markup>,
}

#[derive(Debug, Deserialize)]
struct Markup {
    #[serde(rename = "type", default)]
    kind: Option<String>,
    #[serde(rename = "coordinateSystem", default)]
    coordinate_system: Option<String>,
    #[serde(rename = "coordinateUnits", default)]
    coordinate_units: Option<String>,
    #[serde(default)]
    name: Option<String>,
    #[serde(rename = "controlPoints", default)]
    control_points: Vec<ControlPoint>,
    #[serde(default)]
    measurements: Vec<Measurement>,
}

#[derive(Debug, Deserialize)]
struct ControlPoint {
    #[serde(default)]
    position: Option<[f64; 3]>,
}

#[derive(Debug, Deserialize)]
struct Measurement {
    #[serde(default)]
    name: Option<String>,
    #[serde(rename = "controlPointValues", default)]
    control_point_values: Option<Vec<f64>>,
}

#[derive(Clone, Copy, PartialEq)]
enum Frame {
    Ras,
    Lps,
}

fn parse_frame(s: &str) -> Option<Frame> {
    match s.trim().to_ascii_uppercase().as_str() {
        "RAS" => Some(Frame::Ras),
        "LPS" => Some(Frame::Lps),
        _ => None,
    }
}

struct Curve {
    name: String,
    file: PathBuf,
    points_mm: Vec<Vector3<f64>>,
    radii_mm: Vec<f64>,
}

fn read_curves(file: &Path, out_frame: Frame) -> Result<Vec<Curve>, AnatomyError> {
    let text = std::fs::read_to_string(file).map_err(|source| AnatomyError::Io {
        path: file.to_path_buf(),
        source,
    })?;
    let doc: MarkupsFile = serde_json::from_str(&text)
        .map_err(|e| AnatomyError::from_json(&e, Some(file.to_path_buf())))?;
    let stem = file
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .map(|f| strip_suffix_ci(&f, ".mrk.json").to_string())
        .unwrap_or_default();
    let slicer_err = |message: String| AnatomyError::Slicer {
        path: file.to_path_buf(),
        message,
    };
    let mut curves = Vec::new();
    for m in doc.markups {
        if !m
            .kind
            .as_deref()
            .is_some_and(|k| k.eq_ignore_ascii_case("curve"))
        {
            continue;
        }
        let name = m
            .name
            .filter(|n| !n.trim().is_empty())
            .unwrap_or_else(|| stem.clone());
        // Slicer writes LPS by default since 4.11.
        let cs = m.coordinate_system.as_deref().unwrap_or("LPS");
        let Some(in_frame) = parse_frame(cs) else {
            return Err(slicer_err(format!(
                "curve `{name}`: coordinateSystem `{cs}` is not LPS or RAS"
            )));
        };
        let units = m.coordinate_units.as_deref().unwrap_or("mm");
        let scale = match units.trim() {
            "mm" => 1.0,
            "cm" => 10.0,
            "m" => 1000.0,
            "um" => 0.001,
            other => {
                return Err(slicer_err(format!(
                    "curve `{name}`: coordinateUnits `{other}` is not mm, cm, m or um"
                )));
            }
        };
        let flip = if in_frame == out_frame { 1.0 } else { -1.0 };
        let mut points = Vec::with_capacity(m.control_points.len());
        for (i, cp) in m.control_points.iter().enumerate() {
            let Some(p) = cp.position else {
                return Err(slicer_err(format!(
                    "curve `{name}` control point {i} has no position"
                )));
            };
            points.push(Vector3::new(
                flip * p[0] * scale,
                flip * p[1] * scale,
                p[2] * scale,
            ));
        }
        let radius = m.measurements.iter().find(|me| {
            me.name
                .as_deref()
                .is_some_and(|n| n.trim().eq_ignore_ascii_case("radius"))
                && me.control_point_values.is_some()
        });
        let Some(values) = radius.and_then(|r| r.control_point_values.clone()) else {
            return Err(AnatomyError::SlicerMissingRadius {
                path: file.to_path_buf(),
                curve: name,
            });
        };
        if values.len() != points.len() {
            return Err(slicer_err(format!(
                "curve `{name}` has {} control points but {} radius values",
                points.len(),
                values.len()
            )));
        }
        let radii = values.into_iter().map(|r| r * scale).collect();
        curves.push(Curve {
            name,
            file: file.to_path_buf(),
            points_mm: points,
            radii_mm: radii,
        });
    }
    if curves.is_empty() {
        return Err(slicer_err("no markup of type `Curve`".into()));
    }
    Ok(curves)
}

fn strip_suffix_ci<'a>(s: &'a str, suffix: &str) -> &'a str {
    if s.len() >= suffix.len() && s.is_char_boundary(s.len() - suffix.len()) {
        let (head, tail) = s.split_at(s.len() - suffix.len());
        if tail.eq_ignore_ascii_case(suffix) {
            return head;
        }
    }
    s
}

/// Loads a Slicer folder (see the module docs). Errors name the file (or the folder).
pub fn load_slicer_folder(
    dir: impl AsRef<Path>,
    options: &SlicerOptions,
) -> Result<Anatomy, AnatomyError> {
    let dir = dir.as_ref();
    let side_path = dir.join("anatomy.toml");
    let side_text = std::fs::read_to_string(&side_path).map_err(|source| AnatomyError::Io {
        path: side_path.clone(),
        source,
    })?;
    let side: SideFile =
        toml::from_str(&side_text).map_err(|e| toml_error(&e, &side_text, &side_path))?;
    let out_frame = match side.coordinate_system_out.as_deref() {
        None => Frame::Ras,
        Some(s) => parse_frame(s).ok_or_else(|| {
            let (line, column) = side_text
                .find("coordinate_system_out")
                .map_or((0, 0), |i| line_column(&side_text, i));
            AnatomyError::Toml {
                path: side_path.clone(),
                line,
                column,
                message: format!("coordinate_system_out `{s}` is not RAS or LPS"),
            }
        })?,
    };
    let tol = options
        .attach_tolerance_mm
        .or(side.attach_tolerance_mm)
        .unwrap_or(DEFAULT_SLICER_ATTACH_TOLERANCE_MM);
    if !(tol.is_finite() && tol >= 0.0) {
        return Err(AnatomyError::Slicer {
            path: side_path.clone(),
            message: format!("attach_tolerance_mm must be finite and >= 0, got {tol}"),
        });
    }

    let entries = std::fs::read_dir(dir).map_err(|source| AnatomyError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut files: Vec<PathBuf> = Vec::new();
    for e in entries {
        let e = e.map_err(|source| AnatomyError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let p = e.path();
        let is_markup = p.file_name().is_some_and(|f| {
            f.to_string_lossy()
                .to_ascii_lowercase()
                .ends_with(".mrk.json")
        });
        if is_markup && p.is_file() {
            files.push(p);
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(AnatomyError::Slicer {
            path: dir.to_path_buf(),
            message: "no *.mrk.json files".into(),
        });
    }
    let mut curves = Vec::new();
    for f in &files {
        curves.extend(read_curves(f, out_frame)?);
    }
    for (i, c) in curves.iter().enumerate() {
        if let Some(j) = curves[..i].iter().position(|o| o.name == c.name) {
            return Err(AnatomyError::Slicer {
                path: c.file.clone(),
                message: format!(
                    "curve name `{}` is also used in {}",
                    c.name,
                    curves[j].file.display()
                ),
            });
        }
    }

    // Parent of each curve: the nearest other centreline within tolerance of its first point,
    // preferring attachments past the other curve's start (siblings share a start point).
    let polylines: Vec<Branch> = curves
        .iter()
        .map(|c| {
            Branch::new(
                c.name.clone(),
                c.points_mm.clone(),
                c.radii_mm.clone(),
                None,
            )
        })
        .collect();
    let mut parent: Vec<Option<(usize, f64)>> = vec![None; curves.len()];
    for (i, c) in curves.iter().enumerate() {
        let Some(p0) = c.points_mm.first() else {
            continue;
        };
        let mut best: Option<(bool, f64, usize, f64)> = None;
        for (j, o) in polylines.iter().enumerate() {
            if i == j || o.points_mm.is_empty() {
                continue;
            }
            let (arc, dist) = o.project(p0);
            if dist.is_nan() || dist > tol {
                continue;
            }
            let at_start = arc <= tol;
            let key = (at_start, dist, j, arc);
            let better = match best {
                None => true,
                Some(b) => (key.0, key.1) < (b.0, b.1),
            };
            if better {
                best = Some(key);
            }
        }
        parent[i] = best.map(|(_, _, j, arc)| (j, arc));
    }
    let roots: Vec<String> = (0..curves.len())
        .filter(|&i| parent[i].is_none())
        .map(|i| curves[i].name.clone())
        .collect();
    if roots.len() > 1 {
        return Err(AnatomyError::SlicerRoots {
            path: dir.to_path_buf(),
            roots,
        });
    }

    let named: Vec<NamedBranch> = curves
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let mut points = c.points_mm.clone();
            let (pname, arc) = match parent[i] {
                Some((j, arc)) => {
                    let (on, _) = polylines[j].at_arc(arc);
                    if let Some(first) = points.first_mut() {
                        *first = on;
                    }
                    (Some(curves[j].name.clone()), Some(arc))
                }
                None => (None, None),
            };
            NamedBranch {
                name: c.name.clone(),
                parent: pname,
                attach_arc_mm: arc,
                points_mm: points,
                radii_mm: c.radii_mm.clone(),
            }
        })
        .collect();
    let branches = match resolve_tree(named) {
        Ok(b) => b,
        Err(AnatomyError::MissingParent { .. }) => {
            return Err(AnatomyError::SlicerRoots {
                path: dir.to_path_buf(),
                roots,
            });
        }
        Err(e) => return Err(e.in_file(dir)),
    };
    let mut targets = Vec::with_capacity(side.targets.len());
    for t in side.targets {
        let Some(branch) = branches.iter().position(|b| b.name == t.branch) else {
            return Err(AnatomyError::TargetBranchMissing {
                target: t.name,
                branch: t.branch,
            }
            .in_file(&side_path));
        };
        targets.push(Target {
            name: t.name,
            branch,
            arc_mm: t.arc_mm,
        });
    }
    let name = side.name.unwrap_or_else(|| {
        dir.file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_else(|| "slicer".into())
    });
    let p = side.insertion.point_mm;
    let d = side.insertion.direction;
    let mut a = Anatomy {
        name,
        branches,
        insertion_mm: Vector3::new(p[0], p[1], p[2]),
        insertion_dir: Vector3::new(d[0], d[1], d[2]),
        targets,
        wire: side.wire.unwrap_or_else(|| "0.035".into()),
    };
    a.normalize_and_validate().map_err(|e| e.in_file(dir))?;
    Ok(a)
}

/// Writes `anatomy`'s branches as one Slicer `.mrk.json` curve file each (coordinate system
/// `frame`, `"RAS"` or `"LPS"`; the anatomy is taken to be RAS) plus `anatomy.toml`, into `dir`.
/// The inverse of [`load_slicer_folder`] for trees whose children start on their parent.
pub fn write_slicer_folder(
    anatomy: &Anatomy,
    dir: impl AsRef<Path>,
    frame: &str,
) -> Result<(), AnatomyError> {
    let dir = dir.as_ref();
    anatomy.validate().map_err(|e| e.in_file(dir))?;
    let Some(fr) = parse_frame(frame) else {
        return Err(AnatomyError::Slicer {
            path: dir.to_path_buf(),
            message: format!("frame `{frame}` is not RAS or LPS"),
        });
    };
    let flip = if fr == Frame::Ras { 1.0 } else { -1.0 };
    std::fs::create_dir_all(dir).map_err(|source| AnatomyError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    for (i, b) in anatomy.branches.iter().enumerate() {
        let cps: Vec<serde_json::Value> = b
            .points_mm
            .iter()
            .enumerate()
            .map(|(k, p)| {
                serde_json::json!({
                    "id": (k + 1).to_string(),
                    "label": format!("{}-{}", b.name, k + 1),
                    "position": [flip * p.x, flip * p.y, p.z],
                    "positionStatus": "defined"
                })
            })
            .collect();
        let doc = serde_json::json!({
            "@schema": "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.3.json#",
            "markups": [{
                "type": "Curve",
                "coordinateSystem": if fr == Frame::Ras { "RAS" } else { "LPS" },
                "coordinateUnits": "mm",
                "name": b.name,
                "controlPoints": cps,
                "measurements": [{
                    "name": "Radius",
                    "enabled": true,
                    "units": "mm",
                    "controlPointValues": b.radii_mm,
                }]
            }]
        });
        let text = serde_json::to_string_pretty(&doc).map_err(|e| AnatomyError::Slicer {
            path: dir.to_path_buf(),
            message: format!("cannot encode curve `{}`: {e}", b.name),
        })?;
        super::io::write_atomic(
            &dir.join(format!("{:02}_{}.mrk.json", i, b.name)),
            text.as_bytes(),
        )?;
    }
    let mut toml_text = String::new();
    let q = |s: &str| serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into());
    toml_text.push_str(&format!(
        "name = {}\nwire = {}\n",
        q(&anatomy.name),
        q(&anatomy.wire)
    ));
    let (p, d) = (anatomy.insertion_mm, anatomy.insertion_dir);
    toml_text.push_str(&format!(
        "\n[insertion]\npoint_mm = [{}, {}, {}]\ndirection = [{}, {}, {}]\n",
        p.x, p.y, p.z, d.x, d.y, d.z
    ));
    for t in &anatomy.targets {
        let branch = anatomy
            .branches
            .get(t.branch)
            .map_or("", |b| b.name.as_str());
        toml_text.push_str(&format!(
            "\n[[targets]]\nname = {}\nbranch = {}\narc_mm = {}\n",
            q(&t.name),
            q(branch),
            t.arc_mm
        ));
    }
    super::io::write_atomic(&dir.join("anatomy.toml"), toml_text.as_bytes())
}
