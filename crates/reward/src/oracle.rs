//! The oracle labeller: ground-truth phase labels from privileged simulator state, for training
//! data of the procedural classifier and for evaluation.

use vlpr_sim::StepInfo;

use crate::{OracleParams, Phase};

/// Labels each step from privileged [`StepInfo`] fields. First match wins:
///
/// 1. **retraction** if any of
///    - `wrong_branch` (the tip is past a bifurcation in a branch off the target path);
///    - stuck: `tip_contact` with `progress_delta_mm < stall_progress_mm` for
///      `stuck_contact_steps` (k) consecutive steps, this one included;
///    - buckling: `inserted_delta_mm > buckle_insert_mm` while
///      `progress_delta_mm < buckle_advance_fraction · inserted_delta_mm`;
/// 2. **final_align** if `remaining_mm < final_align_remaining_mm`;
/// 3. **bifurcation** if `next_bifurcation_mm ≤ bifurcation_ahead_mm` or
///    `since_bifurcation_mm ≤ bifurcation_after_mm`;
/// 4. **cruise** otherwise.
///
/// The labeller keeps the count of consecutive stuck steps, so feed it every step of an episode
/// in order and call [`OracleLabeller::reset`] between episodes (a `StepInfo` with `step == 0`,
/// as after an env reset, also resets it). `k = 0` is treated as 1. A non-finite field makes its
/// comparison false.
#[derive(Debug, Clone, PartialEq)]
pub struct OracleLabeller {
    params: OracleParams,
    stuck_steps: u32,
}

impl OracleLabeller {
    /// A labeller with these thresholds (usually `RewardConfig::oracle`).
    pub fn new(params: OracleParams) -> Self {
        Self {
            params,
            stuck_steps: 0,
        }
    }

    /// The thresholds.
    pub fn params(&self) -> &OracleParams {
        &self.params
    }

    /// Forgets the consecutive-contact count (call at every episode start).
    pub fn reset(&mut self) {
        self.stuck_steps = 0;
    }

    /// Consecutive steps so far with tip contact and stalled progress.
    pub fn stuck_steps(&self) -> u32 {
        self.stuck_steps
    }

    /// The phase of this step (updates the consecutive-contact count first).
    pub fn label(&mut self, info: &StepInfo) -> Phase {
        let p = &self.params;
        if info.step == 0 {
            self.stuck_steps = 0;
        }
        let stalled = info.progress_delta_mm < p.stall_progress_mm;
        self.stuck_steps = if info.tip_contact && stalled {
            self.stuck_steps.saturating_add(1)
        } else {
            0
        };

        let stuck = self.stuck_steps >= p.stuck_contact_steps.max(1);
        let buckling = info.inserted_delta_mm > p.buckle_insert_mm
            && info.progress_delta_mm < p.buckle_advance_fraction * info.inserted_delta_mm;
        if info.wrong_branch || stuck || buckling {
            return Phase::Retraction;
        }
        if info.remaining_mm < p.final_align_remaining_mm {
            return Phase::FinalAlign;
        }
        let ahead = info
            .next_bifurcation_mm
            .is_some_and(|d| d <= p.bifurcation_ahead_mm);
        let after = info
            .since_bifurcation_mm
            .is_some_and(|d| d <= p.bifurcation_after_mm);
        if ahead || after {
            return Phase::Bifurcation;
        }
        Phase::Cruise
    }
}

impl Default for OracleLabeller {
    fn default() -> Self {
        Self::new(OracleParams::default())
    }
}
