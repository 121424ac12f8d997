//! The two observation modes: `route` (the first layout) and `local` (the paper's state, which
//! must carry nothing of the route: same tip and vessel map, different targets, same s_local).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::Vector3;
use vlpr_sim::anatomy::{AnatomyKind, generate};
use vlpr_sim::batch::{Autoreset, BatchEnv};
use vlpr_sim::features::{
    self, LOCAL, LOCAL_ENV_DIM, LOCAL_OBS_DIM, OBS_DIM, ObsMode, POSE_DIM, ROUTE, TipState,
};
use vlpr_sim::{Env, Scenario, SimConfig, SimError, TargetChoice};

fn local_config() -> SimConfig {
    SimConfig {
        observation: ObsMode::Local,
        ..SimConfig::default()
    }
}

#[test]
fn modes_have_their_own_dims_names_and_versions() {
    assert_eq!(ObsMode::Route.dim(), OBS_DIM);
    assert_eq!(ObsMode::Local.dim(), LOCAL_OBS_DIM);
    assert_eq!(ObsMode::Route.names(), ROUTE.names());
    assert_eq!(ObsMode::Local.names(), LOCAL.names());
    assert_eq!(LOCAL.dim(), LOCAL_OBS_DIM);
    assert!(ObsMode::Local.layout_version().starts_with("local-"));
    assert_ne!(
        ObsMode::Route.layout_version(),
        ObsMode::Local.layout_version()
    );
    let mut names = LOCAL.names();
    names.sort_unstable();
    names.dedup();
    assert_eq!(names.len(), LOCAL_OBS_DIM, "local names are not unique");
    for n in LOCAL.names() {
        assert!(
            !n.starts_with("ahead") && n != "remaining" && !n.starts_with("radius"),
            "route entry {n} in the local layout"
        );
    }
    assert_eq!("local".parse::<ObsMode>().unwrap(), ObsMode::Local);
    assert_eq!(" Route ".parse::<ObsMode>().unwrap(), ObsMode::Route);
    assert!("paths".parse::<ObsMode>().is_err());
}

#[test]
fn toml_selects_the_mode_and_rejects_unknown_ones() {
    let c = SimConfig::from_toml_str("observation = \"local\"\n").unwrap();
    assert_eq!(c.observation, ObsMode::Local);
    assert_eq!(SimConfig::default().observation, ObsMode::Route);
    match SimConfig::from_toml_str("observation = \"paths\"\n") {
        Err(SimError::ConfigParse { message, .. }) => {
            assert!(message.contains("paths"), "{message}")
        }
        other => panic!("expected ConfigParse, got {other:?}"),
    }
}

#[test]
fn local_env_writes_the_local_layout_and_stays_finite() {
    for kind in AnatomyKind::ALL {
        let mut env = Env::new(
            local_config(),
            Scenario::fixed(generate(kind, None), TargetChoice::Random),
        )
        .unwrap();
        env.reset(3).unwrap();
        assert_eq!(env.obs_dim(), LOCAL_OBS_DIM);
        for t in 0..60 {
            let a = [1.0, if t % 7 == 0 { 0.5 } else { 0.0 }];
            let info = env.step(a).unwrap().clone();
            let o = env.observation().unwrap();
            let flat = o.to_flat();
            assert_eq!(flat.len(), LOCAL_OBS_DIM);
            assert!(flat.iter().all(|v| v.is_finite()), "{kind}: {flat:?}");
            assert_eq!(&flat[..POSE_DIM], &o.s_pose[..]);
            assert_eq!(&flat[POSE_DIM..POSE_DIM + LOCAL_ENV_DIM], &o.s_local[..]);
            // The vessel radius entry is the host vessel's, positive while the tip is in a lumen.
            assert!(flat[POSE_DIM] > 0.0, "{kind}: no vessel radius");
            if info.end != vlpr_sim::EndReason::Running {
                break;
            }
        }
        // A buffer of the other mode's length is an error, not a silent truncation.
        let mut wrong = vec![0f32; OBS_DIM];
        assert!(env.observation_into(&mut wrong).is_err());
    }
}

#[test]
fn local_observation_does_not_depend_on_the_target() {
    for kind in AnatomyKind::ALL {
        let a = generate(kind, None);
        assert!(a.targets.len() >= 2, "{kind} needs two targets");
        let p0 = a.target_path(0).unwrap();
        let p1 = a.target_path(a.targets.len() - 1).unwrap();
        // Tips along the first target's path, a little off its centreline.
        for s in [5.0, 20.0, 40.0, 70.0] {
            let (pt, r, tan) = p0.at_arc(s);
            let off = if tan.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            let n = (off - tan * tan.dot(&off)).normalize();
            let tip = TipState {
                tip_mm: pt + n * 0.3 * r,
                tip_dir: tan,
                bend_dir: n,
                inserted_mm: s + 10.0,
                last_action: [0.5, -0.2],
            };
            let (s0, e0) = p0.project(&tip.tip_mm, None);
            let (s1, e1) = p1.project(&tip.tip_mm, None);
            let o0 = features::features_at(&tip, &a, &p0, s0, e0, ObsMode::Local);
            let o1 = features::features_at(&tip, &a, &p1, s1, e1, ObsMode::Local);
            assert_eq!(o0.s_local, o1.s_local, "{kind} at {s} mm");
            assert_eq!(o0.s_pose, o1.s_pose);
            let (f0, f1) = (o0.to_flat(), o1.to_flat());
            assert_eq!(
                &f0[..POSE_DIM + LOCAL_ENV_DIM],
                &f1[..POSE_DIM + LOCAL_ENV_DIM]
            );
            // The route mode's s_env does depend on the target somewhere along the way; the local
            // one differs from the route one only by its layout.
            let r0 = features::features_at(&tip, &a, &p0, s0, e0, ObsMode::Route);
            assert_eq!(r0.s_pose, o0.s_pose);
            assert_eq!(r0.g_goal, o0.g_goal);
            assert_eq!(r0.s_geo, o0.s_geo);
        }
    }
}

#[test]
fn the_first_bifurcation_lists_the_vessel_and_its_side_branch() {
    // Coronary reference: the left main splits into LAD and LCx, so at insertion the nearest
    // bifurcation ahead has at least two branch slots, each a unit direction with a radius.
    let a = generate(AnatomyKind::Coronary, None);
    let p = a.target_path(0).unwrap();
    let (pt, _, tan) = p.at_arc(1.0);
    let tip = TipState {
        tip_mm: pt,
        tip_dir: tan,
        bend_dir: tan.cross(&Vector3::z()).normalize(),
        inserted_mm: 8.0,
        last_action: [0.0, 0.0],
    };
    let (s, e) = p.project(&tip.tip_mm, None);
    let o = features::features_at(&tip, &a, &p, s, e, ObsMode::Local);
    let count = o.s_local[12] * 4.0;
    assert!(count >= 2.0, "{:?}", o.s_local);
    for k in 0..(count as usize).min(3) {
        let d = &o.s_local[13 + 4 * k..16 + 4 * k];
        let norm = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        assert!((norm - 1.0).abs() < 1e-4, "slot {k}: {d:?}");
        assert!(o.s_local[16 + 4 * k] > 0.0);
    }
    assert!(o.s_local[11] < 5.0, "a bifurcation ahead");
}

#[test]
fn batch_env_uses_the_mode_of_its_config() {
    let sc = Scenario::fixed(generate(AnatomyKind::Renal, None), TargetChoice::Random);
    let mut b = BatchEnv::new(local_config(), sc, 3, Autoreset::SameStep).unwrap();
    b.reset(1).unwrap();
    assert_eq!(b.obs_dim(), LOCAL_OBS_DIM);
    let st = b.step(&[[1.0, 0.0]; 3]).unwrap();
    assert_eq!(st.obs.len(), 3 * LOCAL_OBS_DIM);
    let mut out = vec![0f32; 3 * LOCAL_OBS_DIM];
    b.observations(&mut out).unwrap();
    assert_eq!(out, st.obs);
}
