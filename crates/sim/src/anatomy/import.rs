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

use super::condition::{Conditioned, ConditioningOptions, condition_centreline};
use super::io::{NamedBranch, resolve_tree};
use super::{Anatomy, AnatomyError, Branch, Target};
use nalgebra::Vector3;
use std::cmp::Reverse;
use std::collections::{BTreeMap, BTreeSet, BinaryHeap};
use std::ops::Range;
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

/// Checked access by the indices this module builds over its own vectors (curves, pieces, piece
/// ends, protos, branches): one out of range is a bug here, reported as an internal error.
trait At<T> {
    fn at(&self, i: usize, what: &str) -> Result<&T, String>;
    fn at_mut(&mut self, i: usize, what: &str) -> Result<&mut T, String>;
    fn span(&self, r: &Range<usize>, what: &str) -> Result<&[T], String>;
}

impl<T> At<T> for [T] {
    fn at(&self, i: usize, what: &str) -> Result<&T, String> {
        self.get(i)
            .ok_or_else(|| format!("internal: {what} index {i} out of range"))
    }
    fn at_mut(&mut self, i: usize, what: &str) -> Result<&mut T, String> {
        self.get_mut(i)
            .ok_or_else(|| format!("internal: {what} index {i} out of range"))
    }
    fn span(&self, r: &Range<usize>, what: &str) -> Result<&[T], String> {
        self.get(r.clone())
            .ok_or_else(|| format!("internal: {what} range {}..{} out of range", r.start, r.end))
    }
}

/// Why an import failed: a message about the folder ([`AnatomyError::Slicer`], internal errors
/// included) or an error of its own.
enum Fail {
    Slicer(String),
    Other(AnatomyError),
}

impl From<String> for Fail {
    fn from(message: String) -> Self {
        Fail::Slicer(message)
    }
}

impl From<AnatomyError> for Fail {
    fn from(e: AnatomyError) -> Self {
        Fail::Other(e)
    }
}

/// Builds the anatomy (see the module docs). Errors name the place.
pub(crate) fn build_tree(
    input: ImportInput,
    folder: &std::path::Path,
) -> Result<(Anatomy, ImportReport), AnatomyError> {
    build(input, folder).map_err(|f| match f {
        Fail::Slicer(message) => AnatomyError::Slicer {
            path: folder.to_path_buf(),
            message,
        },
        Fail::Other(e) => e,
    })
}

fn build(input: ImportInput, folder: &std::path::Path) -> Result<(Anatomy, ImportReport), Fail> {
    let mut report = ImportReport::default();
    let curves = &input.curves;
    check_curves(curves)?;
    let polys: Vec<Branch> = curves.iter().map(polyline).collect();
    let tol = input.attach_tolerance_mm;

    // 1. Joins of curve ends onto other curves, and the split arcs they make; the insertion.
    let (mut splits, joins) = find_joins(&polys, tol)?;
    let ins = find_insertion(&polys, &input.insertion_mm)?;
    splits.at_mut(ins.curve, "curve")?.push(ins.arc);
    let ins_poly = polys.at(ins.curve, "curve")?;
    let ins_name = &curves.at(ins.curve, "curve")?.name;
    report.insertion_offset_mm = ins.dist;
    report.insertion_radius_mm = ins_poly.at_arc(ins.arc).1;

    // 2. Pieces and nodes.
    for s in &mut splits {
        merge_splits(s);
    }
    let g = build_graph(&splits, &joins, &ins)?;

    // 3. Rooting: the pieces leaving the insertion node in the insertion direction; then the tree
    // grows from there, widest pieces first. Pieces never reached are dropped.
    let rooting = find_rooting(&g, &polys, curves, input.insertion_dir, ins_poly, ins.arc)?;
    let growth = grow(&g, &polys, curves, &rooting, &mut report)?;
    let reach_unblocked = reachable(&g)?;
    report_dropped(
        &g,
        curves,
        &polys,
        &growth.placed,
        &reach_unblocked,
        &mut report,
    )?;

    // 4. Merge consecutive pieces of a curve into branches.
    let mut protos = make_protos(&g, curves, &growth)?;
    name_protos(&mut protos, curves, &mut report)?;

    // 5. Geometry, parents first (protos are in placement order, parents before children).
    let (finals, arc_maps) = shape(&protos, &polys, tol, &input.conditioning, &mut report)?;

    let targets = place_targets(
        &input.targets,
        curves,
        &polys,
        &protos,
        &arc_maps,
        &finals,
        &mut report,
    )?;

    if report.insertion_offset_mm > report.insertion_radius_mm {
        report.warnings.push(format!(
            "the insertion point is {:.1} mm from the nearest centreline (`{}`, lumen radius {:.1} mm): outside the lumen; the wire starts on the centreline there",
            report.insertion_offset_mm, ins_name, report.insertion_radius_mm
        ));
    } else if report.insertion_offset_mm > 0.0 {
        report.notes.push(format!(
            "insertion moved {:.2} mm onto the centreline of `{}`",
            report.insertion_offset_mm, ins_name
        ));
    }

    // Order: as in the files (curve order, then along the curve), parents before children.
    let mut sorted: Vec<(&Proto, &Branch)> = protos.iter().zip(&finals).collect();
    sorted.sort_by(|(a, _), (b, _)| {
        (a.curve, a.lo)
            .partial_cmp(&(b.curve, b.lo))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let named = sorted
        .iter()
        .map(|&(_, b)| {
            let parent = match &b.attach {
                Some(a) => Some(finals.at(a.parent, "branch")?.name.clone()),
                None => None,
            };
            Ok(NamedBranch {
                name: b.name.clone(),
                parent,
                attach_arc_mm: b.attach.as_ref().map(|a| a.arc_mm),
                points_mm: b.points_mm.clone(),
                radii_mm: b.radii_mm.clone(),
            })
        })
        .collect::<Result<Vec<_>, String>>()?;
    let branches = resolve_tree(named).map_err(|e| e.in_file(folder))?;
    let mut out_targets = Vec::with_capacity(targets.len());
    for (name, bname, arc) in targets {
        let branch = branches
            .iter()
            .position(|b| b.name == bname)
            .ok_or_else(|| format!("internal: branch `{bname}` lost"))?;
        out_targets.push(Target {
            name,
            branch,
            arc_mm: arc,
        });
    }
    let root = branches
        .first()
        .ok_or_else(|| "internal: no branches".to_string())?;
    let &start = root
        .points_mm
        .first()
        .ok_or_else(|| format!("internal: branch `{}` has no points", root.name))?;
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

/// Every curve has at least two points, finite coordinates and positive radii.
fn check_curves(curves: &[RawCurve]) -> Result<(), AnatomyError> {
    if curves.is_empty() {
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
    Ok(())
}

/// A join within the tolerance of a curve's end (of length `len`) joins that end: siblings that
/// share a start (each a little off its parent) meet at one node instead of splitting each other.
fn snap(arc: f64, len: f64, tol: f64) -> f64 {
    let s = SNAP_MM.max(tol).min(0.25 * len);
    if arc < s {
        0.0
    } else if arc > len - s {
        len
    } else {
        arc
    }
}

/// A curve end that joins another curve.
#[derive(Debug, Clone, Copy)]
struct Join {
    /// The curve whose end joins.
    curve: usize,
    /// Its last point joins (else its first).
    at_end: bool,
    /// The curve joined.
    other: usize,
    /// The (snapped) arc on the curve joined.
    arc: f64,
}

/// The joins of curve ends onto other curves, and per curve the arcs where it is split (its ends
/// and the joins onto it, unsorted).
fn find_joins(polys: &[Branch], tol: f64) -> Result<(Vec<Vec<f64>>, Vec<Join>), String> {
    let mut splits: Vec<Vec<f64>> = polys.iter().map(|p| vec![0.0, p.length_mm()]).collect();
    let mut joins: Vec<Join> = Vec::new();
    for (c, pc) in polys.iter().enumerate() {
        for at_end in [false, true] {
            let end = if at_end {
                pc.points_mm.last()
            } else {
                pc.points_mm.first()
            };
            let &p = end.ok_or_else(|| format!("internal: curve {c} has no points"))?;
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
                    let arc = snap(arc, po.length_mm(), tol);
                    let key = (arc == 0.0, dist, o, arc);
                    if best.is_none_or(|b| (key.0, key.1) < (b.0, b.1)) {
                        best = Some(key);
                    }
                }
            }
            if let Some((_, _, o, arc)) = best {
                joins.push(Join {
                    curve: c,
                    at_end,
                    other: o,
                    arc,
                });
                splits.at_mut(o, "curve")?.push(arc);
            }
        }
    }
    Ok((splits, joins))
}

/// The centreline point the tree is rooted at.
#[derive(Debug, Clone, Copy)]
struct Insertion {
    curve: usize,
    /// Arc on the curve, snapped onto its end within 2 mm (a quarter of its length at most).
    arc: f64,
    /// Distance from the given insertion point, mm.
    dist: f64,
}

/// The insertion: the nearest centreline point over all curves.
fn find_insertion(polys: &[Branch], point: &Vector3<f64>) -> Result<Insertion, String> {
    let mut ins = (0usize, 0.0f64, f64::INFINITY);
    for (c, p) in polys.iter().enumerate() {
        let (arc, dist) = p.project(point);
        if dist < ins.2 {
            ins = (c, arc, dist);
        }
    }
    let (curve, arc_raw, dist) = ins;
    let len = polys.at(curve, "curve")?.length_mm();
    let arc = if arc_raw < 2.0f64.min(0.25 * len) {
        0.0
    } else if arc_raw > len - 2.0f64.min(0.25 * len) {
        len
    } else {
        arc_raw
    };
    Ok(Insertion { curve, arc, dist })
}

/// Sorts a curve's split arcs and merges those within 0.5 mm (keeping the curve's end exact);
/// leaves at least two.
fn merge_splits(s: &mut Vec<f64>) {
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
        merged.push(s.last().copied().unwrap_or(0.0));
    }
    *s = merged;
}

/// The split pieces as edges of a graph whose nodes are the joins (and the insertion).
struct Graph {
    pieces: Vec<Piece>,
    /// Per curve, the indices of its pieces (consecutive, along the curve).
    of_curve: Vec<Range<usize>>,
    /// Node of each piece end: end e of piece p has id 2p + e (e = 0 start, 1 end).
    node_of: Vec<usize>,
    /// Piece ends at each node.
    incident: BTreeMap<usize, Vec<usize>>,
    /// The insertion's node.
    root_node: usize,
}

impl Graph {
    fn piece(&self, p: usize) -> Result<&Piece, String> {
        self.pieces.at(p, "piece")
    }
    fn node(&self, end: usize) -> Result<usize, String> {
        self.node_of.at(end, "piece end").copied()
    }
    fn ends_at(&self, node: usize) -> &[usize] {
        self.incident.get(&node).map_or(&[][..], |v| v.as_slice())
    }
}

/// The piece end sitting at arc `arc` of curve `c` (arc must be one of its splits, nearly).
fn end_at(
    pieces: &[Piece],
    of_curve: &[Range<usize>],
    c: usize,
    arc: f64,
) -> Result<usize, String> {
    let range = of_curve.at(c, "curve")?;
    let mut best = (2 * range.start, f64::INFINITY);
    for (p, pc) in range.clone().zip(pieces.span(range, "piece")?) {
        for (e, a) in [(0, pc.a), (1, pc.b)] {
            let d = (a - arc).abs();
            if d < best.1 {
                best = (2 * p + e, d);
            }
        }
    }
    Ok(best.0)
}

/// Cuts the curves at their (merged) splits and joins the pieces' ends into nodes.
fn build_graph(splits: &[Vec<f64>], joins: &[Join], ins: &Insertion) -> Result<Graph, String> {
    let mut pieces: Vec<Piece> = Vec::new();
    let mut of_curve: Vec<Range<usize>> = Vec::with_capacity(splits.len());
    for (c, s) in splits.iter().enumerate() {
        let first = pieces.len();
        for w in s.windows(2) {
            let &[a, b] = w else { continue };
            pieces.push(Piece { curve: c, a, b });
        }
        of_curve.push(first..pieces.len());
    }
    let np = pieces.len();
    let mut uf = Uf((0..2 * np).collect());
    for r in &of_curve {
        for p in r.start..r.end.saturating_sub(1) {
            uf.union(2 * p + 1, 2 * (p + 1));
        }
    }
    for j in joins {
        let r = of_curve.at(j.curve, "curve")?;
        let mine = if j.at_end {
            let last = r
                .end
                .checked_sub(1)
                .ok_or_else(|| format!("internal: curve {} has no pieces", j.curve))?;
            2 * last + 1
        } else {
            2 * r.start
        };
        let theirs = end_at(&pieces, &of_curve, j.other, j.arc)?;
        uf.union(mine, theirs);
    }
    let ins_end = end_at(&pieces, &of_curve, ins.curve, ins.arc)?;
    let node_of: Vec<usize> = (0..2 * np).map(|e| uf.find(e)).collect();
    let root_node = *node_of.at(ins_end, "piece end")?;
    let mut incident: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (e, &n) in node_of.iter().enumerate() {
        incident.entry(n).or_default().push(e);
    }
    Ok(Graph {
        pieces,
        of_curve,
        node_of,
        incident,
        root_node,
    })
}

/// How the tree is entered from the insertion.
struct Rooting {
    /// The piece end the tree is rooted at.
    root_end: usize,
    /// The piece ends leaving the insertion node in the insertion direction, with their scores.
    forward_ends: Vec<(usize, f64)>,
    /// Per piece: it leaves the insertion backwards (behind the sheath).
    blocked: Vec<bool>,
}

/// The pieces leaving the insertion node, forward or behind it. Errors if the way in is
/// ambiguous (no direction given where pieces meet) or none leaves forward.
fn find_rooting(
    g: &Graph,
    polys: &[Branch],
    curves: &[RawCurve],
    insertion_dir: Option<Vector3<f64>>,
    ins_poly: &Branch,
    ins_arc: f64,
) -> Result<Rooting, String> {
    let mut leaving: Vec<(usize, f64)> = Vec::new();
    for &e in g.ends_at(g.root_node) {
        let pc = g.piece(e / 2)?;
        let d = leave_dir(polys.at(pc.curve, "curve")?, pc, e % 2 == 0);
        let score = match insertion_dir {
            Some(dir) => d.dot(&dir),
            None => 1.0,
        };
        leaving.push((e, score));
    }
    if insertion_dir.is_none() && leaving.len() > 1 {
        let names = leaving
            .iter()
            .map(|&(e, _)| Ok(curves.at(g.piece(e / 2)?.curve, "curve")?.name.clone()))
            .collect::<Result<Vec<String>, String>>()?;
        return Err(format!(
            "the insertion {} lies where {} vessel pieces meet ({}); give [insertion] direction = [x, y, z] to say which way the wire goes in",
            fmt_point(&ins_poly.at_arc(ins_arc).0),
            leaving.len(),
            names.join(", ")
        ));
    }
    let mut blocked = vec![false; g.pieces.len()];
    let forward_ends: Vec<(usize, f64)> = leaving.iter().copied().filter(|l| l.1 > 0.0).collect();
    for &(e, s) in &leaving {
        if s <= 0.0 {
            *blocked.at_mut(e / 2, "piece")? = true;
        }
    }
    let Some(&(root_end, _)) = forward_ends
        .iter()
        .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
    else {
        return Err(format!(
            "no vessel leaves the insertion {} in the insertion direction; check [insertion] direction (and frame)",
            fmt_point(&ins_poly.at_arc(ins_arc).0)
        ));
    };
    Ok(Rooting {
        root_end,
        forward_ends,
        blocked,
    })
}

/// Mean radius of a piece (six samples), the weight of the maximum spanning tree.
fn weight(g: &Graph, polys: &[Branch], p: usize) -> Result<f64, String> {
    let pc = g.piece(p)?;
    let poly = polys.at(pc.curve, "curve")?;
    let k = 5;
    Ok((0..=k)
        .map(|i| poly.at_arc(pc.a + (pc.b - pc.a) * i as f64 / k as f64).1)
        .sum::<f64>()
        / (k + 1) as f64)
}

/// The tree as grown over the pieces.
struct Growth {
    /// Per piece: how it was entered, if it was.
    placed: Vec<Option<Placed>>,
    /// Pieces in placement order (parents before children).
    order: Vec<usize>,
    /// The piece the tree is rooted at.
    root_piece: Option<usize>,
}

/// Prim from the root node, widest piece first; a piece that closes a loop is cut, with a
/// warning.
fn grow(
    g: &Graph,
    polys: &[Branch],
    curves: &[RawCurve],
    rooting: &Rooting,
    report: &mut ImportReport,
) -> Result<Growth, String> {
    let mut placed: Vec<Option<Placed>> = vec![None; g.pieces.len()];
    let mut order: Vec<usize> = Vec::new();
    let mut visited = BTreeSet::new();
    visited.insert(g.root_node);
    // (weight bits, tie-break, piece end entered, parent piece)
    let mut heap: BinaryHeap<(u64, Reverse<usize>, usize, Option<usize>)> = BinaryHeap::new();
    heap.push((u64::MAX, Reverse(0), rooting.root_end, None));
    let mut seq = 1usize;
    let mut root_piece: Option<usize> = None;
    while let Some((_, _, e, parent)) = heap.pop() {
        let p = e / 2;
        let slot = placed.at_mut(p, "piece")?;
        if slot.is_some() {
            continue;
        }
        let forward = e % 2 == 0;
        *slot = Some(Placed { forward, parent });
        if root_piece.is_none() {
            root_piece = Some(p);
            // The other pieces leaving the insertion forward hang off the root's start.
            for &(oe, _) in &rooting.forward_ends {
                if oe != e {
                    heap.push((
                        weight(g, polys, oe / 2)?.to_bits(),
                        Reverse(seq),
                        oe,
                        Some(p),
                    ));
                    seq += 1;
                }
            }
        }
        order.push(p);
        let far = g.node(2 * p + usize::from(forward))?;
        if !visited.insert(far) {
            let pc = g.piece(p)?;
            let at = polys
                .at(pc.curve, "curve")?
                .at_arc(if forward { pc.b } else { pc.a });
            let name = &curves.at(pc.curve, "curve")?.name;
            let msg = format!(
                "loop: `{}` also joins the tree at {}; that join (mean radius {:.2} mm, the narrowest of the loop) was cut",
                name,
                fmt_point(&at.0),
                weight(g, polys, p)?
            );
            report.loops_cut.push(name.clone());
            report.warnings.push(msg);
            continue;
        }
        for &oe in g.ends_at(far) {
            let q = oe / 2;
            if q != p && placed.at(q, "piece")?.is_none() && !*rooting.blocked.at(q, "piece")? {
                heap.push((weight(g, polys, q)?.to_bits(), Reverse(seq), oe, Some(p)));
                seq += 1;
            }
        }
    }
    Ok(Growth {
        placed,
        order,
        root_piece,
    })
}

/// Per piece: it could be reached if the pieces behind the insertion were not blocked.
fn reachable(g: &Graph) -> Result<Vec<bool>, String> {
    let mut reach = vec![false; g.pieces.len()];
    let mut seen = BTreeSet::new();
    let mut stack = vec![g.root_node];
    seen.insert(g.root_node);
    while let Some(n) = stack.pop() {
        for &e in g.ends_at(n) {
            *reach.at_mut(e / 2, "piece")? = true;
            let far = g.node(e ^ 1)?;
            if seen.insert(far) {
                stack.push(far);
            }
        }
    }
    Ok(reach)
}

/// A note for each curve that lost pieces, and why.
fn report_dropped(
    g: &Graph,
    curves: &[RawCurve],
    polys: &[Branch],
    placed: &[Option<Placed>],
    reach_unblocked: &[bool],
    report: &mut ImportReport,
) -> Result<(), String> {
    for ((curve, poly), r) in curves.iter().zip(polys).zip(&g.of_curve) {
        let pieces = g.pieces.span(r, "piece")?;
        let placed = placed.span(r, "piece")?;
        let reach = reach_unblocked.span(r, "piece")?;
        let lost: f64 = pieces
            .iter()
            .zip(placed)
            .filter(|(_, pl)| pl.is_none())
            .map(|(pc, _)| pc.b - pc.a)
            .sum();
        if lost > 0.0 {
            let total = poly.length_mm();
            let why = if placed.iter().zip(reach).any(|(pl, &r)| pl.is_none() && r) {
                "behind the insertion"
            } else {
                "not connected to the insertion within the attach tolerance"
            };
            let what = if lost >= total - 1e-6 {
                format!("curve `{}` ({:.1} mm)", curve.name, total)
            } else {
                format!("{lost:.1} of {total:.1} mm of curve `{}`", curve.name)
            };
            report.notes.push(format!(
                "dropped {what} from {}: {why}",
                curve.file.display()
            ));
            report.dropped.push(curve.name.clone());
        }
    }
    Ok(())
}

/// Merges consecutive pieces of a curve, placed one after the other the same way, into branches
/// (in placement order: parents before children). A curve's first branch takes its name, further
/// ones `NAME.2`, `NAME.3`.
fn make_protos(g: &Graph, curves: &[RawCurve], growth: &Growth) -> Result<Vec<Proto>, String> {
    let mut proto_of: Vec<Option<usize>> = vec![None; g.pieces.len()];
    let mut protos: Vec<Proto> = Vec::new();
    let mut named_count: Vec<usize> = vec![0; curves.len()];
    for &p in &growth.order {
        let Some(pl) = *growth.placed.at(p, "piece")? else {
            continue;
        };
        let pc = *g.piece(p)?;
        let cont = match pl.parent {
            None => None,
            Some(q) => match *growth.placed.at(q, "piece")? {
                None => None,
                Some(ql) => {
                    let qc = g.piece(q)?;
                    let adjacent = qc.curve == pc.curve
                        && ql.forward == pl.forward
                        && ((pl.forward && (qc.b - pc.a).abs() < 1e-9)
                            || (!pl.forward && (qc.a - pc.b).abs() < 1e-9));
                    // The parent's far end must be this piece's near end (not a cut loop end).
                    adjacent.then_some(q)
                }
            },
        };
        if let Some(q) = cont
            && let Some(k) = *proto_of.at(q, "piece")?
        {
            let pr = protos.at_mut(k, "proto")?;
            pr.lo = pr.lo.min(pc.a);
            pr.hi = pr.hi.max(pc.b);
            *proto_of.at_mut(p, "piece")? = Some(k);
            continue;
        }
        let parent = match pl.parent {
            None => None,
            Some(q) => {
                let k = proto_of
                    .at(q, "piece")?
                    .ok_or_else(|| "internal: parent piece not placed".to_string())?;
                let ql = growth
                    .placed
                    .at(q, "piece")?
                    .ok_or_else(|| "internal: parent piece not placed".to_string())?;
                let qc = g.piece(q)?;
                // Joined at the parent piece's far end, or at the root's start for the other pieces
                // leaving the insertion.
                let arc = if Some(q) == growth.root_piece
                    && g.node(2 * p + usize::from(!pl.forward))? == g.root_node
                {
                    if ql.forward { qc.a } else { qc.b }
                } else if ql.forward {
                    qc.b
                } else {
                    qc.a
                };
                Some((k, arc))
            }
        };
        let count = named_count.at_mut(pc.curve, "curve")?;
        *count += 1;
        let count = *count;
        let base = &curves.at(pc.curve, "curve")?.name;
        let name = if count == 1 {
            base.clone()
        } else {
            format!("{base}.{count}")
        };
        *proto_of.at_mut(p, "piece")? = Some(protos.len());
        protos.push(Proto {
            curve: pc.curve,
            lo: pc.a,
            hi: pc.b,
            forward: pl.forward,
            parent,
            name,
        });
    }
    Ok(protos)
}

/// The branch that keeps most of its curve keeps the plain name; notes on curves split or
/// reversed.
fn name_protos(
    protos: &mut [Proto],
    curves: &[RawCurve],
    report: &mut ImportReport,
) -> Result<(), String> {
    for (c, curve) in curves.iter().enumerate() {
        // (proto, raw length)
        let ks: Vec<(usize, f64)> = protos
            .iter()
            .enumerate()
            .filter(|(_, pr)| pr.curve == c)
            .map(|(k, pr)| (k, pr.hi - pr.lo))
            .collect();
        if ks.len() > 1
            && let Some(&(first, _)) = ks.first()
            && let Some(&(best, _)) = ks
                .iter()
                .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
            && best != first
        {
            let first_name = protos.at(first, "proto")?.name.clone();
            let best_name = std::mem::replace(&mut protos.at_mut(best, "proto")?.name, first_name);
            protos.at_mut(first, "proto")?.name = best_name;
        }
        if ks.len() > 1 {
            let names = ks
                .iter()
                .map(|&(k, _)| protos.at(k, "proto").map(|pr| format!("`{}`", pr.name)))
                .collect::<Result<Vec<String>, String>>()?;
            report.notes.push(format!(
                "curve `{}` is entered in its middle: split into {}",
                curve.name,
                names.join(" and ")
            ));
        } else if let Some(&(k, _)) = ks.first()
            && !protos.at(k, "proto")?.forward
        {
            report.notes.push(format!(
                "curve `{}` runs toward the insertion: reversed",
                curve.name
            ));
        }
    }
    Ok(())
}

/// Each branch's final centreline, parents first: a child starts on its parent's conditioned
/// centreline (the shift blended out over its first mm), then is conditioned itself. Also each
/// branch's raw-to-conditioned arc map.
fn shape(
    protos: &[Proto],
    polys: &[Branch],
    tol: f64,
    conditioning: &ConditioningOptions,
    report: &mut ImportReport,
) -> Result<(Vec<Branch>, Vec<Conditioned>), String> {
    let mut finals: Vec<Branch> = Vec::with_capacity(protos.len());
    let mut arc_maps: Vec<Conditioned> = Vec::with_capacity(protos.len());
    for pr in protos {
        let (mut pts, rad) = extract(polys.at(pr.curve, "curve")?, pr.lo, pr.hi, pr.forward);
        let mut attach = None;
        if let Some((pk, parent_curve_arc)) = pr.parent {
            let parent = finals.at(pk, "branch")?;
            let raw_arc = protos.at(pk, "proto")?.branch_arc(parent_curve_arc);
            let est = arc_maps.at(pk, "branch")?.map_arc(raw_arc);
            let w = 5.0 + 2.0 * tol;
            let &first = pts
                .first()
                .ok_or_else(|| format!("internal: branch `{}` has no points", pr.name))?;
            let (arc, dist) = project_window(parent, &first, est - w, est + w);
            let (on, _) = parent.at_arc(arc);
            // Move the child's start onto the parent's centreline, blending the shift out over
            // its first few mm (no kink where it starts off the centreline).
            let shift = on - first;
            let raw = Branch::new("", pts.clone(), rad.clone(), None);
            let blend = (6.0 * dist).max(8.0).min(0.5 * raw.length_mm()).max(1e-6);
            for (p, &c) in pts.iter_mut().zip(&raw.cum_arc_mm) {
                let u = (1.0 - c / blend).clamp(0.0, 1.0);
                *p += shift * (u * u * (3.0 - 2.0 * u));
            }
            if let Some(p0) = pts.first_mut() {
                *p0 = on;
            }
            attach = Some(super::Attach {
                parent: pk,
                arc_mm: arc,
            });
        }
        let cond = condition_centreline(&pts, &rad, true, conditioning);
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
    Ok((finals, arc_maps))
}

/// Each target as (name, branch name, arc on the final branch); a warning for a point target
/// outside the lumen.
fn place_targets(
    specs: &[TargetSpec],
    curves: &[RawCurve],
    polys: &[Branch],
    protos: &[Proto],
    arc_maps: &[Conditioned],
    finals: &[Branch],
    report: &mut ImportReport,
) -> Result<Vec<(String, String, f64)>, Fail> {
    let mut targets = Vec::with_capacity(specs.len());
    for t in specs {
        let (branch, arc) = match &t.place {
            TargetWhere::CurveArc { curve, arc_mm } => {
                let Some(c) = curves.iter().position(|x| &x.name == curve) else {
                    return Err(AnatomyError::TargetBranchMissing {
                        target: t.name.clone(),
                        branch: curve.clone(),
                    }
                    .into());
                };
                let poly = polys.at(c, "curve")?;
                let len = poly.length_mm();
                if !(arc_mm.is_finite() && *arc_mm >= -1e-6 && *arc_mm <= len + 1e-6) {
                    return Err(AnatomyError::TargetArcOutside {
                        target: t.name.clone(),
                        branch: curve.clone(),
                        arc_mm: *arc_mm,
                        length_mm: len,
                    }
                    .into());
                }
                let Some(k) = protos
                    .iter()
                    .position(|p| p.curve == c && *arc_mm >= p.lo - 1e-9 && *arc_mm <= p.hi + 1e-9)
                else {
                    return Err(Fail::Slicer(format!(
                        "target `{}` lies on curve `{curve}` at arc {arc_mm} mm, which is not on a path from the insertion (that part was dropped: see the notes)",
                        t.name
                    )));
                };
                let raw = protos.at(k, "proto")?.branch_arc(*arc_mm);
                let est = arc_maps.at(k, "branch")?.map_arc(raw);
                let p = poly.at_arc(*arc_mm).0;
                let (arc, _) = project_window(finals.at(k, "branch")?, &p, est - 10.0, est + 10.0);
                (k, arc)
            }
            TargetWhere::Point { point_mm, curve } => {
                let mut best = (usize::MAX, 0.0, f64::INFINITY);
                for (k, (b, pr)) in finals.iter().zip(protos).enumerate() {
                    if let Some(cn) = curve
                        && &curves.at(pr.curve, "curve")?.name != cn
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
                        Some(cn) if curves.iter().any(|c| &c.name == cn) => Fail::Slicer(format!(
                            "target `{}`: curve `{cn}` is not on a path from the insertion (dropped: see the notes)",
                            t.name
                        )),
                        Some(cn) => Fail::Other(AnatomyError::TargetBranchMissing {
                            target: t.name.clone(),
                            branch: cn.clone(),
                        }),
                        None => Fail::Slicer(format!("target `{}`: no branch", t.name)),
                    });
                }
                let b = finals.at(best.0, "branch")?;
                let r = b.at_arc(best.1).1;
                if best.2 > r {
                    report.warnings.push(format!(
                        "target `{}` is {:.1} mm from the nearest centreline (`{}`, lumen radius {:.1} mm): outside the lumen",
                        t.name, best.2, b.name, r
                    ));
                }
                (best.0, best.1)
            }
        };
        let b = finals.at(branch, "branch")?;
        let len = b.length_mm();
        targets.push((t.name.clone(), b.name.clone(), arc.clamp(0.0, len)));
    }
    Ok(targets)
}
