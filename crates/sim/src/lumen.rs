//! The lumen as a union of tapered capsules ("tube segments") along every branch centreline, with
//! topological neighbourhoods so that a wire node can only move to tube segments connected to the
//! one that hosts it (no jumping through a wall into a neighbouring vessel), and a parry BVH for
//! global look-ups (placing a new node, checking a point anywhere).

use crate::anatomy::Anatomy;
use nalgebra::Vector3;
use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::math::Vector as PVec;
use parry3d_f64::partitioning::{Bvh, BvhBuildStrategy};

/// Arc-length radius of a tube segment's neighbourhood, mm.
const NEIGHBOURHOOD_MM: f64 = 4.5;
/// A point's clearance against one tube segment, with what [`Lumen::query_of`] needs to finish the
/// query for the winner.
#[derive(Debug, Clone, Copy)]
struct Gap {
    /// Distance from the axis minus (radius − margin), mm.
    clearance_mm: f64,
    /// Axis parameter of the projection, in [0, 1].
    t: f64,
    /// Offset of the point from its projection on the axis.
    off: Vector3<f64>,
    /// `|off|`, mm.
    dist: f64,
    /// Lumen radius at the projection, mm.
    radius_mm: f64,
}

/// Rounding allowance of the segment-skipping bound in [`Lumen::query_local`], mm.
const BOUND_SLACK_MM: f64 = 1e-6;

/// One tapered capsule of the lumen.
#[derive(Debug, Clone)]
pub struct TubeSegment {
    /// Start point on the centreline, mm.
    pub a_mm: Vector3<f64>,
    /// End point on the centreline, mm.
    pub b_mm: Vector3<f64>,
    /// Lumen radius at `a`, mm.
    pub ra_mm: f64,
    /// Lumen radius at `b`, mm.
    pub rb_mm: f64,
    /// Branch index.
    pub branch: usize,
    /// Arc length of `a` along its branch, mm.
    pub arc_a_mm: f64,
}

impl TubeSegment {
    /// Projection of `p` on the segment's axis: (parameter t ∈ [0, 1], axis point, lumen radius there).
    #[inline]
    fn project(&self, p: &Vector3<f64>) -> (f64, Vector3<f64>, f64) {
        let d = self.b_mm - self.a_mm;
        let l2 = d.norm_squared();
        let t = if l2 > 0.0 {
            ((p - self.a_mm).dot(&d) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (
            t,
            self.a_mm + d * t,
            self.ra_mm + (self.rb_mm - self.ra_mm) * t,
        )
    }
}

/// Result of a lumen query for one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LumenQuery {
    /// Tube segment that contains the point most deeply (the new host).
    pub segment: u32,
    /// Signed clearance: distance from the centreline minus (radius − margin); ≤ 0 inside.
    pub clearance_mm: f64,
    /// Outward unit normal at the point (from the centreline toward the point).
    pub normal: Vector3<f64>,
    /// Lumen radius at the projection, mm.
    pub radius_mm: f64,
    /// Arc length of the projection along the host branch, mm.
    pub branch_arc_mm: f64,
}

/// The lumen of an anatomy, ready for fast queries.
#[derive(Debug, Clone)]
pub struct Lumen {
    segments: Vec<TubeSegment>,
    /// For each segment, the segments within `NEIGHBOURHOOD_MM` of arc distance along the tree.
    neighbours: Vec<Vec<u32>>,
    /// For each segment, its midpoint and a reach (half length plus the larger radius): a point
    /// `p` has clearance at least `|p − mid| − reach + margin` against it, which lets
    /// [`Lumen::query_local`] skip segments that cannot beat the host.
    reach: Vec<(Vector3<f64>, f64)>,
    bvh: Bvh,
}

impl Lumen {
    /// Builds the tube segments, their neighbourhoods and the BVH.
    pub fn new(anatomy: &Anatomy) -> Self {
        let mut segments = Vec::new();
        let mut first_of_branch = Vec::with_capacity(anatomy.branches.len());
        for (bi, br) in anatomy.branches.iter().enumerate() {
            first_of_branch.push(segments.len());
            let pieces = br.points_mm.windows(2).zip(br.radii_mm.windows(2));
            for ((p, r), &arc) in pieces.zip(&br.cum_arc_mm) {
                let (&[a_mm, b_mm], &[ra_mm, rb_mm]) = (p, r) else {
                    continue;
                };
                segments.push(TubeSegment {
                    a_mm,
                    b_mm,
                    ra_mm,
                    rb_mm,
                    branch: bi,
                    arc_a_mm: arc,
                });
            }
        }
        first_of_branch.push(segments.len());
        // Graph over segments: consecutive segments of a branch, and a child's first segment to the
        // parent's segment(s) at the attach arc. Edge weights are arc lengths.
        let n = segments.len();
        let mut adj: Vec<Vec<(u32, f64)>> = vec![Vec::new(); n];
        // `first_of_branch` holds each branch's first segment and, last, `segments.len()`.
        let span = |b: usize| {
            let lo = first_of_branch.get(b).copied().unwrap_or(n);
            lo..first_of_branch.get(b + 1).copied().unwrap_or(lo)
        };
        let mut link = |a: usize, b: usize, w: f64| {
            if let Some(v) = adj.get_mut(a) {
                v.push((b as u32, w));
            }
        };
        for (bi, br) in anatomy.branches.iter().enumerate() {
            // A child branch starts on its parent's centreline, so its first millimetres run inside
            // the parent's lumen. That stretch costs no topological distance: otherwise, in a wide
            // parent (the aorta), the ostium would lie outside the neighbourhood of the parent
            // segments the tip rides on, and the tip would meet a closed wall where the branch opens.
            let inside_mm = Self::inside_parent_mm(&segments, &first_of_branch, anatomy, bi);
            let free = |arc: f64| (arc - inside_mm).max(0.0);
            let own = span(bi);
            for s in own.start..own.end.saturating_sub(1) {
                let Some(seg) = segments.get(s) else {
                    continue;
                };
                let len = (seg.b_mm - seg.a_mm).norm();
                let w = free(seg.arc_a_mm + len) - free(seg.arc_a_mm);
                link(s, s + 1, w);
                link(s + 1, s, w);
            }
            if let Some(att) = &br.attach {
                let c0 = own.start;
                if c0 >= own.end {
                    continue;
                }
                for s in span(att.parent) {
                    let Some(seg) = segments.get(s) else {
                        continue;
                    };
                    let len = (seg.b_mm - seg.a_mm).norm();
                    if att.arc_mm >= seg.arc_a_mm - 1e-9 && att.arc_mm <= seg.arc_a_mm + len + 1e-9
                    {
                        link(s, c0, 0.5 * len);
                        link(c0, s, 0.5 * len);
                    }
                }
            }
        }
        // Bounded Dijkstra-like expansion (graphs are tiny and nearly linear; a simple label-correcting
        // BFS is enough and deterministic).
        let mut neighbours = Vec::with_capacity(n);
        let mut dist = vec![f64::INFINITY; n];
        let mut touched = Vec::new();
        for (s, ds) in (0..n).zip(0..) {
            let mut stack = vec![ds];
            if let Some(d) = dist.get_mut(s) {
                *d = 0.0;
            }
            touched.push(s);
            while let Some(u) = stack.pop() {
                // Every stacked entry is a segment: `dist` and `adj` have one entry per segment.
                let (Some(&du), Some(edges)) = (dist.get(u as usize), adj.get(u as usize)) else {
                    continue;
                };
                for &(v, w) in edges {
                    let Some(dv) = dist.get_mut(v as usize) else {
                        continue;
                    };
                    let nd = du + w;
                    if nd < *dv && nd <= NEIGHBOURHOOD_MM {
                        if dv.is_infinite() {
                            touched.push(v as usize);
                        }
                        *dv = nd;
                        stack.push(v);
                    }
                }
            }
            let mut list: Vec<u32> = touched.iter().map(|&t| t as u32).collect();
            list.sort_unstable();
            neighbours.push(list);
            for &t in &touched {
                if let Some(d) = dist.get_mut(t) {
                    *d = f64::INFINITY;
                }
            }
            touched.clear();
        }
        let aabbs: Vec<Aabb> = segments
            .iter()
            .map(|s| {
                let r = s.ra_mm.max(s.rb_mm);
                let lo = s.a_mm.inf(&s.b_mm).add_scalar(-r);
                let hi = s.a_mm.sup(&s.b_mm).add_scalar(r);
                Aabb::new(PVec::new(lo.x, lo.y, lo.z), PVec::new(hi.x, hi.y, hi.z))
            })
            .collect();
        let bvh = Bvh::from_leaves(BvhBuildStrategy::default(), &aabbs);
        let reach = segments
            .iter()
            .map(|s| {
                let mid = (s.a_mm + s.b_mm) * 0.5;
                (mid, 0.5 * (s.b_mm - s.a_mm).norm() + s.ra_mm.max(s.rb_mm))
            })
            .collect();
        Self {
            segments,
            neighbours,
            reach,
            bvh,
        }
    }

    /// Arc length along branch `bi` from its start to where its centreline leaves the parent's
    /// lumen, mm (0 for the root).
    fn inside_parent_mm(
        segments: &[TubeSegment],
        first_of_branch: &[usize],
        anatomy: &Anatomy,
        bi: usize,
    ) -> f64 {
        let Some(br) = anatomy.branches.get(bi) else {
            return 0.0;
        };
        let Some(att) = &br.attach else {
            return 0.0;
        };
        let (Some(&lo), Some(&hi)) = (
            first_of_branch.get(att.parent),
            first_of_branch.get(att.parent + 1),
        ) else {
            return 0.0;
        };
        let parent = lo..hi;
        let inside = |p: &Vector3<f64>| {
            parent.clone().any(|s| {
                segments.get(s).is_some_and(|seg| {
                    let (_, c, r) = seg.project(p);
                    (p - c).norm() < r
                })
            })
        };
        br.points_mm
            .iter()
            .zip(&br.cum_arc_mm)
            .find(|(p, _)| !inside(p))
            .map_or_else(|| br.length_mm(), |(_, &arc)| arc)
    }

    /// All tube segments.
    pub fn segments(&self) -> &[TubeSegment] {
        &self.segments
    }

    /// Clearance of `p` against segment `s`, with margin `margin_mm` (the wire radius); `None` if
    /// `s` is not a segment.
    #[inline]
    fn gap(&self, s: u32, p: &Vector3<f64>, margin_mm: f64) -> Option<Gap> {
        self.segments.get(s as usize).map(|seg| {
            let (t, c, r) = seg.project(p);
            let off = p - c;
            let dist = off.norm();
            Gap {
                clearance_mm: dist - (r - margin_mm),
                t,
                off,
                dist,
                radius_mm: r,
            }
        })
    }

    /// The query result of `p` hosted by segment `s` at `gap` (normal and arc computed here, once,
    /// for the winner of a scan).
    fn query_of(&self, s: u32, gap: &Gap) -> LumenQuery {
        let arc = self.segments.get(s as usize).map_or(0.0, |seg| {
            seg.arc_a_mm + gap.t * (seg.b_mm - seg.a_mm).norm()
        });
        LumenQuery {
            segment: s,
            clearance_mm: gap.clearance_mm,
            normal: if gap.dist > 1e-12 {
                gap.off / gap.dist
            } else {
                Vector3::zeros()
            },
            radius_mm: gap.radius_mm,
            branch_arc_mm: arc,
        }
    }

    /// Of `(segment, gap)` candidates in order, the first with the least clearance (none if no
    /// clearance is below infinity).
    fn nearest(cands: impl Iterator<Item = (u32, Gap)>) -> Option<(u32, Gap)> {
        let mut winner: Option<(u32, Gap)> = None;
        for (s, g) in cands {
            let best = winner
                .as_ref()
                .map_or(f64::INFINITY, |(_, w)| w.clearance_mm);
            if g.clearance_mm < best {
                winner = Some((s, g));
            }
        }
        winner
    }

    /// Queries `p` against the neighbourhood of `host` (topology-preserving).
    pub fn query_local(&self, host: u32, p: &Vector3<f64>, margin_mm: f64) -> LumenQuery {
        let best = LumenQuery {
            segment: host,
            clearance_mm: f64::INFINITY,
            normal: Vector3::zeros(),
            radius_mm: 0.0,
            branch_arc_mm: 0.0,
        };
        let Some(list) = self.neighbours.get(host as usize) else {
            return best;
        };
        // The host's clearance bounds the answer from above, so a segment whose lower bound lies
        // above it can never be the nearest and is skipped. The scan is otherwise the plain one, in
        // list order (the first segment with the least clearance wins ties), and the normal and
        // arc are computed for the winner only: the result is the same as a full scan's.
        let Some(at_host) = self.gap(host, p, margin_mm) else {
            return best;
        };
        let limit = at_host.clearance_mm + BOUND_SLACK_MM - margin_mm;
        let cands = list.iter().filter_map(|&s| {
            if s == host {
                return Some((s, at_host));
            }
            if let Some((mid, reach)) = self.reach.get(s as usize) {
                let bound = limit + reach;
                if bound < 0.0 || (p - mid).norm_squared() > bound * bound {
                    return None;
                }
            }
            self.gap(s, p, margin_mm).map(|g| (s, g))
        });
        match Self::nearest(cands) {
            Some((s, g)) => self.query_of(s, &g),
            None => best,
        }
    }

    /// Queries `p` against every segment whose bounding box contains it (through the BVH); if none
    /// does, against all segments. Used to place new nodes and for checks, not in the inner loop.
    pub fn query_global(&self, p: &Vector3<f64>, margin_mm: f64) -> LumenQuery {
        let q = PVec::new(p.x, p.y, p.z);
        let aabb = Aabb::new(q, q);
        let none = LumenQuery {
            segment: 0,
            clearance_mm: f64::INFINITY,
            normal: Vector3::zeros(),
            radius_mm: 0.0,
            branch_arc_mm: 0.0,
        };
        let gap = |s: u32| self.gap(s, p, margin_mm).map(|g| (s, g));
        let mut hits = self.bvh.intersect_aabb(&aabb).peekable();
        let winner = if hits.peek().is_some() {
            Self::nearest(hits.filter_map(gap))
        } else {
            Self::nearest((0..self.segments.len() as u32).filter_map(gap))
        };
        winner.map_or(none, |(s, g)| self.query_of(s, &g))
    }

    /// Whether `p` lies inside (clearance ≤ 0 with `margin_mm`) any tube segment of `branch`.
    pub fn inside_branch(&self, branch: usize, p: &Vector3<f64>, margin_mm: f64) -> bool {
        (0u32..)
            .zip(&self.segments)
            .filter(|(_, seg)| seg.branch == branch)
            .any(|(s, _)| {
                self.gap(s, p, margin_mm)
                    .is_some_and(|g| g.clearance_mm <= 0.0)
            })
    }

    /// Branch of a segment.
    pub fn branch_of(&self, segment: u32) -> usize {
        self.segments.get(segment as usize).map_or(0, |s| s.branch)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::anatomy::{AnatomyKind, generate};

    #[test]
    fn the_bounded_local_query_equals_a_full_scan_of_the_neighbourhood() {
        // Random points around every segment (inside, at and beyond the wall) of every generator:
        // the skipping scan returns exactly what scanning the whole neighbourhood returns.
        let mut rng = crate::rng::SplitMix64::new(17);
        for kind in [
            AnatomyKind::Coronary,
            AnatomyKind::Carotid,
            AnatomyKind::Renal,
        ] {
            let lumen = Lumen::new(&generate(kind, None));
            for (host, seg) in (0u32..).zip(lumen.segments()) {
                for _ in 0..8 {
                    let t = rng.range(0.0, 1.0);
                    let r = seg.ra_mm.max(seg.rb_mm) * rng.range(0.0, 1.6);
                    let d = Vector3::new(
                        rng.range(-1.0, 1.0),
                        rng.range(-1.0, 1.0),
                        rng.range(-1.0, 1.0),
                    );
                    let p = seg.a_mm + (seg.b_mm - seg.a_mm) * t + d.normalize() * r;
                    let margin = rng.range(0.0, 0.5);
                    let list = lumen.neighbours.get(host as usize).unwrap();
                    let full = Lumen::nearest(
                        list.iter()
                            .filter_map(|&s| lumen.gap(s, &p, margin).map(|g| (s, g))),
                    )
                    .map(|(s, g)| lumen.query_of(s, &g))
                    .unwrap();
                    assert_eq!(
                        lumen.query_local(host, &p, margin),
                        full,
                        "{kind:?} host {host} at {p:?}"
                    );
                }
            }
        }
    }

    /// Segment of `branch` whose arc interval holds `arc_mm`.
    fn segment_at(lumen: &Lumen, branch: usize, arc_mm: f64) -> u32 {
        lumen
            .segments()
            .iter()
            .position(|s| s.branch == branch && s.arc_a_mm + (s.b_mm - s.a_mm).norm() >= arc_mm)
            .unwrap() as u32
    }

    #[test]
    fn an_ostium_in_a_wide_parent_is_open_to_the_parent_segment_beside_it() {
        // The renal artery starts on the aortic centreline, 10 mm inside the aorta; its ostium (where
        // it leaves the aortic wall) must be in the neighbourhood of the aortic segment at the
        // attach, or a tip riding the aortic wall meets a closed wall where the renal opens.
        for kind in [AnatomyKind::Renal, AnatomyKind::Carotid] {
            let anatomy = generate(kind, None);
            let lumen = Lumen::new(&anatomy);
            for (bi, br) in anatomy.branches.iter().enumerate() {
                let Some(att) = &br.attach else { continue };
                let parent_r = anatomy.branches[att.parent].at_arc(att.arc_mm).1;
                if parent_r < 5.0 {
                    continue;
                }
                let host = segment_at(&lumen, att.parent, att.arc_mm);
                // A point on the child's centreline 2 mm outside the parent's wall.
                let inside = Lumen::inside_parent_mm(
                    &lumen.segments,
                    &first_segments(&anatomy),
                    &anatomy,
                    bi,
                );
                assert!(inside > 0.5 * parent_r, "{}: {inside}", br.name);
                let (p, _) = br.at_arc(inside + 2.0);
                let q = lumen.query_local(host, &p, 0.0);
                assert!(
                    q.clearance_mm < 0.0 && lumen.branch_of(q.segment) == bi,
                    "{} {}: ostium point not reachable from the parent (clearance {:.2} mm)",
                    anatomy.name,
                    br.name,
                    q.clearance_mm
                );
            }
        }
    }

    fn first_segments(anatomy: &Anatomy) -> Vec<usize> {
        let mut out = vec![0];
        for br in &anatomy.branches {
            out.push(out.last().unwrap() + br.points_mm.len().saturating_sub(1));
        }
        out
    }

    #[test]
    fn a_point_in_a_neighbouring_vessel_is_not_reachable_through_the_wall() {
        // The topology still holds: from the aorta's first segment, the renal ostium 55 mm up is not
        // in the neighbourhood.
        let anatomy = generate(AnatomyKind::Renal, None);
        let lumen = Lumen::new(&anatomy);
        let lra = anatomy.branch_index("LRA").unwrap();
        let (p, _) = anatomy.branches[lra].at_arc(20.0);
        let q = lumen.query_local(0, &p, 0.0);
        assert!(q.clearance_mm > 0.0 && lumen.branch_of(q.segment) == 0);
    }
}
