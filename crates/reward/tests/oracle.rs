//! Oracle labeller: each rule, the first-match order and the consecutive-contact state.
#![allow(clippy::unwrap_used)]

use vlpr_reward::*;
use vlpr_sim::StepInfo;

/// A plain cruising step: mid-vessel, advancing 2 mm, no bifurcation near, far from the target.
fn cruising(step: u32) -> StepInfo {
    StepInfo {
        step,
        progress_delta_mm: 2.0,
        inserted_delta_mm: 2.0,
        next_bifurcation_mm: Some(40.0),
        since_bifurcation_mm: Some(30.0),
        remaining_mm: 100.0,
        on_target_path: true,
        ..StepInfo::default()
    }
}

fn stuck(step: u32) -> StepInfo {
    StepInfo {
        tip_contact: true,
        contact: true,
        progress_delta_mm: 0.05,
        inserted_delta_mm: 0.1,
        ..cruising(step)
    }
}

#[test]
fn cruise_by_default() {
    let mut o = OracleLabeller::default();
    assert_eq!(o.label(&cruising(1)), Phase::Cruise);
    let none = StepInfo {
        next_bifurcation_mm: None,
        since_bifurcation_mm: None,
        ..cruising(2)
    };
    assert_eq!(o.label(&none), Phase::Cruise);
}

#[test]
fn bifurcation_window_before_and_after() {
    let mut o = OracleLabeller::default();
    assert_eq!(
        o.label(&StepInfo {
            next_bifurcation_mm: Some(10.0),
            ..cruising(1)
        }),
        Phase::Bifurcation
    );
    assert_eq!(
        o.label(&StepInfo {
            next_bifurcation_mm: Some(10.5),
            ..cruising(2)
        }),
        Phase::Cruise
    );
    assert_eq!(
        o.label(&StepInfo {
            since_bifurcation_mm: Some(4.9),
            ..cruising(3)
        }),
        Phase::Bifurcation
    );
    assert_eq!(
        o.label(&StepInfo {
            since_bifurcation_mm: Some(5.1),
            ..cruising(4)
        }),
        Phase::Cruise
    );
}

#[test]
fn final_align_near_the_target_beats_bifurcation() {
    let mut o = OracleLabeller::default();
    assert_eq!(
        o.label(&StepInfo {
            remaining_mm: 14.0,
            ..cruising(1)
        }),
        Phase::FinalAlign
    );
    assert_eq!(
        o.label(&StepInfo {
            remaining_mm: 15.0,
            ..cruising(2)
        }),
        Phase::Cruise
    );
    let both = StepInfo {
        remaining_mm: 8.0,
        next_bifurcation_mm: Some(2.0),
        ..cruising(3)
    };
    assert_eq!(o.label(&both), Phase::FinalAlign);
}

#[test]
fn wrong_branch_is_retraction_and_beats_everything() {
    let mut o = OracleLabeller::default();
    let wrong = StepInfo {
        wrong_branch: true,
        on_target_path: false,
        remaining_mm: 5.0,
        since_bifurcation_mm: Some(1.0),
        ..cruising(1)
    };
    assert_eq!(o.label(&wrong), Phase::Retraction);
}

#[test]
fn stuck_needs_k_consecutive_stalled_tip_contacts() {
    let mut o = OracleLabeller::default(); // k = 3
    assert_eq!(o.label(&stuck(1)), Phase::Cruise);
    assert_eq!(o.label(&stuck(2)), Phase::Cruise);
    assert_eq!(o.label(&stuck(3)), Phase::Retraction);
    assert_eq!(o.stuck_steps(), 3);
    assert_eq!(o.label(&stuck(4)), Phase::Retraction);
    // progress resumes: the count resets
    assert_eq!(
        o.label(&StepInfo {
            tip_contact: true,
            ..cruising(5)
        }),
        Phase::Cruise
    );
    assert_eq!(o.stuck_steps(), 0);
    // an interruption restarts the count
    o.label(&stuck(6));
    o.label(&stuck(7));
    assert_eq!(o.label(&cruising(8)), Phase::Cruise);
    assert_eq!(o.label(&stuck(9)), Phase::Cruise);
    // contact elsewhere on the wire (not the tip) does not count
    let body = StepInfo {
        tip_contact: false,
        ..stuck(10)
    };
    let mut fresh = OracleLabeller::default();
    for i in 0..5 {
        assert_eq!(
            fresh.label(&StepInfo {
                step: 11 + i,
                ..body.clone()
            }),
            Phase::Cruise
        );
    }
    // stuck beats final_align
    let mut near = OracleLabeller::default();
    let s = |i| StepInfo {
        remaining_mm: 5.0,
        ..stuck(i)
    };
    assert_eq!(near.label(&s(1)), Phase::FinalAlign);
    assert_eq!(near.label(&s(2)), Phase::FinalAlign);
    assert_eq!(near.label(&s(3)), Phase::Retraction);
}

#[test]
fn reset_clears_the_count() {
    let mut o = OracleLabeller::default();
    o.label(&stuck(1));
    o.label(&stuck(2));
    o.reset();
    assert_eq!(o.label(&stuck(3)), Phase::Cruise);
    // a step-0 info (right after an env reset) also resets
    o.label(&stuck(4));
    assert_eq!(o.stuck_steps(), 2);
    assert_eq!(o.label(&stuck(0)), Phase::Cruise);
    assert_eq!(o.stuck_steps(), 1);
}

#[test]
fn buckling_is_retraction() {
    let mut o = OracleLabeller::default();
    // inserted 2 mm, tip advanced 0.4 mm < 0.25·2 = 0.5
    let buckle = StepInfo {
        inserted_delta_mm: 2.0,
        progress_delta_mm: 0.4,
        ..cruising(1)
    };
    assert_eq!(o.label(&buckle), Phase::Retraction);
    // advanced 0.6 mm >= 0.5: not buckling
    assert_eq!(
        o.label(&StepInfo {
            progress_delta_mm: 0.6,
            ..buckle.clone()
        }),
        Phase::Cruise
    );
    // small insertions are not checked (0.4 <= 0.5 mm)
    assert_eq!(
        o.label(&StepInfo {
            inserted_delta_mm: 0.4,
            progress_delta_mm: 0.0,
            ..cruising(2)
        }),
        Phase::Cruise
    );
    // withdrawing is not buckling
    assert_eq!(
        o.label(&StepInfo {
            inserted_delta_mm: -2.0,
            progress_delta_mm: -2.0,
            ..cruising(3)
        }),
        Phase::Cruise
    );
    // buckling beats final_align and bifurcation
    let near = StepInfo {
        remaining_mm: 3.0,
        next_bifurcation_mm: Some(1.0),
        ..buckle
    };
    assert_eq!(o.label(&near), Phase::Retraction);
}

#[test]
fn thresholds_come_from_the_config() {
    let cfg = RewardConfig::from_toml_str(
        "[oracle]\nstuck_contact_steps = 1\nfinal_align_remaining_mm = 50.0\n",
    )
    .unwrap();
    let mut o = OracleLabeller::new(cfg.oracle);
    assert_eq!(o.label(&stuck(1)), Phase::Retraction);
    assert_eq!(
        o.label(&StepInfo {
            remaining_mm: 40.0,
            ..cruising(2)
        }),
        Phase::FinalAlign
    );
}
