//! What each environment step reports. The reward crate, the oracle labeller and the Python bridge
//! read these; they are plain data with units in the names.

use serde::{Deserialize, Serialize};

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum EndReason {
    /// Still running.
    #[default]
    Running,
    /// Tip within the success radius of the target, inside the target branch.
    Success,
    /// Step limit reached (a truncation, not a terminal state).
    StepLimit,
    /// Contact force over the unsafe threshold.
    UnsafeForce,
    /// A wire node penetrated the wall beyond the tolerance (should never happen; reported, not hidden).
    UnsafePenetration,
    /// The simulation diverged (or the step failed); the episode is cut short like a truncation.
    /// Set by the episode runner (`vlpr_reward::EpisodeEnv`), never by `Env::step`, which returns
    /// `SimError::Diverged` instead.
    Diverged,
}

impl EndReason {
    /// True for terminal states (success or unsafe), false for running and truncation (step limit,
    /// divergence).
    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            Self::Success | Self::UnsafeForce | Self::UnsafePenetration
        )
    }
}

/// Everything one step produces (the state after the action, `t + 1`, and the deltas from `t`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct StepInfo {
    /// Step index after this step (1 after the first step; 0 right after reset).
    pub step: u32,
    /// Tip position, mm, world frame.
    pub tip_mm: [f64; 3],
    /// Unit tip direction (last segment), world frame.
    pub tip_dir: [f64; 3],
    /// Unit direction the pre-shaped tip bends toward (perpendicular to `tip_dir`), world frame.
    pub bend_dir: [f64; 3],
    /// Arc-length progress of the tip projected on the target path, mm (s_{t+1}).
    pub progress_mm: f64,
    /// s_{t+1} - s_t, mm.
    pub progress_delta_mm: f64,
    /// Distance from the tip to the target-path centreline, mm (e_{t+1}).
    pub deviation_mm: f64,
    /// Curvature of the tip trajectory over the last three tip positions, 1/mm (kappa_{t+1}).
    pub curvature_per_mm: f64,
    /// Whether any wire node touches the wall this step (c_{t+1}).
    pub contact: bool,
    /// Whether the tip segment (the distal 3 nodes) touches the wall this step.
    pub tip_contact: bool,
    /// Number of steps with wall contact so far, including this one (tau_{t+1} = tau_t + c_{t+1}).
    pub contact_steps: u32,
    /// Largest wall contact force on any node this step, N.
    pub max_contact_force_n: f64,
    /// Sum of wall contact forces this step, N.
    pub total_contact_force_n: f64,
    /// Inserted wire length, mm.
    pub inserted_mm: f64,
    /// Change of inserted length this step, mm.
    pub inserted_delta_mm: f64,
    /// Rotation applied at the proximal end this step, rad.
    pub rotate_delta_rad: f64,
    /// Whether the tip is in a branch that lies on the target path (privileged).
    pub on_target_path: bool,
    /// Whether the tip has entered a wrong branch past a bifurcation (privileged).
    pub wrong_branch: bool,
    /// Branch index that hosts the tip (privileged).
    pub tip_branch: usize,
    /// Path arc length from the tip's projection to the next bifurcation ahead, mm (`None` if none is left).
    pub next_bifurcation_mm: Option<f64>,
    /// Path arc length from the last bifurcation behind the tip to the tip's projection, mm.
    pub since_bifurcation_mm: Option<f64>,
    /// Remaining path length to the target, mm.
    pub remaining_mm: f64,
    /// Distance from the tip to the target point, mm.
    pub target_distance_mm: f64,
    /// Why the episode ended (or `Running`).
    pub end: EndReason,
}
