//! A writer that turns any anatomy into a *realistic* 3D Slicer centreline export, the kind a
//! researcher gets out of a segmentation: test data for the importer and for the wire.
//!
//! What it does to the clean tree (each from the seed, deterministically):
//! - resamples every branch at `spacing_mm` (1 mm) and jitters every point perpendicular to the
//!   centreline by up to a per-curve amplitude drawn in `jitter_mm` (0.2–0.5 mm; never more than 35 %
//!   of the local radius), and the radii by ±`radius_noise` (5 %);
//! - starts every child curve `start_offset_mm` (0.5–1.8 mm, at most 60 % of the parent's radius) off
//!   its parent's centreline;
//! - extends the root `behind_mm` (30 mm) behind the insertion, with a side branch on that piece
//!   (both unreachable from the insertion: the importer must drop them);
//! - writes the root from its far end toward the insertion (an export rooted at the aortic root, not
//!   at the access) and each other curve reversed with probability `reverse_fraction`;
//! - writes LPS coordinates, one curve per file named `Centerline_NN.mrk.json` in shuffled order (the
//!   file stem says nothing); two curves in three carry their name as the markup `name`, the others
//!   only in their control-point labels (`NAME-1`, `NAME-2`, ...);
//! - writes `anatomy.toml` as a user would: `frame = "LPS"`, the insertion `insertion_offset_mm`
//!   (1 mm) off the centreline with its direction, and each target as a point on its branch.

use super::io::write_atomic;
use super::{Anatomy, AnatomyError, Branch};
use crate::rng::SplitMix64;
use nalgebra::Vector3;
use std::path::Path;

/// Options of [`write_realistic_slicer_export`].
#[derive(Debug, Clone, PartialEq)]
pub struct RealisticExport {
    /// Seed of every random choice.
    pub seed: u64,
    /// Spacing of the written points, mm.
    pub spacing_mm: f64,
    /// Range of the per-curve jitter amplitude, mm.
    pub jitter_mm: (f64, f64),
    /// Relative radius noise per point.
    pub radius_noise: f64,
    /// Range of the offset of a child curve's start from its parent's centreline, mm.
    pub start_offset_mm: (f64, f64),
    /// Probability that a non-root curve is written from its distal end.
    pub reverse_fraction: f64,
    /// Length of vessel written behind the insertion, mm (0: none).
    pub behind_mm: f64,
    /// Distance of the written insertion point from the centreline, mm.
    pub insertion_offset_mm: f64,
}

impl Default for RealisticExport {
    fn default() -> Self {
        Self {
            seed: 1,
            spacing_mm: 1.0,
            jitter_mm: (0.2, 0.5),
            radius_noise: 0.05,
            start_offset_mm: (0.5, 1.8),
            reverse_fraction: 0.3,
            behind_mm: 30.0,
            insertion_offset_mm: 1.0,
        }
    }
}

impl RealisticExport {
    /// The defaults with another seed.
    pub fn with_seed(seed: u64) -> Self {
        Self {
            seed,
            ..Self::default()
        }
    }
}

fn perpendicular_unit(t: &Vector3<f64>, rng: &mut SplitMix64) -> Vector3<f64> {
    let a = super::curve::any_perpendicular(t);
    let b = t.cross(&a);
    let phi = rng.range(0.0, std::f64::consts::TAU);
    a * phi.cos() + b * phi.sin()
}

fn lps(p: &Vector3<f64>) -> [f64; 3] {
    [-p.x, -p.y, p.z]
}

fn curve_json(
    name: Option<&str>,
    label: &str,
    points: &[Vector3<f64>],
    radii: &[f64],
) -> serde_json::Value {
    let cps: Vec<serde_json::Value> = points
        .iter()
        .enumerate()
        .map(|(k, p)| {
            serde_json::json!({
                "id": (k + 1).to_string(),
                "label": format!("{label}-{}", k + 1),
                "description": "",
                "associatedNodeID": "",
                "position": lps(p),
                "orientation": [-1.0, -0.0, -0.0, -0.0, -1.0, -0.0, 0.0, 0.0, 1.0],
                "selected": true,
                "locked": false,
                "visibility": true,
                "positionStatus": "defined"
            })
        })
        .collect();
    serde_json::json!({
        "@schema": "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.3.json#",
        "markups": [{
            "type": "Curve",
            "coordinateSystem": "LPS",
            "coordinateUnits": "mm",
            "locked": false,
            "fixedNumberOfControlPoints": false,
            "labelFormat": "%N-%d",
            "lastUsedControlPointNumber": points.len(),
            "name": name.unwrap_or(""),
            "controlPoints": cps,
            "measurements": [
                {"name": "length", "enabled": false, "units": "mm", "printFormat": "%-#4.4g%s"},
                {"name": "Radius", "enabled": true, "units": "mm", "controlPointValues": radii}
            ],
            "display": {"visibility": true, "opacity": 1.0, "color": [0.4, 1.0, 1.0]}
        }]
    })
}

/// Resampled, jittered points and noisy radii of a branch (first point left exact).
fn resample_jitter(
    b: &Branch,
    opts: &RealisticExport,
    rng: &mut SplitMix64,
) -> (Vec<Vector3<f64>>, Vec<f64>) {
    let len = b.length_mm();
    let n = ((len / opts.spacing_mm.max(0.1)).ceil() as usize).max(1);
    let amp = rng.range(opts.jitter_mm.0, opts.jitter_mm.1.max(opts.jitter_mm.0));
    let mut pts = Vec::with_capacity(n + 1);
    let mut rad = Vec::with_capacity(n + 1);
    for k in 0..=n {
        let arc = len * k as f64 / n as f64;
        let (p, r) = b.at_arc(arc);
        let t = b.tangent_at_arc(arc);
        let q = if k == 0 {
            p
        } else {
            let m = amp.min(0.35 * r) * rng.uniform().sqrt();
            p + perpendicular_unit(&t, rng) * m
        };
        pts.push(q);
        rad.push(r * (1.0 + opts.radius_noise * rng.range(-1.0, 1.0)));
    }
    (pts, rad)
}

/// Writes `anatomy` (RAS) as a realistic Slicer export into `dir` (see the module docs). Files
/// already in `dir` named `Centerline_*.mrk.json` or `anatomy.toml` are replaced.
pub fn write_realistic_slicer_export(
    anatomy: &Anatomy,
    dir: impl AsRef<Path>,
    opts: &RealisticExport,
) -> Result<(), AnatomyError> {
    let dir = dir.as_ref();
    anatomy.validate().map_err(|e| e.in_file(dir))?;
    std::fs::create_dir_all(dir).map_err(|source| AnatomyError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    // Stale curve files from an earlier export would join the tree.
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with("Centerline_") && name.ends_with(".mrk.json") {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    let mut rng = SplitMix64::new(opts.seed ^ 0xE4_9047);
    // (name, points, radii) of every curve to write.
    let mut curves: Vec<(String, Vec<Vector3<f64>>, Vec<f64>)> = Vec::new();
    for (i, b) in anatomy.branches.iter().enumerate() {
        let (mut pts, rad) = resample_jitter(b, opts, &mut rng);
        if let Some(att) = &b.attach
            && let Some(parent) = anatomy.branches.get(att.parent)
            && !pts.is_empty()
        {
            let parent_r = parent.at_arc(att.arc_mm).1;
            let t = b.tangent_at_arc(0.5);
            let lo = opts.start_offset_mm.0.min(0.6 * parent_r);
            let hi = opts.start_offset_mm.1.min(0.6 * parent_r).max(lo);
            let offset = perpendicular_unit(&t, &mut rng) * rng.range(lo, hi);
            if let Some(p0) = pts.first_mut() {
                *p0 += offset;
            }
        }
        let (mut pts, mut rad) = (pts, rad);
        if i == 0
            && opts.behind_mm > 0.0
            && let (Some(&p0), Some(&r0)) = (pts.first(), b.radii_mm.first())
        {
            // The vessel continues behind the insertion.
            let d = anatomy.insertion_dir;
            let m = (opts.behind_mm / opts.spacing_mm).ceil().max(1.0) as usize;
            let mut back: Vec<Vector3<f64>> = Vec::with_capacity(m);
            let mut back_r = Vec::with_capacity(m);
            for k in (1..=m).rev() {
                let p = p0 - d * (opts.behind_mm * k as f64 / m as f64);
                let amp = rng.range(opts.jitter_mm.0, opts.jitter_mm.1).min(0.35 * r0);
                back.push(p + perpendicular_unit(&d, &mut rng) * amp * rng.uniform().sqrt());
                back_r.push(r0 * (1.0 + opts.radius_noise * rng.range(-1.0, 1.0)));
            }
            back.extend(pts);
            back_r.extend(rad);
            pts = back;
            rad = back_r;
            // A side branch on that piece (e.g. the contralateral iliac, the profunda).
            let mid = anatomy.insertion_mm - d * (0.5 * opts.behind_mm);
            let side_dir = (-d * 0.5 + super::curve::any_perpendicular(&d))
                .try_normalize(1e-12)
                .unwrap_or(-d);
            let side_len = 0.8 * opts.behind_mm;
            let k = (side_len / opts.spacing_mm).ceil().max(2.0) as usize;
            let side: Vec<Vector3<f64>> = (0..=k)
                .map(|j| mid + side_dir * (side_len * j as f64 / k as f64))
                .collect();
            curves.push((
                format!("{}_behind_branch", b.name),
                side,
                vec![0.5 * r0; k + 1],
            ));
        }
        let reverse = i == 0 || rng.uniform() < opts.reverse_fraction;
        if reverse {
            pts.reverse();
            rad.reverse();
        }
        curves.push((b.name.clone(), pts, rad));
    }
    // Shuffled file numbers.
    let mut slots: Vec<usize> = (0..curves.len()).collect();
    for i in (1..slots.len()).rev() {
        let j = rng.index(i + 1);
        slots.swap(i, j);
    }
    for ((name, pts, rad), slot) in curves.iter().zip(&slots) {
        let named = rng.uniform() < 2.0 / 3.0;
        let doc = if named {
            curve_json(Some(name), "CL", pts, rad)
        } else {
            curve_json(None, name, pts, rad)
        };
        let text = serde_json::to_string_pretty(&doc).map_err(|e| AnatomyError::Slicer {
            path: dir.to_path_buf(),
            message: format!("cannot encode curve `{name}`: {e}"),
        })?;
        write_atomic(
            &dir.join(format!("Centerline_{:02}.mrk.json", slot)),
            text.as_bytes(),
        )?;
    }
    let q = |s: &str| serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into());
    let d = anatomy.insertion_dir;
    let ins =
        anatomy.insertion_mm + perpendicular_unit(&d, &mut rng) * opts.insertion_offset_mm.max(0.0);
    let (pi, di) = (lps(&ins), lps(&d));
    let mut t = format!(
        "# Written by vlpr_sim::anatomy::write_realistic_slicer_export (seed {}).\nname = {}\nwire = {}\nframe = \"LPS\"\n\n[insertion]\npoint_mm = [{:.3}, {:.3}, {:.3}]\ndirection = [{:.6}, {:.6}, {:.6}]\n",
        opts.seed,
        q(&anatomy.name),
        q(&anatomy.wire),
        pi[0],
        pi[1],
        pi[2],
        di[0],
        di[1],
        di[2]
    );
    for tg in &anatomy.targets {
        let Some(b) = anatomy.branches.get(tg.branch) else {
            continue;
        };
        let p = lps(&b.at_arc(tg.arc_mm).0);
        t.push_str(&format!(
            "\n[[targets]]\nname = {}\nbranch = {}\npoint_mm = [{:.3}, {:.3}, {:.3}]\n",
            q(&tg.name),
            q(&b.name),
            p[0],
            p[1],
            p[2]
        ));
    }
    write_atomic(&dir.join("anatomy.toml"), t.as_bytes())
}
