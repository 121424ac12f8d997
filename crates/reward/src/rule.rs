//! The rule-based phase classifier: the paper's rule-based baseline (Table II), on features that
//! perception and the registered vessel map give in deployment.

use crate::{Phase, RuleParams};

/// Observable features of one step, computed by the deployed feature function from the estimated
/// tip (image tracking) and the registered vessel map of the planned path. No privileged branch
/// knowledge, no contact sensing.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RuleInput {
    /// Map arc length from the tip's projection to the next bifurcation on the planned path, mm.
    pub next_bifurcation_mm: Option<f64>,
    /// Map arc length from the last bifurcation on the planned path behind the tip, mm.
    pub since_bifurcation_mm: Option<f64>,
    /// Remaining planned-path length to the target, mm.
    pub remaining_mm: f64,
    /// Distance from the estimated tip to the planned centreline, mm.
    pub deviation_mm: f64,
    /// Observed tip displacement along the planned path this step, from tracking, mm.
    pub tip_advance_mm: f64,
    /// The robot's commanded translation this step, mm (positive = insert).
    pub commanded_insert_mm: f64,
    /// Local lumen radius of the vessel map at the tip's projection, mm.
    pub lumen_radius_mm: f64,
}

/// A simple, documented threshold heuristic. First match wins:
///
/// 1. **retraction** if
///    - the tip lies outside the mapped lumen of the planned path:
///      `deviation_mm > deviation_lumen_factor · lumen_radius_mm` (with `lumen_radius_mm > 0`);
///      in deployment this is what a wrong branch or a tip pushed into the wall looks like; or
///    - the tip does not follow the insertion: `commanded_insert_mm > follow_min_insert_mm` and
///      `tip_advance_mm < follow_fraction · commanded_insert_mm` (stuck or buckling);
/// 2. **final_align** if `remaining_mm < final_align_remaining_mm`;
/// 3. **bifurcation** if `next_bifurcation_mm ≤ bifurcation_ahead_mm` or
///    `since_bifurcation_mm ≤ bifurcation_after_mm`;
/// 4. **cruise** otherwise.
///
/// Stateless: one step's features give one label. A non-finite feature makes its comparison false.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RuleClassifier {
    params: RuleParams,
}

impl RuleClassifier {
    /// A classifier with these thresholds (usually `RewardConfig::rule`).
    pub fn new(params: RuleParams) -> Self {
        Self { params }
    }

    /// The thresholds.
    pub fn params(&self) -> &RuleParams {
        &self.params
    }

    /// The phase for these features.
    pub fn classify(&self, x: &RuleInput) -> Phase {
        let p = &self.params;
        let outside_lumen = x.lumen_radius_mm > 0.0
            && x.deviation_mm > p.deviation_lumen_factor * x.lumen_radius_mm;
        let not_following = x.commanded_insert_mm > p.follow_min_insert_mm
            && x.tip_advance_mm < p.follow_fraction * x.commanded_insert_mm;
        if outside_lumen || not_following {
            return Phase::Retraction;
        }
        if x.remaining_mm < p.final_align_remaining_mm {
            return Phase::FinalAlign;
        }
        let ahead = x
            .next_bifurcation_mm
            .is_some_and(|d| d <= p.bifurcation_ahead_mm);
        let after = x
            .since_bifurcation_mm
            .is_some_and(|d| d <= p.bifurcation_after_mm);
        if ahead || after {
            return Phase::Bifurcation;
        }
        Phase::Cruise
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn cruising() -> RuleInput {
        RuleInput {
            next_bifurcation_mm: Some(40.0),
            since_bifurcation_mm: Some(30.0),
            remaining_mm: 100.0,
            deviation_mm: 0.5,
            tip_advance_mm: 2.0,
            commanded_insert_mm: 2.0,
            lumen_radius_mm: 2.0,
        }
    }

    #[test]
    fn each_rule_and_order() {
        let c = RuleClassifier::default();
        assert_eq!(c.classify(&cruising()), Phase::Cruise);
        assert_eq!(
            c.classify(&RuleInput {
                next_bifurcation_mm: Some(8.0),
                ..cruising()
            }),
            Phase::Bifurcation
        );
        assert_eq!(
            c.classify(&RuleInput {
                since_bifurcation_mm: Some(4.0),
                ..cruising()
            }),
            Phase::Bifurcation
        );
        assert_eq!(
            c.classify(&RuleInput {
                since_bifurcation_mm: Some(6.0),
                ..cruising()
            }),
            Phase::Cruise
        );
        assert_eq!(
            c.classify(&RuleInput {
                next_bifurcation_mm: None,
                since_bifurcation_mm: None,
                ..cruising()
            }),
            Phase::Cruise
        );
        // final_align beats bifurcation
        assert_eq!(
            c.classify(&RuleInput {
                remaining_mm: 10.0,
                next_bifurcation_mm: Some(1.0),
                ..cruising()
            }),
            Phase::FinalAlign
        );
        // outside the lumen beats final_align
        assert_eq!(
            c.classify(&RuleInput {
                remaining_mm: 10.0,
                deviation_mm: 2.5,
                ..cruising()
            }),
            Phase::Retraction
        );
        // not following the insertion
        assert_eq!(
            c.classify(&RuleInput {
                tip_advance_mm: 0.3,
                ..cruising()
            }),
            Phase::Retraction
        );
        // small commands are not checked; retracting commands are not checked
        assert_eq!(
            c.classify(&RuleInput {
                commanded_insert_mm: 0.4,
                tip_advance_mm: 0.0,
                ..cruising()
            }),
            Phase::Cruise
        );
        assert_eq!(
            c.classify(&RuleInput {
                commanded_insert_mm: -2.0,
                tip_advance_mm: -2.0,
                ..cruising()
            }),
            Phase::Cruise
        );
        // unknown lumen radius disables the lumen check
        assert_eq!(
            c.classify(&RuleInput {
                lumen_radius_mm: 0.0,
                deviation_mm: 5.0,
                ..cruising()
            }),
            Phase::Cruise
        );
    }
}
