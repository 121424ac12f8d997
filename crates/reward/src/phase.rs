//! The four procedural states of the paper, in their fixed index order.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::RewardError;

/// A procedural navigation state g ∈ 𝒢.
///
/// The index order (0 cruise, 1 bifurcation, 2 retraction, 3 final_align) is the order of every
/// probability vector, array axis and file in the project.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Forward navigation in a straight-ish segment: advance efficiently.
    Cruise = 0,
    /// Approaching or just past a bifurcation on the target path: align and steer.
    Bifurcation = 1,
    /// High-risk configuration (wrong branch, stuck on the wall, buckling): withdraw.
    Retraction = 2,
    /// Close to the target: precise, stable positioning.
    FinalAlign = 3,
}

impl Phase {
    /// All phases in index order.
    pub const ALL: [Phase; 4] = [
        Phase::Cruise,
        Phase::Bifurcation,
        Phase::Retraction,
        Phase::FinalAlign,
    ];

    /// The number of phases.
    pub const COUNT: usize = 4;

    /// Index 0..=3 (cruise, bifurcation, retraction, final_align).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The phase with this index, or `None` for an index above 3.
    pub fn from_index(index: usize) -> Option<Phase> {
        Self::ALL.get(index).copied()
    }

    /// The snake_case name used in files and in Python.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Cruise => "cruise",
            Phase::Bifurcation => "bifurcation",
            Phase::Retraction => "retraction",
            Phase::FinalAlign => "final_align",
        }
    }

    /// The one-hot probability vector of this phase.
    pub fn one_hot(self) -> [f64; 4] {
        Self::ALL.map(|g| if g == self { 1.0 } else { 0.0 })
    }
}

impl fmt::Display for Phase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Phase {
    type Err = RewardError;

    /// Parses the snake_case name (`"final_align"`) or the index (`"3"`).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim();
        if let Some(p) = Phase::ALL.iter().find(|p| p.name() == t) {
            return Ok(*p);
        }
        t.parse::<usize>()
            .ok()
            .and_then(Phase::from_index)
            .ok_or_else(|| RewardError::UnknownPhase(s.to_owned()))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn index_order_and_names_round_trip() {
        for (i, p) in Phase::ALL.iter().enumerate() {
            assert_eq!(p.index(), i);
            assert_eq!(Phase::from_index(i), Some(*p));
            assert_eq!(p.to_string().parse::<Phase>().ok(), Some(*p));
            assert_eq!(i.to_string().parse::<Phase>().ok(), Some(*p));
        }
        assert_eq!(Phase::from_index(4), None);
        assert!(matches!(
            "cruising".parse::<Phase>(),
            Err(RewardError::UnknownPhase(_))
        ));
        assert_eq!(Phase::FinalAlign.to_string(), "final_align");
    }
}
