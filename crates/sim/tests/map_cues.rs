//! The classifier's vessel-map cues (s_map, `features::map_cues`): wall clearance, depth off the
//! target path and overshoot past the next take-off, from a tip pose and the anatomy alone.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::Vector3;
use vlpr_sim::anatomy::{Anatomy, AnatomyKind, generate};
use vlpr_sim::features::{self, CLASSIFIER_MAP, MAP_DIM, TipState};
use vlpr_sim::{Env, Scenario, SimConfig, TargetChoice};

const WIRE_R: f64 = 0.445;
const SEG: f64 = 3.0;

fn normal_to(t: &Vector3<f64>) -> Vector3<f64> {
    let a = if t.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    (a - t * t.dot(&a)).normalize()
}

/// A tip on branch `b`'s centreline at `arc`, `offset` mm off it, heading distally.
fn tip_on(a: &Anatomy, b: usize, arc: f64, offset: f64) -> (TipState, f64) {
    let br = &a.branches[b];
    let (p, r) = br.at_arc(arc);
    let (q, _) = br.at_arc(arc + 1.0);
    let t = (q - p).normalize();
    let n = normal_to(&t);
    (
        TipState {
            tip_mm: p + n * offset,
            tip_dir: t,
            bend_dir: n,
            inserted_mm: 100.0,
            last_action: [0.0, 0.0],
        },
        r,
    )
}

fn cues(tip: &TipState, a: &Anatomy, target: usize) -> [f32; MAP_DIM] {
    features::map_cues(tip, a, target, WIRE_R, SEG)
}

/// A target whose branch has a parent with another child (a sibling off the path), in a carotid tree.
fn carotid_with_sibling() -> (Anatomy, usize, usize, usize) {
    let a = generate(AnatomyKind::Carotid, None);
    for (t, tg) in a.targets.iter().enumerate() {
        let Some(att) = a.branches[tg.branch].attach.as_ref() else {
            continue;
        };
        let sib = a
            .children(att.parent)
            .into_iter()
            .map(|(c, _)| c)
            .find(|&c| c != tg.branch);
        if let Some(s) = sib {
            return (a.clone(), t, tg.branch, s);
        }
    }
    panic!("the reference carotid has no target with a sibling branch");
}

#[test]
fn the_layout_is_named_and_versioned_on_its_own() {
    assert_eq!(
        CLASSIFIER_MAP.names(),
        vec!["map_clearance", "map_off_path", "map_overshoot"]
    );
    assert_eq!(CLASSIFIER_MAP.dim(), MAP_DIM);
    assert!(CLASSIFIER_MAP.version().starts_with("classifier_map-"));
}

#[test]
fn a_tip_on_the_path_centreline_is_clear_of_the_wall_and_on_the_path() {
    let (a, t, b, _) = carotid_with_sibling();
    let len = a.branches[b].length_mm();
    let (tip, r) = tip_on(&a, b, 0.6 * len, 0.0);
    let c = cues(&tip, &a, t);
    // The three points lie along a nearly straight branch: the clearance is about r − wire radius.
    assert!((c[0] as f64 - (r - WIRE_R)).abs() < 0.35 * r, "{c:?} r {r}");
    assert_eq!(c[1], 0.0, "on the path: no off-path depth, {c:?}");
    // The target branch is the path's last: no next take-off.
    assert_eq!(c[2], -10.0, "{c:?}");
}

#[test]
fn a_tip_pressed_into_the_wall_has_negative_clearance() {
    let (a, t, b, _) = carotid_with_sibling();
    let len = a.branches[b].length_mm();
    let (_, r) = tip_on(&a, b, 0.6 * len, 0.0);
    let (tip, _) = tip_on(&a, b, 0.6 * len, r - WIRE_R + 0.2);
    let c = cues(&tip, &a, t);
    assert!(c[0] < 0.0 && c[0] > -0.5, "{c:?}");
    // A wider offset toward the centre gives more clearance.
    let (mid, _) = tip_on(&a, b, 0.6 * len, 0.5 * r);
    assert!(cues(&mid, &a, t)[0] > c[0]);
}

#[test]
fn a_tip_in_the_sibling_branch_is_off_the_path() {
    let (a, t, _, s) = carotid_with_sibling();
    let len = a.branches[s].length_mm();
    let (tip, r) = tip_on(&a, s, 0.6 * len, 0.0);
    let c = cues(&tip, &a, t);
    assert!(c[0] > 0.0, "inside the sibling's lumen: {c:?}");
    // Its clearance in the path's tubes is negative, by at least how far the sibling has diverged.
    assert!(c[1] as f64 > r, "off-path depth {c:?}, sibling radius {r}");
    // The same tip heading to the sibling's own target (if it has one) is on the path.
    if let Some(ts) = a.targets.iter().position(|x| x.branch == s) {
        assert_eq!(cues(&tip, &a, ts)[1], 0.0);
    }
}

#[test]
fn a_tip_past_the_take_off_in_the_parent_overshoots_by_its_arc() {
    let (a, t, b, _) = carotid_with_sibling();
    let att = a.branches[b].attach.clone().unwrap();
    let parent_len = a.branches[att.parent].length_mm();
    // Before the take-off: negative (floored at -10); past it: the arc past it.
    let (before, _) = tip_on(&a, att.parent, (att.arc_mm - 30.0).max(1.0), 0.0);
    let cb = cues(&before, &a, t);
    assert!(cb[2] < 0.0, "{cb:?}");
    if att.arc_mm + 12.0 < parent_len {
        let (past, _) = tip_on(&a, att.parent, att.arc_mm + 8.0, 0.0);
        let cp = cues(&past, &a, t);
        assert!((cp[2] - 8.0).abs() < 0.5, "overshoot {cp:?}");
    }
}

#[test]
fn the_env_gives_the_cues_of_its_own_tip_and_they_stay_finite() {
    let cfg = SimConfig::default();
    for (seed, kind) in AnatomyKind::ALL.into_iter().enumerate() {
        let mut env = Env::new(
            cfg.clone(),
            Scenario::fixed(generate(kind, None), TargetChoice::Random),
        )
        .unwrap();
        assert!(env.map_cues().is_err(), "before reset");
        env.reset(seed as u64).unwrap();
        for k in 0..40 {
            let a = [if k % 7 < 5 { 1.0 } else { -0.6 }, ((k as f64) * 0.7).sin()];
            env.step(a).unwrap();
            let m = env.map_cues().unwrap();
            assert!(m.iter().all(|x| x.is_finite()), "{m:?}");
            let w = env.world().unwrap();
            let tip = env.tip_state().unwrap();
            assert_eq!(m, cfg.map_cues(&tip, &w.anatomy, w.path.target).unwrap());
            if env.info().unwrap().end != vlpr_sim::EndReason::Running {
                break;
            }
        }
    }
}
