//! 3D Slicer `.mrk.json` curve folders, as public endovascular benchmarks ship centrelines.
//!
//! A folder holds one or more `*.mrk.json` files (each `Curve` markup in them is a curve, named by
//! its `name`, else its `label`, else the shared prefix of its control-point labels, else the file
//! stem) and a side file `anatomy.toml` with the insertion and the targets (and optionally the name,
//! wire, frames, attach tolerance and conditioning). Points are converted to RAS (LPS `x` and `y`
//! negated) unless `coordinate_system_out = "LPS"`; lengths to mm. The tree is then built and rooted
//! at the insertion by [`super::import`]: curves are joined where one's end lies within
//! `attach_tolerance_mm` (default 3) of another's centreline, split and reversed as needed, pieces
//! behind the insertion or unconnected are dropped with a note, loops are cut with a warning, and
//! every branch is conditioned ([`super::condition`]).

use super::condition::ConditioningOptions;
use super::error::line_column;
use super::import::{ImportInput, ImportReport, RawCurve, TargetSpec, TargetWhere, build_tree};
use super::io::toml_error;
use super::{Anatomy, AnatomyError, Branch};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Default distance within which a curve's first point attaches to another curve, mm.
pub const DEFAULT_SLICER_ATTACH_TOLERANCE_MM: f64 = 3.0;

/// Options for [`load_slicer_folder`].
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlicerOptions {
    /// Overrides `attach_tolerance_mm` of `anatomy.toml` (and its default of 3 mm) when set.
    pub attach_tolerance_mm: Option<f64>,
    /// Overrides the `[conditioning]` section of `anatomy.toml` (default: on) when set.
    pub conditioning: Option<ConditioningOptions>,
}

/// `anatomy.toml` in a Slicer folder.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SideFile {
    #[serde(default)]
    name: Option<String>,
    #[serde(default)]
    wire: Option<String>,
    #[serde(default)]
    frame: Option<String>,
    insertion: SideInsertion,
    #[serde(default)]
    targets: Vec<SideTarget>,
    #[serde(default)]
    attach_tolerance_mm: Option<f64>,
    #[serde(default)]
    coordinate_system_out: Option<String>,
    #[serde(default)]
    conditioning: Option<ConditioningOptions>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SideInsertion {
    point_mm: [f64; 3],
    #[serde(default)]
    direction: Option<[f64; 3]>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SideTarget {
    name: String,
    #[serde(default)]
    branch: Option<String>,
    #[serde(default)]
    arc_mm: Option<f64>,
    #[serde(default)]
    point_mm: Option<[f64; 3]>,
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
    #[serde(default)]
    label: Option<String>,
    #[serde(rename = "controlPoints", default)]
    control_points: Vec<ControlPoint>,
    #[serde(default)]
    measurements: Vec<Measurement>,
}

#[derive(Debug, Deserialize)]
struct ControlPoint {
    #[serde(default)]
    position: Option<[f64; 3]>,
    #[serde(default)]
    label: Option<String>,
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

/// The shared prefix of control-point labels such as `LSA-1`, `LSA-2`, ... (`LSA`), if any.
fn label_prefix(cps: &[ControlPoint]) -> Option<String> {
    let mut prefix: Option<String> = None;
    for cp in cps {
        let l = cp.label.as_deref()?.trim();
        let stem = l
            .trim_end_matches(|c: char| c.is_ascii_digit())
            .trim_end_matches(['-', '_', ' '])
            .to_string();
        if stem.is_empty() {
            return None;
        }
        match &prefix {
            None => prefix = Some(stem),
            Some(p) if *p == stem => {}
            Some(_) => return None,
        }
    }
    prefix
}

fn read_curves(file: &Path, out_frame: Frame) -> Result<Vec<RawCurve>, AnatomyError> {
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
            .clone()
            .filter(|n| !n.trim().is_empty())
            .or_else(|| m.label.clone().filter(|n| !n.trim().is_empty()))
            .or_else(|| label_prefix(&m.control_points))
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
        curves.push(RawCurve {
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
    load_slicer_folder_with_report(dir, options).map(|(a, _)| a)
}

fn markup_files(dir: &Path) -> Result<Vec<PathBuf>, AnatomyError> {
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
    Ok(files)
}

/// A filled-in `anatomy.toml` template for a folder without one: the curves found, and the most
/// inferior curve end as a guess for a femoral insertion.
fn side_file_template(dir: &Path) -> String {
    let folder = dir
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_else(|| "my-case".into());
    let mut curves: Vec<RawCurve> = Vec::new();
    if let Ok(files) = markup_files(dir) {
        for f in files {
            if let Ok(c) = read_curves(&f, Frame::Lps) {
                curves.extend(c);
            }
        }
    }
    let mut lowest: Option<(Vector3<f64>, String)> = None;
    for c in &curves {
        for p in [c.points_mm.first(), c.points_mm.last()]
            .into_iter()
            .flatten()
        {
            if lowest.as_ref().is_none_or(|(q, _)| p.z < q.z) {
                lowest = Some((*p, c.name.clone()));
            }
        }
    }
    let (ins, ins_note) = match &lowest {
        Some((p, n)) => (
            format!("[{:.1}, {:.1}, {:.1}]", p.x, p.y, p.z),
            format!("the most inferior curve end (of `{n}`): replace it with your access point"),
        ),
        None => ("[0.0, 0.0, 0.0]".into(), "your access point".into()),
    };
    let first = curves
        .first()
        .map_or("CURVE_NAME".to_string(), |c| c.name.clone());
    let mut t = format!(
        "name = \"{folder}\"\n\
         wire = \"0.035\"             # \"0.014\" (coronary, neuro) or \"0.035\" (aortic, peripheral)\n\
         frame = \"LPS\"              # frame of the points in this file: \"LPS\" (Slicer's default) or \"RAS\"\n\
         \n\
         [insertion]                # where the wire enters (the sheath tip); the tree is rooted at the\n\
         point_mm = {ins}           # nearest centreline point; here {ins_note}\n\
         # direction = [0.0, 0.0, 1.0]  # needed only where several vessels meet at that point\n\
         \n\
         [[targets]]                # one or more\n\
         name = \"target-1\"\n\
         branch = \"{first}\"         # a curve name (listed below) ...\n\
         arc_mm = 20.0              # ... and the arc length along it, as the curve runs in its file;\n\
         # point_mm = [x, y, z]     # or instead a point: the nearest centreline point (of `branch` if given)\n\
         \n\
         # optional: attach_tolerance_mm = 3.0, coordinate_system_out = \"RAS\",\n\
         # [conditioning] enabled = true, spacing_mm = 1.0, smoothing_mm = 0.0, max_offset_radius_fraction = 0.5\n\
         #\n\
         # curves found (LPS, mm):\n"
    );
    for c in &curves {
        let len = Branch::new(
            c.name.clone(),
            c.points_mm.clone(),
            c.radii_mm.clone(),
            None,
        )
        .length_mm();
        let (lo, hi) = c
            .radii_mm
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), &r| {
                (lo.min(r), hi.max(r))
            });
        let end = |p: Option<&Vector3<f64>>| p.copied().unwrap_or_else(Vector3::zeros);
        let (a, b) = (end(c.points_mm.first()), end(c.points_mm.last()));
        t.push_str(&format!(
            "#   {:20} {:7.1} mm, radius {:.1}-{:.1} mm, from ({:.1}, {:.1}, {:.1}) to ({:.1}, {:.1}, {:.1})\n",
            format!("`{}`", c.name),
            len,
            lo,
            hi,
            a.x,
            a.y,
            a.z,
            b.x,
            b.y,
            b.z
        ));
    }
    t
}

/// [`load_slicer_folder`], also returning what the import did (dropped pieces, cut loops, notes).
pub fn load_slicer_folder_with_report(
    dir: impl AsRef<Path>,
    options: &SlicerOptions,
) -> Result<(Anatomy, ImportReport), AnatomyError> {
    let dir = dir.as_ref();
    let side_path = dir.join("anatomy.toml");
    let side_text = match std::fs::read_to_string(&side_path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound && dir.is_dir() => {
            return Err(AnatomyError::SlicerNoSideFile {
                path: side_path.clone(),
                template: side_file_template(dir),
            });
        }
        Err(source) => {
            return Err(AnatomyError::Io {
                path: side_path.clone(),
                source,
            });
        }
    };
    let side: SideFile =
        toml::from_str(&side_text).map_err(|e| toml_error(&e, &side_text, &side_path))?;
    let key_err = |key: &str, message: String| {
        let (line, column) = side_text
            .find(key)
            .map_or((0, 0), |i| line_column(&side_text, i));
        AnatomyError::Toml {
            path: side_path.clone(),
            line,
            column,
            message,
        }
    };
    let out_frame = match side.coordinate_system_out.as_deref() {
        None => Frame::Ras,
        Some(s) => parse_frame(s).ok_or_else(|| {
            key_err(
                "coordinate_system_out",
                format!("coordinate_system_out `{s}` is not RAS or LPS"),
            )
        })?,
    };
    let in_frame = match side.frame.as_deref() {
        None => out_frame,
        Some(s) => parse_frame(s)
            .ok_or_else(|| key_err("frame", format!("frame `{s}` is not RAS or LPS")))?,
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
    let conditioning = options
        .conditioning
        .clone()
        .or(side.conditioning.clone())
        .unwrap_or_default();
    conditioning
        .check()
        .map_err(|m| key_err("[conditioning]", m))?;
    let files = markup_files(dir)?;
    let mut curves = Vec::new();
    for f in &files {
        curves.extend(read_curves(f, out_frame)?);
    }
    for (i, c) in curves.iter().enumerate() {
        if let Some(first) = curves.iter().take(i).find(|o| o.name == c.name) {
            return Err(AnatomyError::Slicer {
                path: c.file.clone(),
                message: format!(
                    "curve name `{}` is also used in {}",
                    c.name,
                    first.file.display()
                ),
            });
        }
    }
    let flip = if in_frame == out_frame { 1.0 } else { -1.0 };
    let conv = |p: [f64; 3]| Vector3::new(flip * p[0], flip * p[1], p[2]);
    let mut targets = Vec::with_capacity(side.targets.len());
    for t in side.targets {
        let place = match (t.point_mm, t.branch, t.arc_mm) {
            (Some(p), branch, None) => TargetWhere::Point {
                point_mm: conv(p),
                curve: branch,
            },
            (None, Some(curve), Some(arc_mm)) => TargetWhere::CurveArc { curve, arc_mm },
            _ => {
                return Err(key_err(
                    &t.name,
                    format!(
                        "target `{}` needs either point_mm (and optionally branch) or branch and arc_mm",
                        t.name
                    ),
                ));
            }
        };
        targets.push(TargetSpec {
            name: t.name,
            place,
        });
    }
    if targets.is_empty() {
        return Err(AnatomyError::NoTargets.in_file(&side_path));
    }
    let dir_v = side
        .insertion
        .direction
        .map(&conv)
        .map(|d| {
            d.try_normalize(1e-12).ok_or_else(|| {
                AnatomyError::BadInsertionDirection {
                    value: [d.x, d.y, d.z],
                }
                .in_file(&side_path)
            })
        })
        .transpose()?;
    let name = side.name.unwrap_or_else(|| {
        dir.file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_else(|| "slicer".into())
    });
    let insertion = conv(side.insertion.point_mm);
    if !insertion.iter().all(|v| v.is_finite()) {
        return Err(AnatomyError::NonFiniteInsertion {
            value: [insertion.x, insertion.y, insertion.z],
        }
        .in_file(&side_path));
    }
    let input = ImportInput {
        name,
        wire: side.wire.unwrap_or_else(|| "0.035".into()),
        curves,
        insertion_mm: insertion,
        insertion_dir: dir_v,
        targets,
        attach_tolerance_mm: tol,
        conditioning,
    };
    build_tree(input, dir).map_err(|e| e.in_file(dir))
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
