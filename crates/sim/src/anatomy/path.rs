//! The centreline path from the insertion point to a target, resampled at a fixed spacing, with the
//! bifurcations met on the way.

use super::Anatomy;
use nalgebra::Vector3;

/// Spacing of the resampled path, mm.
pub const PATH_SPACING_MM: f64 = 0.5;

/// A bifurcation met along a target path.
#[derive(Debug, Clone, PartialEq)]
pub struct Bifurcation {
    /// Arc length along the path where the side branch(es) leave, mm.
    pub arc_mm: f64,
    /// The branch the path continues in after this point (a child, or the same parent branch).
    pub path_branch: usize,
    /// Children leaving here that are not on the path (the wrong ways).
    pub other_branches: Vec<usize>,
    /// Unit direction of the path branch just after the bifurcation.
    pub path_dir: Vector3<f64>,
}

/// Target path: resampled centreline points with radii, arc lengths and the branch of each sample.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetPath {
    /// Target index in the anatomy.
    pub target: usize,
    /// Sample points, mm.
    pub points_mm: Vec<Vector3<f64>>,
    /// Lumen radius at each sample, mm.
    pub radii_mm: Vec<f64>,
    /// Branch index of each sample.
    pub branch_of: Vec<usize>,
    /// Arc length of each sample (uniform spacing from 0), mm.
    pub arc_mm: Vec<f64>,
    /// Bifurcations along the path, by increasing arc.
    pub bifurcations: Vec<Bifurcation>,
    /// Running maximum of `radii_mm` (the widest lumen up to each sample), mm.
    widest_mm: Vec<f64>,
}

impl TargetPath {
    /// Builds the path from the root's point nearest the insertion to the target; `None` when the
    /// target index is out of range.
    pub fn new(anatomy: &Anatomy, target: usize) -> Option<Self> {
        let tgt = anatomy.targets.get(target)?;
        let chain = anatomy.lineage(tgt.branch);
        // Arc ranges on each branch of the chain.
        let root = anatomy.branches.get(*chain.first()?)?;
        let start_arc = root.project(&anatomy.insertion_mm).0;
        let mut pieces: Vec<(usize, f64, f64)> = Vec::new();
        for (k, &b) in chain.iter().enumerate() {
            let br = anatomy.branches.get(b)?;
            let from = if k == 0 { start_arc } else { 0.0 };
            let to = match chain.get(k + 1) {
                Some(&next) => anatomy
                    .branches
                    .get(next)?
                    .attach
                    .as_ref()
                    .map_or(br.length_mm(), |a| a.arc_mm),
                None => tgt.arc_mm,
            };
            pieces.push((b, from, to.max(from)));
        }
        let mut points = Vec::new();
        let mut radii = Vec::new();
        let mut branch_of = Vec::new();
        let mut bifurcations = Vec::new();
        let mut path_arc_at_piece_start = 0.0;
        for (k, &(b, from, to)) in pieces.iter().enumerate() {
            let br = anatomy.branches.get(b)?;
            let len = to - from;
            let n = (len / PATH_SPACING_MM).floor() as usize;
            let first = if k == 0 { 0 } else { 1 };
            for i in first..=n {
                let (p, r) = br.at_arc(from + i as f64 * PATH_SPACING_MM);
                points.push(p);
                radii.push(r);
                branch_of.push(b);
            }
            // Side branches leaving this piece within (from, to].
            let mut kids = anatomy.children(b);
            kids.retain(|&(_, a)| a > from + 1e-9 && a <= to + 1e-6);
            let next_on_path = chain.get(k + 1).copied();
            let mut groups: Vec<(f64, Vec<usize>)> = Vec::new();
            for (c, a) in kids {
                match groups.last_mut() {
                    Some((ga, g)) if (a - *ga).abs() < 1.0 => g.push(c),
                    _ => groups.push((a, vec![c])),
                }
            }
            for (a, g) in groups {
                let path_arc = path_arc_at_piece_start + (a - from);
                let (path_branch, path_dir) = match next_on_path.filter(|n| g.contains(n)) {
                    Some(nb) => (nb, anatomy.branches.get(nb)?.tangent_at_arc(1.0)),
                    None => (b, br.tangent_at_arc(a + 1.0)),
                };
                let others = g
                    .into_iter()
                    .filter(|&c| c != path_branch)
                    .collect::<Vec<_>>();
                if !others.is_empty() || path_branch != b {
                    bifurcations.push(Bifurcation {
                        arc_mm: path_arc,
                        path_branch,
                        other_branches: others,
                        path_dir,
                    });
                }
            }
            path_arc_at_piece_start += n as f64 * PATH_SPACING_MM;
        }
        let arc_mm = (0..points.len())
            .map(|i| i as f64 * PATH_SPACING_MM)
            .collect();
        let widest_mm = radii
            .iter()
            .scan(0.0_f64, |m, &r| {
                *m = m.max(r);
                Some(*m)
            })
            .collect();
        Some(Self {
            target,
            points_mm: points,
            radii_mm: radii,
            branch_of,
            arc_mm,
            bifurcations,
            widest_mm,
        })
    }

    /// The widest lumen radius among the samples at arc lengths up to `arc_mm` (0 before the
    /// first), mm. Constant time: a running maximum computed with the path.
    pub fn widest_radius_upto(&self, arc_mm: f64) -> f64 {
        if arc_mm.is_nan() || arc_mm < 0.0 || self.widest_mm.is_empty() {
            return 0.0;
        }
        let i = ((arc_mm / PATH_SPACING_MM).floor() as usize).min(self.widest_mm.len() - 1);
        self.widest_mm.get(i).copied().unwrap_or(0.0)
    }

    /// Total path length, mm.
    pub fn length_mm(&self) -> f64 {
        self.arc_mm.last().copied().unwrap_or(0.0)
    }

    /// Point, radius and unit tangent at an arc length (clamped).
    pub fn at_arc(&self, arc_mm: f64) -> (Vector3<f64>, f64, Vector3<f64>) {
        let n = self.points_mm.len();
        if n < 2 {
            let p = self
                .points_mm
                .first()
                .copied()
                .unwrap_or_else(Vector3::zeros);
            return (
                p,
                self.radii_mm.first().copied().unwrap_or(0.0),
                Vector3::x(),
            );
        }
        let u = (arc_mm / PATH_SPACING_MM).clamp(0.0, (n - 1) as f64);
        let j = (u.floor() as usize).min(n - 2);
        let t = u - j as f64;
        let (Some(&[pa, pb]), Some(&[ra, rb])) =
            (self.points_mm.get(j..j + 2), self.radii_mm.get(j..j + 2))
        else {
            // Radii and points have one length (`new`); as for a one-point path.
            let p = self.points_mm.first().copied();
            let r = self.radii_mm.first().copied();
            return (
                p.unwrap_or_else(Vector3::zeros),
                r.unwrap_or(0.0),
                Vector3::x(),
            );
        };
        let p = pa + (pb - pa) * t;
        let r = ra + (rb - ra) * t;
        let tan = (pb - pa).try_normalize(1e-12).unwrap_or_else(Vector3::x);
        (p, r, tan)
    }

    /// Projects a point on the path: (arc length, distance), searching samples within
    /// `window_mm` of `near_arc_mm` (or the whole path if `None`).
    pub fn project(&self, p: &Vector3<f64>, near_arc_mm: Option<(f64, f64)>) -> (f64, f64) {
        let n = self.points_mm.len();
        if n < 2 {
            return (0.0, self.points_mm.first().map_or(0.0, |q| (p - q).norm()));
        }
        let (lo, hi) = match near_arc_mm {
            Some((a, w)) => {
                let lo = ((a - w) / PATH_SPACING_MM).floor().max(0.0) as usize;
                let hi = (((a + w) / PATH_SPACING_MM).ceil() as usize).min(n - 1);
                (lo.min(n - 2), hi.max(lo.min(n - 2) + 1))
            }
            None => (0, n - 1),
        };
        let mut best = (0.0, f64::INFINITY);
        let window = self.points_mm.get(lo..=hi).unwrap_or_default();
        for (j, w) in (lo..).zip(window.windows(2)) {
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
                best = ((j as f64 + t) * PATH_SPACING_MM, dist);
            }
        }
        best
    }

    /// The first bifurcation strictly ahead of an arc length, if any.
    pub fn next_bifurcation(&self, arc_mm: f64) -> Option<&Bifurcation> {
        self.bifurcations.iter().find(|b| b.arc_mm > arc_mm)
    }

    /// The last bifurcation at or behind an arc length, if any.
    pub fn prev_bifurcation(&self, arc_mm: f64) -> Option<&Bifurcation> {
        self.bifurcations.iter().rev().find(|b| b.arc_mm <= arc_mm)
    }
}
