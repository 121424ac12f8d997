//! Vessel trees: named branches (centreline polyline with a lumen radius per point), each attached to
//! a parent branch at an arc length, an insertion point and direction, and named targets.
//!
//! Units are millimetres throughout. A child branch's first point lies on its parent's centreline at
//! `attach.arc_mm` (within [`ATTACH_TOLERANCE_MM`]).

pub mod condition;
pub mod curve;
mod error;
pub mod export;
pub mod generators;
mod import;
mod io;
pub mod path;
pub mod slicer;
mod validate;

pub use condition::ConditioningOptions;
pub use error::AnatomyError;
pub use export::{RealisticExport, write_realistic_slicer_export};
pub use generators::{
    AnatomyKind, ArchType, CarotidParams, CoronaryParams, CoronarySide, Difficulty, RenalParams,
    UnknownAnatomyKind, UnknownDifficulty, generate, generate_tier,
};
pub use import::ImportReport;
pub use io::{FORMAT_NAME, FORMAT_VERSION, load_anatomy, load_anatomy_with_report};
pub use path::{Bifurcation, TargetPath};
pub use slicer::{
    SlicerOptions, load_slicer_folder, load_slicer_folder_with_report, write_slicer_folder,
};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// How far a child's first point may lie from its parent's centreline at the attach arc length.
pub const ATTACH_TOLERANCE_MM: f64 = 1.0;

/// Where a child branch leaves its parent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Attach {
    /// Index of the parent branch in [`Anatomy::branches`].
    pub parent: usize,
    /// Arc length along the parent's centreline where the child starts, mm.
    pub arc_mm: f64,
}

/// One vessel branch.
#[derive(Debug, Clone, PartialEq)]
pub struct Branch {
    /// Unique name, e.g. `"LAD"`.
    pub name: String,
    /// Centreline points, mm, in the anatomy's world frame.
    pub points_mm: Vec<Vector3<f64>>,
    /// Lumen radius at each point, mm.
    pub radii_mm: Vec<f64>,
    /// Parent attachment; `None` for the root branch (index 0).
    pub attach: Option<Attach>,
    /// Cumulative arc length at each point, mm (`cum_arc_mm[0] == 0`).
    pub cum_arc_mm: Vec<f64>,
}

impl Branch {
    /// Builds a branch and computes its cumulative arc lengths.
    pub fn new(
        name: impl Into<String>,
        points_mm: Vec<Vector3<f64>>,
        radii_mm: Vec<f64>,
        attach: Option<Attach>,
    ) -> Self {
        let mut cum = Vec::with_capacity(points_mm.len());
        let mut acc = 0.0;
        let mut prev: Option<&Vector3<f64>> = None;
        for p in &points_mm {
            if let Some(q) = prev {
                acc += (p - q).norm();
            }
            cum.push(acc);
            prev = Some(p);
        }
        Self {
            name: name.into(),
            points_mm,
            radii_mm,
            attach,
            cum_arc_mm: cum,
        }
    }

    /// Total centreline length, mm.
    pub fn length_mm(&self) -> f64 {
        self.cum_arc_mm.last().copied().unwrap_or(0.0)
    }

    /// Centreline point and radius at an arc length (clamped to the branch).
    pub fn at_arc(&self, arc_mm: f64) -> (Vector3<f64>, f64) {
        let n = self.points_mm.len();
        if n == 0 {
            return (Vector3::zeros(), 0.0);
        }
        let a = arc_mm.clamp(0.0, self.length_mm());
        let j = match self.cum_arc_mm.binary_search_by(|c| c.total_cmp(&a)) {
            Ok(j) => j.min(n.saturating_sub(2)),
            Err(j) => j.saturating_sub(1).min(n.saturating_sub(2)),
        };
        let (Some(&[ca, cb]), Some(&[pa, pb]), Some(&[ra, rb])) = (
            self.cum_arc_mm.get(j..j + 2),
            self.points_mm.get(j..j + 2),
            self.radii_mm.get(j..j + 2),
        ) else {
            // One point (or fewer radii than points): the first point.
            return (
                self.points_mm
                    .first()
                    .copied()
                    .unwrap_or_else(Vector3::zeros),
                self.radii_mm.first().copied().unwrap_or(0.0),
            );
        };
        let seg = cb - ca;
        let t = if seg > 0.0 {
            ((a - ca) / seg).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (pa + (pb - pa) * t, ra + (rb - ra) * t)
    }

    /// Nearest point of the centreline to `p`: (arc length, distance), mm.
    pub fn project(&self, p: &Vector3<f64>) -> (f64, f64) {
        if let [p0] = self.points_mm.as_slice() {
            return (0.0, (p - p0).norm());
        }
        let mut best = (0.0, f64::INFINITY);
        for (w, &cum) in self.points_mm.windows(2).zip(&self.cum_arc_mm) {
            let &[a, b] = w else { continue };
            let d = b - a;
            let l2 = d.norm_squared();
            let t = if l2 > 0.0 {
                ((p - a).dot(&d) / l2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let dist = (p - (a + d * t)).norm();
            if dist < best.1 {
                best = (cum + t * l2.sqrt(), dist);
            }
        }
        best
    }

    /// Unit tangent at an arc length.
    pub fn tangent_at_arc(&self, arc_mm: f64) -> Vector3<f64> {
        let (a, _) = self.at_arc(arc_mm - 0.5);
        let (b, _) = self.at_arc(arc_mm + 0.5);
        (b - a).try_normalize(1e-12).unwrap_or_else(Vector3::x)
    }
}

/// A named navigation target: a point on a branch's centreline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Target {
    /// Unique name, e.g. `"LAD_mid"`.
    pub name: String,
    /// Index of the target branch.
    pub branch: usize,
    /// Arc length along the target branch, mm.
    pub arc_mm: f64,
}

/// A vessel tree with its insertion and targets.
#[derive(Debug, Clone, PartialEq)]
pub struct Anatomy {
    /// Name, e.g. `"coronary"` or a file stem.
    pub name: String,
    /// Branches; index 0 is the root, parents come before children.
    pub branches: Vec<Branch>,
    /// Where the wire enters (the sheath tip), mm.
    pub insertion_mm: Vector3<f64>,
    /// Unit insertion direction.
    pub insertion_dir: Vector3<f64>,
    /// Named targets.
    pub targets: Vec<Target>,
    /// Suggested wire preset for this anatomy (`"0.014"` or `"0.035"`).
    pub wire: String,
}

impl Anatomy {
    /// A straight tube along +x from the origin, `length_mm` long with a constant lumen radius, the
    /// insertion at its start and one target 5 mm before its end: the fixture of the wire-model
    /// validation tests (cantilever, torsion, pushability).
    pub fn straight_tube(length_mm: f64, radius_mm: f64, wire: &str) -> Self {
        let points: Vec<Vector3<f64>> = (0..=(length_mm.max(1.0) as usize))
            .map(|i| Vector3::new(i as f64, 0.0, 0.0))
            .collect();
        let n = points.len();
        Self {
            name: "tube".into(),
            branches: vec![Branch::new("main", points, vec![radius_mm; n], None)],
            insertion_mm: Vector3::zeros(),
            insertion_dir: Vector3::x(),
            targets: vec![Target {
                name: "end".into(),
                branch: 0,
                arc_mm: (length_mm - 5.0).max(0.0),
            }],
            wire: wire.into(),
        }
    }

    /// Index of a branch by name.
    pub fn branch_index(&self, name: &str) -> Option<usize> {
        self.branches.iter().position(|b| b.name == name)
    }

    /// Index of a target by name.
    pub fn target_index(&self, name: &str) -> Option<usize> {
        self.targets.iter().position(|t| t.name == name)
    }

    /// The chain of branch indices from the root to `branch` (inclusive).
    pub fn lineage(&self, branch: usize) -> Vec<usize> {
        let mut chain = vec![branch];
        let mut b = branch;
        while let Some(att) = self.branches.get(b).and_then(|br| br.attach.as_ref()) {
            b = att.parent;
            chain.push(b);
            if chain.len() > self.branches.len() {
                break;
            }
        }
        chain.reverse();
        chain
    }

    /// Children of a branch with their attach arc lengths, sorted by arc.
    pub fn children(&self, branch: usize) -> Vec<(usize, f64)> {
        let mut c: Vec<(usize, f64)> = self
            .branches
            .iter()
            .enumerate()
            .filter_map(|(i, b)| {
                b.attach
                    .as_ref()
                    .filter(|a| a.parent == branch)
                    .map(|a| (i, a.arc_mm))
            })
            .collect();
        c.sort_by(|a, b| a.1.total_cmp(&b.1));
        c
    }

    /// The centreline path from the insertion to a target.
    pub fn target_path(&self, target: usize) -> Option<TargetPath> {
        TargetPath::new(self, target)
    }
}
