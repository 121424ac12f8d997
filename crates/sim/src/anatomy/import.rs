//! Building a vessel tree from loose centreline curves (3D Slicer / VMTK exports), rooted at the
//! insertion.
//!
//! Exports are rooted wherever the segmentation tool started (often the aortic root), split at
//! bifurcations, with curves in either direction and pieces the wire can never reach. This module
//! does the work a user would otherwise do by hand:
//!
//! 1. **Joins.** Every curve end that lies within the attach tolerance of another curve's
//!    centreline joins that curve there (any curve may start a few mm off its parent). A curve that
//!    is joined in its interior is split there.
//! 2. **Graph.** The split pieces are edges of a graph whose nodes are the joins; the insertion
//!    (the centreline point nearest to the given insertion point) is a node too, splitting its curve.
//! 3. **Rooting.** From the insertion node only the pieces that leave in the insertion direction
//!    are entered (a piece behind the sheath cannot be reached). The tree grows from there, widest
//!    vessels first (a maximum spanning tree on the pieces' mean radii), so a loop (two vertebral
//!    arteries joining the basilar, a circle of Willis) is cut where its narrowest vessel joins,
//!    with a warning. Pieces never reached are dropped, with a note.
//! 4. **Branches.** Consecutive pieces of one curve on the way out are merged back into one branch;
//!    a curve entered in its middle becomes two branches (both ways from the join). The branch
//!    that keeps most of a curve keeps its name, further ones are named `NAME.2`, `NAME.3`.
//! 5. **Geometry.** Parents first: each branch is conditioned (see [`super::condition`]); a child's
//!    attach arc is the projection of its first raw point onto its parent's *final* centreline near
//!    the join, and the child then starts exactly on that centreline point (the shift is blended out
//!    over the child's first `max(8 mm, 6 × offset)` (at most half its length), so a start a few mm off leaves no kink).

use super::condition::{ConditioningOptions, condition_centreline};
use super::io::{NamedBranch, resolve_tree};
use super::{Anatomy, AnatomyError, Branch, Target};
use nalgebra::Vector3;
use std::collections::BinaryHeap;
use std::path::PathBuf;

/// A curve as read from a file, in the output frame, mm.
#[derive(Debug, Clone)]
pub(crate) struct RawCurve {
    pub name: String,
    pub file: PathBuf,
    pub points_mm: Vec<Vector3<f64>>,
    pub radii_mm: Vec<f64>,
}

/// Where a target lies.
#[derive(Debug, Clone)]
pub(crate) enum TargetWhere {
    /// On a curve, at an arc length measured along the curve as it is in its file.
    CurveArc { curve: String, arc_mm: f64 },
    /// The centreline point nearest to a point, optionally only on the branches of one curve.
    Point {
        point_mm: Vector3<f64>,
        curve: Option<String>,
    },
}

#[derive(Debug, Clone)]
pub(crate) struct TargetSpec {
    pub name: String,
    pub place: TargetWhere,
}

pub(crate) struct ImportInput {
    pub name: String,
    pub wire: String,
    pub curves: Vec<RawCurve>,
    pub insertion_mm: Vector3<f64>,
    pub insertion_dir: Option<Vector3<f64>>,
    pub targets: Vec<TargetSpec>,
    pub attach_tolerance_mm: f64,
    pub conditioning: ConditioningOptions,
}

/// What the import did beyond the obvious: dropped pieces, cut loops, the insertion's offset.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ImportReport {
    /// Informational notes (pieces dropped, curves reversed or split, conditioning figures).
    pub notes: Vec<String>,
    /// Things the user should look at (loops cut, an insertion off the centreline, targets far
    /// from their centreline).
    pub warnings: Vec<String>,
    /// Distance from the given insertion point to the centreline point the tree is rooted at, mm.
    pub insertion_offset_mm: f64,
    /// Lumen radius at that centreline point, mm.
    pub insertion_radius_mm: f64,
    /// Names of curves (or parts of curves) that were dropped.
    pub dropped: Vec<String>,
    /// Loops cut: `(branch whose join was cut, node position)`.
    pub loops_cut: Vec<String>,
    /// Largest offset of a conditioned centreline point from the raw one, mm.
    pub max_conditioning_offset_mm: f64,
}

/// Joins closer than this (or the attach tolerance, if larger) to a curve's end join the end itself, mm.
const SNAP_MM: f64 = 1.0;

#[derive(Debug, Clone, Copy)]
struct Piece {
    curve: usize,
    a: f64,
    b: f64,
}

struct Uf(Vec<usize>);
impl Uf {
    // Every entry is an index into the set (`Uf((0..n).collect())`); an index outside it is its
    // own root.
    fn find(&mut self, mut x: usize) -> usize {
        while let Some(&p) = self.0.get(x)
            && p != x
        {
            let gp = self.0.get(p).copied().unwrap_or(p);
            if let Some(s) = self.0.get_mut(x) {
                *s = gp;
            }
            x = gp;
        }
        x
    }
    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb
            && let Some(s) = self.0.get_mut(ra.max(rb))
        {
            *s = ra.min(rb);
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Placed {
    /// Entered at the piece's start (runs a → b) or at its end (runs b → a).
    forward: bool,
    /// The piece through which this one was reached.
    parent: Option<usize>,
}

/// A branch under construction: a contiguous arc range of one curve.
#[derive(Debug, Clone)]
struct Proto {
    curve: usize,
    lo: f64,
    hi: f64,
    forward: bool,
    /// Parent proto and the raw arc on the parent's curve where this one joins.
    parent: Option<(usize, f64)>,
    name: String,
}

impl Proto {
    /// Raw arc along this branch of a raw arc on its curve.
    fn branch_arc(&self, curve_arc: f64) -> f64 {
        if self.forward {
            curve_arc - self.lo
        } else {
            self.hi - curve_arc
        }
    }
}

fn polyline(c: &RawCurve) -> Branch {
    Branch::new(
        c.name.clone(),
        c.points_mm.clone(),
        c.radii_mm.clone(),
        None,
    )
}

/// Points and radii of `poly` between arcs `lo` and `hi` (interpolated ends), reversed if needed.
fn extract(poly: &Branch, lo: f64, hi: f64, forward: bool) -> (Vec<Vector3<f64>>, Vec<f64>) {
    let (p0, r0) = poly.at_arc(lo);
    let mut pts = vec![p0];
    let mut rad = vec![r0];
    let inner = poly
        .cum_arc_mm
        .iter()
        .zip(&poly.points_mm)
        .zip(&poly.radii_mm);
    for ((&c, &p), &r) in inner {
        if c > lo + 1e-9 && c < hi - 1e-9 {
            pts.push(p);
            rad.push(r);
        }
    }
    let (p1, r1) = poly.at_arc(hi);
    pts.push(p1);
    rad.push(r1);
    if !forward {
        pts.reverse();
        rad.reverse();
    }
    (pts, rad)
}

/// Nearest point of `b` to `p` among segments overlapping the arc window [lo, hi].
fn project_window(b: &Branch, p: &Vector3<f64>, lo: f64, hi: f64) -> (f64, f64) {
    let mut best = (0.0, f64::INFINITY);
    for (pw, cw) in b.points_mm.windows(2).zip(b.cum_arc_mm.windows(2)) {
        let (&[a, a1], &[c0, c1]) = (pw, cw) else {
            continue;
        };
        if c1 < lo || c0 > hi {
            continue;
        }
        let d = a1 - a;
        let l2 = d.norm_squared();
        let t = if l2 > 0.0 {
            ((p - a).dot(&d) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let dist = (p - (a + d * t)).norm();
        if dist < best.1 {
            best = (c0 + t * l2.sqrt(), dist);
        }
    }
    if best.1.is_infinite() {
        return b.project(p);
    }
    best
}

/// Unit direction leaving a piece's end into the piece, averaged over ~3 mm.
fn leave_dir(poly: &Branch, pc: &Piece, at_start: bool) -> Vector3<f64> {
    let len = (pc.b - pc.a).max(1e-9);
    let d = 3.0f64.min(len);
    let (from, to) = if at_start {
        (poly.at_arc(pc.a).0, poly.at_arc(pc.a + d).0)
    } else {
        (poly.at_arc(pc.b).0, poly.at_arc(pc.b - d).0)
    };
    (to - from)
        .try_normalize(1e-12)
        .unwrap_or_else(Vector3::zeros)
}

fn fmt_point(p: &Vector3<f64>) -> String {
    format!("({:.1}, {:.1}, {:.1})", p.x, p.y, p.z)
}

/// Builds the anatomy (see the module docs). Errors name the place.
// Indexing: curve, piece and proto indices are built in this function over its own vectors.
// TODO(issue 10): not yet converted to checked access (~120 sites); import-time code only.
#[allow(clippy::indexing_slicing)]
pub(crate) fn build_tree(
    input: ImportInput,
    folder: &std::path::Path,
) -> Result<(Anatomy, ImportReport), AnatomyError> {
    let err = |message: String| AnatomyError::Slicer {
        path: folder.to_path_buf(),
        message,
    };
    let mut report = ImportReport::default();
    let curves = &input.curves;
    let nc = curves.len();
    if nc == 0 {
        return Err(AnatomyError::NoBranches);
    }
    for c in curves {
        if c.points_mm.len() < 2 {
            return Err(AnatomyError::TooFewPoints {
                branch: c.name.clone(),
                count: c.points_mm.len(),
            }
            .in_file(&c.file));
        }
        for (i, p) in c.points_mm.iter().enumerate() {
            if !p.iter().all(|v| v.is_finite()) {
                return Err(AnatomyError::NonFiniteCoordinate {
                    branch: c.name.clone(),
                    point: i,
                    value: [p.x, p.y, p.z],
                }
                .in_file(&c.file));
            }
        }
        for (i, &r) in c.radii_mm.iter().enumerate() {
            if !(r.is_finite() && r > 0.0) {
                return Err(AnatomyError::NonPositiveRadius {
                    branch: c.name.clone(),
                    point: i,
                    radius_mm: r,
                }
                .in_file(&c.file));
            }
        }
    }
    let polys: Vec<Branch> = curves.iter().map(polyline).collect();
    let tol = input.attach_tolerance_mm;
    // A join within the tolerance of another curve's end joins that end: siblings that share a
    // start (each a little off its parent) meet at one node instead of splitting each other.
    let snap = |arc: f64, len: f64| {
        let s = SNAP_MM.max(tol).min(0.25 * len);
        if arc < s {
            0.0
        } else if arc > len - s {
            len
        } else {
            arc
        }
    };

    // 1. Joins of curve ends onto other curves, and the split arcs they make.
    let mut splits: Vec<Vec<f64>> = polys.iter().map(|p| vec![0.0, p.length_mm()]).collect();
    // (curve, at its end?, other curve, arc on the other)
    let mut joins: Vec<(usize, bool, usize, f64)> = Vec::new();
    for c in 0..nc {
        for at_end in [false, true] {
            let p = if at_end {
                polys[c].points_mm[polys[c].points_mm.len() - 1]
            } else {
                polys[c].points_mm[0]
            };
            // The one curve this end joins: the nearest within the tolerance, preferring a join
            // past another curve's start over one at its start (siblings share a start point, and
            // each should join the parent, not the other).
            let mut best: Option<(bool, f64, usize, f64)> = None;
            for (o, po) in polys.iter().enumerate() {
                if o == c {
                    continue;
                }
                let (arc, dist) = po.project(&p);
                if dist <= tol {
                    let arc = snap(arc, po.length_mm());
                    let key = (arc == 0.0, dist, o, arc);
                    if best.is_none_or(|b| (key.0, key.1) < (b.0, b.1)) {
                        best = Some(key);
                    }
                }
            }
            if let Some((_, _, o, arc)) = best {
                joins.push((c, at_end, o, arc));
                splits[o].push(arc);
            }
        }
    }
    // The insertion: nearest centreline point over all curves.
    let mut ins = (0usize, 0.0f64, f64::INFINITY);
    for (c, p) in polys.iter().enumerate() {
        let (arc, dist) = p.project(&input.insertion_mm);
        if dist < ins.2 {
            ins = (c, arc, dist);
        }
    }
    let (ins_curve, ins_arc_raw, ins_dist) = ins;
    let ins_len = polys[ins_curve].length_mm();
    let ins_arc = if ins_arc_raw < 2.0f64.min(0.25 * ins_len) {
        0.0
    } else if ins_arc_raw > ins_len - 2.0f64.min(0.25 * ins_len) {
        ins_len
    } else {
        ins_arc_raw
    };
    splits[ins_curve].push(ins_arc);
    report.insertion_offset_mm = ins_dist;
    report.insertion_radius_mm = polys[ins_curve].at_arc(ins_arc).1;

    // 2. Pieces and nodes.
    for s in &mut splits {
        s.sort_by(f64::total_cmp);
        let mut merged: Vec<f64> = Vec::with_capacity(s.len());
        for &a in s.iter() {
            match merged.last() {
                Some(&m) if a - m < 0.5 => {}
                _ => merged.push(a),
            }
        }
        // Keep the curve's end exact.
        if let (Some(last), Some(&end)) = (merged.last_mut(), s.last()) {
            *last = end;
        }
        if merged.len() < 2 {
            merged.push(end_or(s));
        }
        *s = merged;
    }
    fn end_or(s: &[f64]) -> f64 {
        s.last().copied().unwrap_or(0.0)
    }
    let mut pieces: Vec<Piece> = Vec::new();
    let mut first_piece: Vec<usize> = Vec::with_capacity(nc);
    for (c, s) in splits.iter().enumerate() {
        first_piece.push(pieces.len());
        for w in s.windows(2) {
            pieces.push(Piece {
                curve: c,
                a: w[0],
                b: w[1],
            });
        }
    }
    first_piece.push(pieces.len());
    let np = pieces.len();
    // Piece end e of piece p: id 2p + e (e = 0 start, 1 end).
    let mut uf = Uf((0..2 * np).collect());
    for c in 0..nc {
        for p in first_piece[c]..first_piece[c + 1].saturating_sub(1) {
            uf.union(2 * p + 1, 2 * (p + 1));
        }
    }
    // The piece end sitting at arc `arc` of curve `c` (arc must be one of its splits, nearly).
    let end_at = |c: usize, arc: f64| -> usize {
        let range = first_piece[c]..first_piece[c + 1];
        let mut best = (2 * range.start, f64::INFINITY);
        for p in range {
            for (e, a) in [(0, pieces[p].a), (1, pieces[p].b)] {
                let d = (a - arc).abs();
                if d < best.1 {
                    best = (2 * p + e, d);
                }
            }
        }
        best.0
    };
    for &(c, at_end, o, arc) in &joins {
        let mine = if at_end {
            2 * (first_piece[c + 1] - 1) + 1
        } else {
            2 * first_piece[c]
        };
        let theirs = end_at(o, arc);
        uf.union(mine, theirs);
    }
    let ins_end = end_at(ins_curve, ins_arc);
    let node_of: Vec<usize> = (0..2 * np).map(|e| uf.find(e)).collect();
    let root_node = node_of[ins_end];
    let mut incident: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for (e, &n) in node_of.iter().enumerate() {
        incident.entry(n).or_default().push(e);
    }

    // 3. Rooting: the pieces leaving the insertion node in the insertion direction.
    let at_root: Vec<usize> = incident.get(&root_node).cloned().unwrap_or_default();
    let mut leaving: Vec<(usize, f64)> = Vec::new();
    for &e in &at_root {
        let p = e / 2;
        let d = leave_dir(&polys[pieces[p].curve], &pieces[p], e % 2 == 0);
        let score = match input.insertion_dir {
            Some(dir) => d.dot(&dir),
            None => 1.0,
        };
        leaving.push((e, score));
    }
    if input.insertion_dir.is_none() && leaving.len() > 1 {
        let names: Vec<String> = leaving
            .iter()
            .map(|(e, _)| curves[pieces[e / 2].curve].name.clone())
            .collect();
        return Err(err(format!(
            "the insertion {} lies where {} vessel pieces meet ({}); give [insertion] direction = [x, y, z] to say which way the wire goes in",
            fmt_point(&polys[ins_curve].at_arc(ins_arc).0),
            leaving.len(),
            names.join(", ")
        )));
    }
    let mut blocked = vec![false; np];
    let forward_ends: Vec<(usize, f64)> = leaving.iter().copied().filter(|l| l.1 > 0.0).collect();
    for &(e, s) in &leaving {
        if s <= 0.0 {
            blocked[e / 2] = true;
        }
    }
    let Some(&(root_end, _)) = forward_ends
        .iter()
        .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
    else {
        return Err(err(format!(
            "no vessel leaves the insertion {} in the insertion direction; check [insertion] direction (and frame)",
            fmt_point(&polys[ins_curve].at_arc(ins_arc).0)
        )));
    };

    // Prim from the root node, widest piece first.
    let weight = |p: usize| -> f64 {
        let pc = &pieces[p];
        let poly = &polys[pc.curve];
        let k = 5;
        (0..=k)
            .map(|i| poly.at_arc(pc.a + (pc.b - pc.a) * i as f64 / k as f64).1)
            .sum::<f64>()
            / (k + 1) as f64
    };
    let mut placed: Vec<Option<Placed>> = vec![None; np];
    let mut order: Vec<usize> = Vec::new();
    let mut visited = std::collections::BTreeSet::new();
    visited.insert(root_node);
    // (weight bits, tie-break, piece end entered, parent piece)
    let mut heap: BinaryHeap<(u64, std::cmp::Reverse<usize>, usize, Option<usize>)> =
        BinaryHeap::new();
    heap.push((u64::MAX, std::cmp::Reverse(0), root_end, None));
    let mut seq = 1usize;
    let mut root_piece: Option<usize> = None;
    while let Some((_, _, e, parent)) = heap.pop() {
        let p = e / 2;
        if placed[p].is_some() {
            continue;
        }
        let forward = e % 2 == 0;
        placed[p] = Some(Placed { forward, parent });
        if root_piece.is_none() {
            root_piece = Some(p);
            // The other pieces leaving the insertion forward hang off the root's start.
            for &(oe, _) in &forward_ends {
                if oe != e {
                    heap.push((
                        weight(oe / 2).to_bits(),
                        std::cmp::Reverse(seq),
                        oe,
                        Some(p),
                    ));
                    seq += 1;
                }
            }
        }
        order.push(p);
        let far = node_of[2 * p + usize::from(forward)];
        if !visited.insert(far) {
            let at = polys[pieces[p].curve].at_arc(if forward { pieces[p].b } else { pieces[p].a });
            let msg = format!(
                "loop: `{}` also joins the tree at {}; that join (mean radius {:.2} mm, the narrowest of the loop) was cut",
                curves[pieces[p].curve].name,
                fmt_point(&at.0),
                weight(p)
            );
            report.loops_cut.push(curves[pieces[p].curve].name.clone());
            report.warnings.push(msg);
            continue;
        }
        for &oe in incident.get(&far).map_or(&[][..], |v| v.as_slice()) {
            let q = oe / 2;
            if q != p && placed[q].is_none() && !blocked[q] {
                heap.push((weight(q).to_bits(), std::cmp::Reverse(seq), oe, Some(p)));
                seq += 1;
            }
        }
    }
    // Which pieces could be reached if the pieces behind the insertion were not blocked.
    let mut reach_unblocked = vec![false; np];
    {
        let mut seen = std::collections::BTreeSet::new();
        let mut stack = vec![root_node];
        seen.insert(root_node);
        while let Some(n) = stack.pop() {
            for &e in incident.get(&n).map_or(&[][..], |v| v.as_slice()) {
                let p = e / 2;
                reach_unblocked[p] = true;
                let far = node_of[e ^ 1];
                if seen.insert(far) {
                    stack.push(far);
                }
            }
        }
    }
    // Dropped pieces, per curve.
    for c in 0..nc {
        let lost: f64 = (first_piece[c]..first_piece[c + 1])
            .filter(|&p| placed[p].is_none())
            .map(|p| pieces[p].b - pieces[p].a)
            .sum();
        if lost > 0.0 {
            let total = polys[c].length_mm();
            let why = if (first_piece[c]..first_piece[c + 1])
                .any(|p| placed[p].is_none() && reach_unblocked[p])
            {
                "behind the insertion"
            } else {
                "not connected to the insertion within the attach tolerance"
            };
            let what = if lost >= total - 1e-6 {
                format!("curve `{}` ({:.1} mm)", curves[c].name, total)
            } else {
                format!("{lost:.1} of {total:.1} mm of curve `{}`", curves[c].name)
            };
            report.notes.push(format!(
                "dropped {what} from {}: {why}",
                curves[c].file.display()
            ));
            report.dropped.push(curves[c].name.clone());
        }
    }

    // 4. Merge consecutive pieces of a curve into branches.
    let mut proto_of: Vec<Option<usize>> = vec![None; np];
    let mut protos: Vec<Proto> = Vec::new();
    let mut named_count: Vec<usize> = vec![0; nc];
    for &p in &order {
        let Some(pl) = placed[p] else { continue };
        let pc = pieces[p];
        let cont = pl.parent.and_then(|q| {
            let ql = placed[q]?;
            let qc = pieces[q];
            let adjacent = qc.curve == pc.curve
                && ql.forward == pl.forward
                && ((pl.forward && (qc.b - pc.a).abs() < 1e-9)
                    || (!pl.forward && (qc.a - pc.b).abs() < 1e-9));
            // The parent's far end must be this piece's near end (not a cut loop end).
            adjacent.then_some(q)
        });
        if let Some(q) = cont
            && let Some(k) = proto_of[q]
        {
            protos[k].lo = protos[k].lo.min(pc.a);
            protos[k].hi = protos[k].hi.max(pc.b);
            proto_of[p] = Some(k);
            continue;
        }
        let parent = match pl.parent {
            None => None,
            Some(q) => {
                let k =
                    proto_of[q].ok_or_else(|| err("internal: parent piece not placed".into()))?;
                let ql =
                    placed[q].ok_or_else(|| err("internal: parent piece not placed".into()))?;
                // Joined at the parent piece's far end, or at the root's start for the other pieces
                // leaving the insertion.
                let arc = if Some(q) == root_piece
                    && node_of[2 * p + usize::from(!pl.forward)] == root_node
                {
                    if ql.forward { pieces[q].a } else { pieces[q].b }
                } else if ql.forward {
                    pieces[q].b
                } else {
                    pieces[q].a
                };
                Some((k, arc))
            }
        };
        named_count[pc.curve] += 1;
        let base = &curves[pc.curve].name;
        let name = if named_count[pc.curve] == 1 {
            base.clone()
        } else {
            format!("{base}.{}", named_count[pc.curve])
        };
        protos.push(Proto {
            curve: pc.curve,
            lo: pc.a,
            hi: pc.b,
            forward: pl.forward,
            parent,
            name,
        });
        proto_of[p] = Some(protos.len() - 1);
    }
    // The branch that keeps most of its curve keeps the plain name.
    #[allow(clippy::needless_range_loop)]
    for c in 0..nc {
        let ks: Vec<usize> = (0..protos.len())
            .filter(|&k| protos[k].curve == c)
            .collect();
        if ks.len() > 1
            && let Some(&best) = ks.iter().max_by(|&&a, &&b| {
                (protos[a].hi - protos[a].lo)
                    .total_cmp(&(protos[b].hi - protos[b].lo))
                    .then(b.cmp(&a))
            })
            && best != ks[0]
        {
            let tmp = protos[ks[0]].name.clone();
            protos[ks[0]].name = protos[best].name.clone();
            protos[best].name = tmp;
        }
        if ks.len() > 1 {
            let names: Vec<String> = ks
                .iter()
                .map(|&k| format!("`{}`", protos[k].name))
                .collect();
            report.notes.push(format!(
                "curve `{}` is entered in its middle: split into {}",
                curves[c].name,
                names.join(" and ")
            ));
        } else if let Some(&k) = ks.first()
            && !protos[k].forward
        {
            report.notes.push(format!(
                "curve `{}` runs toward the insertion: reversed",
                curves[c].name
            ));
        }
    }

    // 5. Geometry, parents first (protos are in placement order, parents before children).
    let mut finals: Vec<Branch> = Vec::with_capacity(protos.len());
    let mut arc_maps: Vec<super::condition::Conditioned> = Vec::with_capacity(protos.len());
    for pr in protos.iter() {
        let (mut pts, rad) = extract(&polys[pr.curve], pr.lo, pr.hi, pr.forward);
        let mut attach = None;
        if let Some((pk, parent_curve_arc)) = pr.parent {
            let parent = &finals[pk];
            let raw_arc = protos[pk].branch_arc(parent_curve_arc);
            let est = arc_maps[pk].map_arc(raw_arc);
            let w = 5.0 + 2.0 * tol;
            let (arc, dist) = project_window(parent, &pts[0], est - w, est + w);
            let (on, _) = parent.at_arc(arc);
            // Move the child's start onto the parent's centreline, blending the shift out over
            // its first few mm (no kink where it starts off the centreline).
            let shift = on - pts[0];
            let blend = (6.0 * dist)
                .max(8.0)
                .min(0.5 * Branch::new("", pts.clone(), rad.clone(), None).length_mm())
                .max(1e-6);
            let cum = Branch::new("", pts.clone(), rad.clone(), None).cum_arc_mm;
            for (p, &c) in pts.iter_mut().zip(&cum) {
                let u = (1.0 - c / blend).clamp(0.0, 1.0);
                *p += shift * (u * u * (3.0 - 2.0 * u));
            }
            pts[0] = on;
            attach = Some(super::Attach {
                parent: pk,
                arc_mm: arc,
            });
        }
        let cond = condition_centreline(&pts, &rad, true, &input.conditioning);
        report.max_conditioning_offset_mm =
            report.max_conditioning_offset_mm.max(cond.max_offset_mm);
        finals.push(Branch::new(
            pr.name.clone(),
            cond.points_mm.clone(),
            cond.radii_mm.clone(),
            attach,
        ));
        arc_maps.push(cond);
    }

    // Targets.
    let mut targets = Vec::with_capacity(input.targets.len());
    for t in &input.targets {
        let (branch, arc) = match &t.place {
            TargetWhere::CurveArc { curve, arc_mm } => {
                let Some(c) = curves.iter().position(|x| &x.name == curve) else {
                    return Err(AnatomyError::TargetBranchMissing {
                        target: t.name.clone(),
                        branch: curve.clone(),
                    });
                };
                let len = polys[c].length_mm();
                if !(arc_mm.is_finite() && *arc_mm >= -1e-6 && *arc_mm <= len + 1e-6) {
                    return Err(AnatomyError::TargetArcOutside {
                        target: t.name.clone(),
                        branch: curve.clone(),
                        arc_mm: *arc_mm,
                        length_mm: len,
                    });
                }
                let Some(k) = protos
                    .iter()
                    .position(|p| p.curve == c && *arc_mm >= p.lo - 1e-9 && *arc_mm <= p.hi + 1e-9)
                else {
                    return Err(err(format!(
                        "target `{}` lies on curve `{curve}` at arc {arc_mm} mm, which is not on a path from the insertion (that part was dropped: see the notes)",
                        t.name
                    )));
                };
                let raw = protos[k].branch_arc(*arc_mm);
                let est = arc_maps[k].map_arc(raw);
                let p = polys[c].at_arc(*arc_mm).0;
                let (arc, _) = project_window(&finals[k], &p, est - 10.0, est + 10.0);
                (k, arc)
            }
            TargetWhere::Point { point_mm, curve } => {
                let mut best = (usize::MAX, 0.0, f64::INFINITY);
                for (k, b) in finals.iter().enumerate() {
                    if let Some(cn) = curve
                        && &curves[protos[k].curve].name != cn
                        && &b.name != cn
                    {
                        continue;
                    }
                    let (arc, d) = b.project(point_mm);
                    if d < best.2 {
                        best = (k, arc, d);
                    }
                }
                if best.0 == usize::MAX {
                    return Err(match curve {
                        Some(cn) if curves.iter().any(|c| &c.name == cn) => err(format!(
                            "target `{}`: curve `{cn}` is not on a path from the insertion (dropped: see the notes)",
                            t.name
                        )),
                        Some(cn) => AnatomyError::TargetBranchMissing {
                            target: t.name.clone(),
                            branch: cn.clone(),
                        },
                        None => err(format!("target `{}`: no branch", t.name)),
                    });
                }
                let r = finals[best.0].at_arc(best.1).1;
                if best.2 > r {
                    report.warnings.push(format!(
                        "target `{}` is {:.1} mm from the nearest centreline (`{}`, lumen radius {:.1} mm): outside the lumen",
                        t.name, best.2, finals[best.0].name, r
                    ));
                }
                (best.0, best.1)
            }
        };
        let len = finals[branch].length_mm();
        targets.push((
            t.name.clone(),
            finals[branch].name.clone(),
            arc.clamp(0.0, len),
        ));
    }

    if report.insertion_offset_mm > report.insertion_radius_mm {
        report.warnings.push(format!(
            "the insertion point is {:.1} mm from the nearest centreline (`{}`, lumen radius {:.1} mm): outside the lumen; the wire starts on the centreline there",
            report.insertion_offset_mm, curves[ins_curve].name, report.insertion_radius_mm
        ));
    } else if report.insertion_offset_mm > 0.0 {
        report.notes.push(format!(
            "insertion moved {:.2} mm onto the centreline of `{}`",
            report.insertion_offset_mm, curves[ins_curve].name
        ));
    }

    // Order: as in the files (curve order, then along the curve), parents before children.
    let mut idx: Vec<usize> = (0..finals.len()).collect();
    idx.sort_by(|&a, &b| {
        (protos[a].curve, protos[a].lo)
            .partial_cmp(&(protos[b].curve, protos[b].lo))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let named: Vec<NamedBranch> = idx
        .iter()
        .map(|&k| {
            let b = &finals[k];
            NamedBranch {
                name: b.name.clone(),
                parent: b.attach.as_ref().map(|a| finals[a.parent].name.clone()),
                attach_arc_mm: b.attach.as_ref().map(|a| a.arc_mm),
                points_mm: b.points_mm.clone(),
                radii_mm: b.radii_mm.clone(),
            }
        })
        .collect();
    let branches = resolve_tree(named).map_err(|e| e.in_file(folder))?;
    let mut out_targets = Vec::with_capacity(targets.len());
    for (name, bname, arc) in targets {
        let branch = branches
            .iter()
            .position(|b| b.name == bname)
            .ok_or_else(|| err(format!("internal: branch `{bname}` lost")))?;
        out_targets.push(Target {
            name,
            branch,
            arc_mm: arc,
        });
    }
    let root = &branches[0];
    let start = root.points_mm[0];
    let dir = (root.at_arc(3.0f64.min(root.length_mm())).0 - start)
        .try_normalize(1e-12)
        .or(input.insertion_dir)
        .unwrap_or_else(Vector3::z);
    if let Some(d) = input.insertion_dir
        && let Some(d) = d.try_normalize(1e-12)
        && d.dot(&dir) < 30f64.to_radians().cos()
    {
        report.notes.push(format!(
            "insertion direction {:.0}° from the vessel's axis there; the sheath is aligned with the vessel",
            d.dot(&dir).clamp(-1.0, 1.0).acos().to_degrees()
        ));
    }
    let mut a = Anatomy {
        name: input.name,
        branches,
        insertion_mm: start,
        insertion_dir: dir,
        targets: out_targets,
        wire: input.wire,
    };
    a.normalize_and_validate().map_err(|e| e.in_file(folder))?;
    Ok((a, report))
}
