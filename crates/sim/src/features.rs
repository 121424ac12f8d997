//! The feature function: one function of (tip pose, vessel map, target path) used by the simulator
//! and, later, by the deployed daemon on the perceived tip, so that the policy sees the same state
//! layout in training and deployment.
//!
//! Layouts live in [`crate::layout`] (every entry named, scaled through its table entry, version
//! derived from the table). Two observation modes ([`ObsMode`]), each with its own layout:
//!
//! - `route` ([`ROUTE`]): `s_pose (12) ‖ s_env (38) ‖ g_goal (4)` = [`OBS_DIM`] floats. s_env samples
//!   the *target path* ahead of the tip, so branch choice is given; kept as an ablation and for the
//!   policies trained with it.
//! - `local` ([`LOCAL`]), the paper's state s_t = [s_env, s_pose]: `s_pose (12) ‖ s_local (25) ‖
//!   g_goal (4)` = [`LOCAL_OBS_DIM`] floats. s_local is the vessel geometry around the tip, computed
//!   from the vessel map alone (never from the target path): the lumen radius, centreline direction
//!   and curvature of the vessel the tip is in, and the branches of the nearest bifurcation ahead in
//!   it with their directions and radii, in a fixed order that does not depend on the target (the
//!   vessel continuing first, then the side branches by take-off position). The goal enters only as
//!   g_goal, the target position relative to the tip.
//!
//! The classifier's vector input ([`CLASSIFIER`]) is `s_pose ‖ g_goal ‖ s_geo` in both modes.
//! Vectors are in the tip frame (x along the tip direction, y along the bend direction, z = x × y)
//! unless named `world`.

use crate::SimError;
use crate::anatomy::{Anatomy, TargetPath};
use crate::layout;
pub use crate::layout::{CLASSIFIER, CLASSIFIER_MAP, LOCAL, Layout, ROUTE};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Which policy observation the feature function writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObsMode {
    /// The first layout: target-path samples ahead of the tip (branch choice given).
    #[default]
    Route,
    /// The paper's state: local vessel geometry, tip pose, goal relative to the tip.
    Local,
}

impl ObsMode {
    /// Both modes, in a fixed order.
    pub const ALL: [ObsMode; 2] = [ObsMode::Route, ObsMode::Local];

    /// The lowercase name (`"route"`, `"local"`).
    pub fn as_str(self) -> &'static str {
        match self {
            ObsMode::Route => "route",
            ObsMode::Local => "local",
        }
    }

    /// Length of the flat policy observation.
    pub fn dim(self) -> usize {
        match self {
            ObsMode::Route => OBS_DIM,
            ObsMode::Local => LOCAL_OBS_DIM,
        }
    }

    /// The mode's layout (its name is the mode's name).
    pub fn layout(self) -> &'static Layout {
        match self {
            ObsMode::Route => &ROUTE,
            ObsMode::Local => &LOCAL,
        }
    }

    /// Names of the flat observation's entries, in order.
    pub fn names(self) -> Vec<&'static str> {
        self.layout().names()
    }

    /// Layout version of the mode (exported policies carry it; a runtime refuses a mismatch).
    pub fn layout_version(self) -> String {
        self.layout().version()
    }
}

impl fmt::Display for ObsMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// An unknown observation mode name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown observation mode `{0}` (expected route or local)")]
pub struct UnknownObsMode(pub String);

impl FromStr for ObsMode {
    type Err = UnknownObsMode;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "route" => Ok(ObsMode::Route),
            "local" => Ok(ObsMode::Local),
            _ => Err(UnknownObsMode(s.to_string())),
        }
    }
}

/// Length of s_pose.
pub const POSE_DIM: usize = 12;
/// Length of s_env.
pub const ENV_DIM: usize = 38;
/// Length of g_goal.
pub const GOAL_DIM: usize = 4;
/// Length of s_geo (classifier cues).
pub const GEO_DIM: usize = 8;
/// Length of s_map (the classifier's vessel-map cues, [`map_cues`]).
pub const MAP_DIM: usize = 3;
/// Length of the policy observation.
pub const OBS_DIM: usize = POSE_DIM + ENV_DIM + GOAL_DIM;
/// Length of the classifier's vector input `s_pose ‖ g_goal ‖ s_geo`.
pub const CLASSIFIER_VEC_DIM: usize = POSE_DIM + GOAL_DIM + GEO_DIM;
/// Length of s_local (the `local` mode's vessel geometry).
pub const LOCAL_ENV_DIM: usize = 25;
/// Length of the `local` policy observation.
pub const LOCAL_OBS_DIM: usize = POSE_DIM + LOCAL_ENV_DIM + GOAL_DIM;
/// Arc ahead of the tip (and after a bifurcation) at which the local directions are taken, mm.
pub const LOCAL_AHEAD_MM: f64 = 8.0;
/// Branch slots of the nearest bifurcation ahead in s_local.
pub const BIFURCATION_SLOTS: usize = 3;
/// Arc offsets of the path samples ahead of the tip, mm.
pub const LOOKAHEAD_MM: [f64; 8] = [2.0, 4.0, 6.0, 8.0, 12.0, 16.0, 24.0, 32.0];

/// The tip state the features are computed from (simulated, or estimated by perception).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipState {
    /// Tip position, mm, world.
    pub tip_mm: Vector3<f64>,
    /// Unit tip direction, world.
    pub tip_dir: Vector3<f64>,
    /// Unit bend direction (perpendicular to the tip direction), world.
    pub bend_dir: Vector3<f64>,
    /// Inserted length, mm.
    pub inserted_mm: f64,
    /// Last action a ∈ [-1, 1]².
    pub last_action: [f64; 2],
}

/// Features of one state.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// s_pose: tip position relative to the insertion /100 mm (3), tip dir (3), bend dir (3),
    /// inserted length /100 mm (1), last action (2); directions in world.
    pub s_pose: [f32; POSE_DIM],
    /// s_env: 8 path samples ahead in the tip frame /10 mm (24), lumen radii there /5 mm (8), distance
    /// to the next bifurcation /20 mm clamped to 5 (1), path direction after it in the tip frame (3),
    /// remaining path /100 mm (1), deviation over local radius (1).
    pub s_env: [f32; ENV_DIM],
    /// g_goal: target relative to the tip in the tip frame /50 mm (3), distance /100 mm (1).
    pub g_goal: [f32; GOAL_DIM],
    /// s_geo (classifier cues): path curvature at the tip ×10 mm (1), lumen radius /5 mm (1), next
    /// bifurcation /10 mm clamped to 3 (1), since the last one /5 mm clamped to 3 (1), remaining
    /// /15 mm clamped to 20 (1), angle between tip and path tangent /π (1), branches at the next
    /// bifurcation /4 (1), deviation from the path centreline over the local radius, clamped to 10
    /// (1). The distances are scaled so that 1.0 falls on the phase boundaries of the default oracle
    /// (10 mm before a bifurcation, 5 mm after it, 15 mm before the target), where a classifier needs
    /// its resolution.
    pub s_geo: [f32; GEO_DIM],
    /// Projected arc length on the path, mm.
    pub progress_mm: f64,
    /// Distance from the path centreline, mm.
    pub deviation_mm: f64,
    /// Arc to the next bifurcation ahead, mm.
    pub next_bifurcation_mm: Option<f64>,
    /// Arc since the last bifurcation behind, mm.
    pub since_bifurcation_mm: Option<f64>,
    /// Remaining path length, mm.
    pub remaining_mm: f64,
    /// Lumen radius at the projection, mm.
    pub lumen_radius_mm: f64,
    /// Which flat observation [`Observation::write_flat`] writes.
    pub mode: ObsMode,
    /// s_local (mode `local`; zeros in mode `route`): lumen radius /5 mm (1), centreline tangent
    /// (3) and the tangent [`LOCAL_AHEAD_MM`] ahead (3) in the tip frame, centreline curvature
    /// ×10 mm (1), distance from the centreline over the radius clamped to 10 (1), radius ahead
    /// /5 mm (1), arc to the vessel's end /100 mm clamped to 3 (1), arc to the nearest bifurcation
    /// ahead /20 mm clamped to 5 (1), number of branches there /4 (1), and [`BIFURCATION_SLOTS`]
    /// branch slots of (direction in the tip frame (3), radius /5 mm (1)), zeros where empty: the
    /// vessel continuing past the bifurcation first, then the side branches leaving there in order
    /// of take-off. Nothing in it depends on the target.
    pub s_local: [f32; LOCAL_ENV_DIM],
}

/// Tip frame: rows are the frame axes in world coordinates.
fn tip_frame(t: &TipState) -> [Vector3<f64>; 3] {
    let x = t.tip_dir.try_normalize(1e-12).unwrap_or_else(Vector3::x);
    let y0 = t.bend_dir - x * x.dot(&t.bend_dir);
    let y = y0.try_normalize(1e-9).unwrap_or_else(|| {
        let a = if x.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        (a - x * x.dot(&a)).normalize()
    });
    [x, y, x.cross(&y)]
}

#[inline]
/// Sets `out[i] = Some(v)` (a no-op past the end: the layouts' offsets are in range).
fn put(out: &mut [Option<f64>], i: usize, v: f64) {
    if let Some(o) = out.get_mut(i) {
        *o = Some(v);
    }
}

fn in_frame(f: &[Vector3<f64>; 3], v: &Vector3<f64>) -> [f64; 3] {
    [f[0].dot(v), f[1].dot(v), f[2].dot(v)]
}

/// The features of a tip whose projection on the path is known: arc `progress_mm`, distance
/// `deviation_mm` from the centreline (`TargetPath::project`). The env passes its
/// [`crate::StepInfo`]'s projection, so that the observation and the step info (and the oracle labels
/// computed from it) never disagree about where on the path the tip is; projecting again, even near
/// the same arc, can pick another local minimum on a tortuous path.
///
/// `mode` picks the flat observation; s_pose, g_goal and s_geo (the classifier's cues) are the same
/// in both modes.
pub fn features_at(
    tip: &TipState,
    anatomy: &Anatomy,
    path: &TargetPath,
    progress_mm: f64,
    deviation_mm: f64,
    mode: ObsMode,
) -> Observation {
    let frame = tip_frame(tip);
    let (s, e) = (progress_mm, deviation_mm);
    let rel = tip.tip_mm - anatomy.insertion_mm;
    let pose_raw = [
        rel.x,
        rel.y,
        rel.z,
        frame[0].x,
        frame[0].y,
        frame[0].z,
        frame[1].x,
        frame[1].y,
        frame[1].z,
        tip.inserted_mm,
        tip.last_action[0],
        tip.last_action[1],
    ]
    .map(Some);
    let mut s_pose = [0f32; POSE_DIM];
    layout::S_POSE.encode_into(&pose_raw, &mut s_pose);

    let mut env_raw: [Option<f64>; ENV_DIM] = [None; ENV_DIM];
    for (k, off) in LOOKAHEAD_MM.iter().enumerate() {
        let (p, r, _) = path.at_arc(s + off);
        let v = in_frame(&frame, &(p - tip.tip_mm));
        for (d, vd) in v.into_iter().enumerate() {
            put(&mut env_raw, 3 * k + d, vd);
        }
        put(&mut env_raw, 24 + k, r);
    }
    let next = path.next_bifurcation(s);
    let next_mm = next.map(|b| b.arc_mm - s);
    env_raw[32] = next_mm;
    if let Some(b) = next {
        let v = in_frame(&frame, &b.path_dir);
        for (d, vd) in v.into_iter().enumerate() {
            put(&mut env_raw, 33 + d, vd);
        }
    }
    let remaining = (path.length_mm() - s).max(0.0);
    env_raw[36] = Some(remaining);
    let (_, r_here, tan_here) = path.at_arc(s);
    let deviation_ratio = e / r_here.max(1e-6);
    env_raw[37] = Some(deviation_ratio);
    let mut s_env = [0f32; ENV_DIM];
    layout::S_ENV_ROUTE.encode_into(&env_raw, &mut s_env);

    let tgt_pt = path.points_mm.last().copied().unwrap_or(tip.tip_mm);
    let g = in_frame(&frame, &(tgt_pt - tip.tip_mm));
    let dist = (tgt_pt - tip.tip_mm).norm();
    let mut g_goal = [0f32; GOAL_DIM];
    layout::G_GOAL.encode_into(&[g[0], g[1], g[2], dist].map(Some), &mut g_goal);

    let (_, _, t_a) = path.at_arc(s - 2.0);
    let (_, _, t_b) = path.at_arc(s + 2.0);
    let curv = t_a.dot(&t_b).clamp(-1.0, 1.0).acos() / 4.0;
    let since = path.prev_bifurcation(s).map(|b| s - b.arc_mm);
    let angle = tip.tip_dir.dot(&tan_here).clamp(-1.0, 1.0).acos();
    let n_branches = next.map_or(0, |b| 1 + b.other_branches.len());
    let geo_raw = [
        Some(curv),
        Some(r_here),
        next_mm,
        since,
        Some(remaining),
        Some(angle),
        Some(n_branches as f64),
        Some(deviation_ratio),
    ];
    let mut s_geo = [0f32; GEO_DIM];
    layout::S_GEO.encode_into(&geo_raw, &mut s_geo);
    Observation {
        s_pose,
        s_env,
        g_goal,
        s_geo,
        progress_mm: s,
        deviation_mm: e,
        next_bifurcation_mm: next_mm,
        since_bifurcation_mm: since,
        remaining_mm: remaining,
        lumen_radius_mm: r_here,
        mode,
        s_local: match mode {
            ObsMode::Route => [0.0; LOCAL_ENV_DIM],
            ObsMode::Local => local_geometry(tip, &frame, anatomy),
        },
    }
}

/// The largest clearance of `p` over `branches` (radius at the branch's nearest centreline point
/// minus the distance to it), mm: > 0 inside their union. `None` without branches.
fn clearance_in<'a>(
    branches: impl Iterator<Item = &'a crate::anatomy::Branch>,
    p: &Vector3<f64>,
) -> Option<f64> {
    branches
        .map(|b| {
            let (arc, d) = b.project(p);
            b.at_arc(arc).1 - d
        })
        .reduce(f64::max)
}

/// s_map, the classifier's vessel-map cues ([`layout::S_MAP`]), of a tip heading to `target`:
/// the least wall clearance of the tip and of the points one and two `segment_mm` behind it along
/// its direction (a straight distal wire) less `wire_radius_mm`, the tip's clearance in all tubes
/// minus that in the target path's, and the arc past the next path take-off on a path vessel. They
/// read the tip's position and direction, the anatomy and the target only, so the simulator's tip and
/// the perceived one give them alike; the simulator's own tip contact and wrong-branch flags, which
/// the oracle reads, come from the wire's nodes and hosts and stay privileged.
pub fn map_cues(
    tip: &TipState,
    anatomy: &Anatomy,
    target: usize,
    wire_radius_mm: f64,
    segment_mm: f64,
) -> [f32; MAP_DIM] {
    let u = tip
        .tip_dir
        .try_normalize(1e-12)
        .unwrap_or_else(Vector3::zeros);
    let clearance = (0..3)
        .filter_map(|k| {
            clearance_in(
                anatomy.branches.iter(),
                &(tip.tip_mm - u * (k as f64 * segment_mm)),
            )
        })
        .reduce(f64::min)
        .map(|c| c - wire_radius_mm);
    let lineage = anatomy
        .targets
        .get(target)
        .map(|t| anatomy.lineage(t.branch))
        .unwrap_or_default();
    let all = clearance_in(anatomy.branches.iter(), &tip.tip_mm);
    let on_path = clearance_in(
        lineage.iter().filter_map(|&b| anatomy.branches.get(b)),
        &tip.tip_mm,
    );
    let off_path = all.zip(on_path).map(|(a, p)| (a - p).max(0.0));
    let overshoot = host_vessel(anatomy, &tip.tip_mm).and_then(|(host, arc, _)| {
        let k = lineage.iter().position(|&b| b == host)?;
        let next = anatomy.branches.get(*lineage.get(k + 1)?)?;
        Some((arc - next.attach.as_ref()?.arc_mm).max(-10.0))
    });
    let mut out = [0f32; MAP_DIM];
    layout::S_MAP.encode_into(&[clearance, off_path, overshoot], &mut out);
    out
}

/// The vessel the tip is in, from the vessel map alone: the branch whose centreline is nearest
/// relative to its radius (near an ostium the parent, whose lumen holds the tip, wins over the
/// child's first millimetres); ties go to the lower index. Returns (branch, arc, distance), mm.
pub fn host_vessel(anatomy: &Anatomy, p: &Vector3<f64>) -> Option<(usize, f64, f64)> {
    let mut best: Option<(usize, f64, f64, f64)> = None;
    for (i, b) in anatomy.branches.iter().enumerate() {
        let (arc, d) = b.project(p);
        let (_, r) = b.at_arc(arc);
        let ratio = d / r.max(1e-6);
        if best.is_none_or(|(_, _, _, q)| ratio < q) {
            best = Some((i, arc, d, ratio));
        }
    }
    best.map(|(i, a, d, _)| (i, a, d))
}

/// Unit direction from the point at `arc0` of branch `b` to the point `LOCAL_AHEAD_MM` further
/// (clamped to the branch), or `None` for a branch too short to give one.
fn ahead_dir(b: &crate::anatomy::Branch, arc0: f64) -> Option<Vector3<f64>> {
    let a1 = (arc0 + LOCAL_AHEAD_MM).min(b.length_mm());
    if a1 - arc0 < 0.5 {
        return None;
    }
    let (p0, _) = b.at_arc(arc0);
    let (p1, _) = b.at_arc(a1);
    (p1 - p0).try_normalize(1e-9)
}

/// s_local of a tip (see [`Observation::s_local`]).
fn local_geometry(
    tip: &TipState,
    frame: &[Vector3<f64>; 3],
    anatomy: &Anatomy,
) -> [f32; LOCAL_ENV_DIM] {
    let raw = local_geometry_raw(tip, frame, anatomy);
    let mut out = [0f32; LOCAL_ENV_DIM];
    layout::S_ENV_LOCAL.encode_into(&raw, &mut out);
    out
}

/// The raw values of s_local, in the order of [`layout::S_ENV_LOCAL`] (`None`: absent).
fn local_geometry_raw(
    tip: &TipState,
    frame: &[Vector3<f64>; 3],
    anatomy: &Anatomy,
) -> [Option<f64>; LOCAL_ENV_DIM] {
    let mut out: [Option<f64>; LOCAL_ENV_DIM] = [None; LOCAL_ENV_DIM];
    let Some((bi, arc, dist)) = host_vessel(anatomy, &tip.tip_mm) else {
        return out;
    };
    let Some(b) = anatomy.branches.get(bi) else {
        return out;
    };
    let len = b.length_mm();
    let (_, r) = b.at_arc(arc);
    let t = b.tangent_at_arc(arc);
    let a_ahead = (arc + LOCAL_AHEAD_MM).min(len);
    let t_ahead = b.tangent_at_arc(a_ahead);
    let (_, r_ahead) = b.at_arc(a_ahead);
    let t_a = b.tangent_at_arc((arc - 2.0).max(0.0));
    let t_b = b.tangent_at_arc((arc + 2.0).min(len));
    let curv = t_a.dot(&t_b).clamp(-1.0, 1.0).acos() / 4.0;
    let tv = in_frame(frame, &t);
    let tav = in_frame(frame, &t_ahead);
    let head = [
        r,
        tv[0],
        tv[1],
        tv[2],
        tav[0],
        tav[1],
        tav[2],
        curv,
        dist / r.max(1e-6),
        r_ahead,
        (len - arc).max(0.0),
    ];
    for (o, v) in out.iter_mut().zip(head) {
        *o = Some(v);
    }
    // The nearest bifurcation ahead in this vessel: children leaving at or after the tip (an
    // ostium up to one lumen radius behind still counts: the tip is at it), with the children
    // leaving within 3 mm of the first grouped into the same bifurcation.
    let children: Vec<(usize, f64)> = anatomy
        .children(bi)
        .into_iter()
        .filter(|&(_, a)| a >= arc - r)
        .collect();
    out[12] = Some(0.0);
    let Some(&(_, a_bif)) = children.first() else {
        return out;
    };
    let group: Vec<usize> = children
        .iter()
        .filter(|&&(_, a)| a <= a_bif + 3.0)
        .map(|&(c, _)| c)
        .collect();
    out[11] = Some((a_bif - arc).max(0.0));
    let mut slots: Vec<(Vector3<f64>, f64)> = Vec::with_capacity(BIFURCATION_SLOTS);
    if let Some(d) = ahead_dir(b, a_bif) {
        let (_, rc) = b.at_arc((a_bif + 0.5 * LOCAL_AHEAD_MM).min(len));
        slots.push((d, rc));
    }
    for cb in group.iter().filter_map(|&c| anatomy.branches.get(c)) {
        if let Some(d) = ahead_dir(cb, 0.0) {
            let (_, rc) = cb.at_arc((0.5 * LOCAL_AHEAD_MM).min(cb.length_mm()));
            slots.push((d, rc));
        }
    }
    out[12] = Some(slots.len() as f64);
    for (k, (d, rc)) in slots.iter().take(BIFURCATION_SLOTS).enumerate() {
        let v = in_frame(frame, d);
        let base = 13 + 4 * k;
        for (d, vd) in v.into_iter().chain([*rc]).enumerate() {
            put(&mut out, base + d, vd);
        }
    }
    out
}

impl Observation {
    /// Writes the flat policy observation of [`Observation::mode`] into `out` (length
    /// `mode.dim()`): `s_pose ‖ s_env ‖ g_goal` (route) or `s_pose ‖ s_local ‖ g_goal` (local).
    pub fn write_flat(&self, out: &mut [f32]) -> Result<(), SimError> {
        let dim = self.mode.dim();
        if out.len() != dim {
            return Err(SimError::InvalidConfig(format!(
                "observation buffer has {} floats, expected {dim} (mode {})",
                out.len(),
                self.mode
            )));
        }
        let env: &[f32] = match self.mode {
            ObsMode::Route => &self.s_env,
            ObsMode::Local => &self.s_local,
        };
        // `dim` is the three parts' total length.
        let parts = self.s_pose.iter().chain(env).chain(&self.g_goal);
        for (o, &v) in out.iter_mut().zip(parts) {
            *o = v;
        }
        Ok(())
    }

    /// The flat policy observation.
    pub fn to_flat(&self) -> Vec<f32> {
        let mut v = vec![0.0; self.mode.dim()];
        let _ = self.write_flat(&mut v);
        v
    }
}
