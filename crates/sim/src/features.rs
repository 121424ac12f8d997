//! The feature function: one function of (tip pose, vessel map, target path) used by the simulator
//! and, later, by the deployed daemon on the perceived tip, so that the policy sees the same state
//! layout in training and deployment.
//!
//! Layout ([`ROUTE`] in [`crate::layout`]: every entry named, scaled through its table entry, version
//! derived from the table): the policy observation is `s_pose (12) ‖ s_env (38) ‖ g_goal (4)` =
//! [`OBS_DIM`] floats; the classifier's vector input ([`CLASSIFIER`]) is `s_pose ‖ g_goal ‖ s_geo`. Vectors are in the tip frame
//! (x along the tip direction, y along the bend direction, z = x × y) unless named `world`.

use crate::SimError;
use crate::anatomy::{Anatomy, TargetPath};
use crate::layout;
pub use crate::layout::{CLASSIFIER, Layout, ROUTE};
use nalgebra::Vector3;

/// Length of s_pose.
pub const POSE_DIM: usize = 12;
/// Length of s_env.
pub const ENV_DIM: usize = 38;
/// Length of g_goal.
pub const GOAL_DIM: usize = 4;
/// Length of s_geo (classifier cues).
pub const GEO_DIM: usize = 8;
/// Length of the policy observation.
pub const OBS_DIM: usize = POSE_DIM + ENV_DIM + GOAL_DIM;
/// Length of the classifier's vector input `s_pose ‖ g_goal ‖ s_geo`.
pub const CLASSIFIER_VEC_DIM: usize = POSE_DIM + GOAL_DIM + GEO_DIM;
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
fn in_frame(f: &[Vector3<f64>; 3], v: &Vector3<f64>) -> [f64; 3] {
    [f[0].dot(v), f[1].dot(v), f[2].dot(v)]
}

/// The features of a tip whose projection on the path is known: arc `progress_mm`, distance
/// `deviation_mm` from the centreline (`TargetPath::project`). The env passes its
/// [`crate::StepInfo`]'s projection, so that the observation and the step info (and the oracle labels
/// computed from it) never disagree about where on the path the tip is; projecting again, even near
/// the same arc, can pick another local minimum on a tortuous path.
pub fn features_at(
    tip: &TipState,
    anatomy: &Anatomy,
    path: &TargetPath,
    progress_mm: f64,
    deviation_mm: f64,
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
        for d in 0..3 {
            env_raw[3 * k + d] = Some(v[d]);
        }
        env_raw[24 + k] = Some(r);
    }
    let next = path.next_bifurcation(s);
    let next_mm = next.map(|b| b.arc_mm - s);
    env_raw[32] = next_mm;
    if let Some(b) = next {
        let v = in_frame(&frame, &b.path_dir);
        for d in 0..3 {
            env_raw[33 + d] = Some(v[d]);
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
    }
}

impl Observation {
    /// Writes `s_pose ‖ s_env ‖ g_goal` into `out` (length [`OBS_DIM`]).
    pub fn write_flat(&self, out: &mut [f32]) -> Result<(), SimError> {
        if out.len() != OBS_DIM {
            return Err(SimError::InvalidConfig(format!(
                "observation buffer has {} floats, expected {OBS_DIM}",
                out.len()
            )));
        }
        out[..POSE_DIM].copy_from_slice(&self.s_pose);
        out[POSE_DIM..POSE_DIM + ENV_DIM].copy_from_slice(&self.s_env);
        out[POSE_DIM + ENV_DIM..].copy_from_slice(&self.g_goal);
        Ok(())
    }

    /// The flat policy observation.
    pub fn to_flat(&self) -> Vec<f32> {
        let mut v = vec![0.0; OBS_DIM];
        let _ = self.write_flat(&mut v);
        v
    }
}
