//! The lift's pose: depth across the lumen, tip direction and bend from the roll filter.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::Vector3;
use vlpr_perception::{
    CameraModel, Detection, GrayFrame, PerceptionConfig, Pipeline, Registration,
    RegistrationConfig, RobotState, TipPx,
};
use vlpr_sim::anatomy::{Anatomy, AnatomyKind, Attach, Branch, Target, generate};
use vlpr_sim::expert::Expert;
use vlpr_sim::render::{Frame, RenderConfig, Renderer};
use vlpr_sim::rng::SplitMix64;
use vlpr_sim::{EndReason, Env, Scenario, SimConfig, TargetChoice};

fn median(mut v: Vec<f64>) -> f64 {
    assert!(!v.is_empty());
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.dot(b).clamp(-1.0, 1.0).acos().to_degrees()
}

/// A 512² camera looking along -z (image x = world x, image y = -world y), 0.25 mm per px, its
/// corner at world (`x0`, 60, 0).
fn ap_camera(x0: f64) -> CameraModel {
    CameraModel::new(
        Vector3::new(x0, 60.0, 0.0),
        Vector3::x(),
        -Vector3::y(),
        0.25,
        512,
        512,
    )
    .unwrap()
}

/// A straight 10 mm-radius tube along world x, seen along -z.
fn tube() -> (Anatomy, CameraModel) {
    let pts: Vec<_> = (0..=100)
        .map(|i| Vector3::new(i as f64, 0.0, 0.0))
        .collect();
    let n = pts.len();
    let anatomy = Anatomy {
        name: "tube".into(),
        branches: vec![Branch::new("root", pts, vec![10.0; n], None)],
        insertion_mm: Vector3::zeros(),
        insertion_dir: Vector3::x(),
        targets: vec![Target {
            name: "end".into(),
            branch: 0,
            arc_mm: 95.0,
        }],
        wire: "0.035".into(),
    };
    (anatomy, ap_camera(-10.0))
}

/// The detection of a tip at `truth` pointing along `dir` (a 512² frame, confidence 0.9).
fn detection_of(cam: &CameraModel, truth: &Vector3<f64>, dir: &Vector3<f64>) -> Detection {
    let dir_px = cam.world_to_pixel(&(truth + dir));
    let tip_px = cam.world_to_pixel(truth);
    let d = [dir_px[0] - tip_px[0], dir_px[1] - tip_px[1]];
    let dn = (d[0] * d[0] + d[1] * d[1]).sqrt();
    Detection {
        width: 512,
        height: 512,
        tip: Some(TipPx {
            tip_px,
            dir_px: [d[0] / dn, d[1] / dn],
            bend_px: None,
            turn_rad: 0.0,
        }),
        confidence: 0.9,
        ..Detection::default()
    }
}

/// A tip on the wall of the tube that the robot turns round its axis: the image shows only the
/// in-plane offset (`cos` of the roll), the same for a tip in front of and behind the axis; the
/// known rotation tells them apart, and the depth, the tip's elevation and the bend follow.
#[test]
fn the_robots_rotation_resolves_the_depth_of_a_tip_on_the_wall() {
    let (anatomy, cam) = tube();
    let cfg = RegistrationConfig::default();
    let rho = 10.0 * cfg.wall_offset_fraction;
    let step_deg = 12.0;
    for sense in [1.0, -1.0] {
        let mut reg = Registration::new(&anatomy, cam.clone(), 0, cfg.clone()).unwrap();
        let mut last = None;
        for k in 0..12 {
            // Roll about +x (the distal axis), right-handed, by the robot's rotation; it starts
            // on the in-plane side of the wall (+y), where front and back look the same.
            let a = (sense * step_deg * k as f64).to_radians();
            let offset = Vector3::new(0.0, a.cos(), a.sin()) * rho;
            let truth = Vector3::new(30.0 + k as f64, 0.0, 0.0) + offset;
            let bend = offset.normalize();
            let beta = cfg.tip_angle_deg.to_radians();
            let dir = Vector3::x() * beta.cos() + bend * beta.sin();
            let det = detection_of(&cam, &truth, &dir);
            let robot = RobotState {
                inserted_mm: 30.0 + k as f64,
                rotation_deg: sense * step_deg * k as f64,
                last_action: [0.3, sense * 0.4],
            };
            let l = reg.lift(&det, &robot).unwrap();
            last = Some((l, truth, dir, bend));
        }
        let (l, truth, dir, bend) = last.unwrap();
        // 132° round: the tip is well out of the image plane (|z| = 0.67 rho) on the side the
        // rotation took it.
        assert!(
            (l.tip.tip_mm - truth).norm() < 1.5,
            "sense {sense}: {:?} vs {truth:?}",
            l.tip.tip_mm
        );
        assert!(l.tip.tip_mm.z * truth.z > 0.0);
        assert!(
            angle_deg(&l.tip.tip_dir, &dir) < 10.0,
            "{:?}",
            l.tip.tip_dir
        );
        let bend_perp = (bend - l.tip.tip_dir * l.tip.tip_dir.dot(&bend)).normalize();
        assert!(angle_deg(&l.tip.bend_dir, &bend_perp) < 15.0);
    }
}

/// Rendered renal episodes (one scripted, one of random actions), with the default look: the
/// lift's depth, tip direction and bend follow the simulated tip. The lift used to put the tip on
/// the centreline's depth with the centreline's elevation (on the same episodes: 3D median
/// 5.6 mm, direction 33°, bend 141°).
#[test]
fn rendered_renal_episodes_give_depth_direction_and_bend() {
    let anatomy = generate(AnatomyKind::Renal, None);
    let rcfg = RenderConfig::default();
    let renderer = Renderer::new(&anatomy, &rcfg).unwrap();
    let cam = CameraModel::from_renderer(&renderer).unwrap();
    let sim = SimConfig::default();
    let max_rot = sim.episode.max_rotate_deg;
    let mut env = Env::new(sim, Scenario::fixed(anatomy.clone(), TargetChoice::Random)).unwrap();
    let n = renderer.image_size_px();
    let mut frame = Frame::new();
    let mut rng = SplitMix64::new(77);
    let (mut e3, mut edir, mut ebend) = (vec![], vec![], vec![]);
    let mut frame_seed = 0;
    for (ep, scripted) in [(1001u64, true), (1002, false)] {
        env.reset(ep).unwrap();
        let target = env.world().unwrap().target();
        let mut reg = Registration::new(&anatomy, cam.clone(), target, Default::default()).unwrap();
        let mut pipe = Pipeline::new(PerceptionConfig {
            line_offset_px: (rcfg.blur_radius_px + 2).max(3),
            ..PerceptionConfig::default()
        })
        .unwrap();
        pipe.set_prior(reg.vessel_prior()).unwrap();
        let mut expert = Expert::new(Default::default());
        let (mut rot, mut last) = (0.0, [0.0, 0.0]);
        for _ in 0..140 {
            let truth = env.tip_state().unwrap();
            let w = env.wire().unwrap();
            renderer
                .frame(w.nodes_mm(), w.radius_mm(), frame_seed, &mut frame)
                .unwrap();
            frame_seed += 1;
            let robot = RobotState {
                inserted_mm: w.inserted_mm(),
                rotation_deg: rot,
                last_action: last,
            };
            let det = pipe
                .process(&GrayFrame::new(n, n, &frame.pixels).unwrap())
                .unwrap();
            let l = reg.lift(det, &robot).unwrap();
            if det.confidence >= 0.5 {
                e3.push((l.tip.tip_mm - truth.tip_mm).norm());
                edir.push(angle_deg(&l.tip.tip_dir, &truth.tip_dir));
                ebend.push(angle_deg(&l.tip.bend_dir, &truth.bend_dir));
            }
            if env.info().unwrap().end != EndReason::Running {
                break;
            }
            let a = if scripted {
                expert.act(&env)
            } else {
                [rng.range(-0.5, 1.0), rng.range(-1.0, 1.0)]
            };
            env.step(a).unwrap();
            last = [a[0].clamp(-1.0, 1.0), a[1].clamp(-1.0, 1.0)];
            rot += last[1] * max_rot;
        }
    }
    assert!(e3.len() > 60, "{} confident frames", e3.len());
    let (m3, md, mb) = (median(e3), median(edir), median(ebend));
    eprintln!("renal: 3D {m3:.2} mm, direction {md:.1} deg, bend {mb:.1} deg");
    assert!(m3 < 3.0, "3D median {m3:.2} mm");
    assert!(md < 22.0, "direction median {md:.1} deg");
    assert!(mb < 60.0, "bend median {mb:.1} deg");
}

/// `observation_for` of the lifted tip is the observation of the lift; another tip state gives
/// another observation; a bad tip state is a typed error naming the field.
#[test]
fn observation_for_a_tip_state_matches_the_lift_and_names_bad_fields() {
    use vlpr_perception::PerceptionError;
    use vlpr_sim::features::ObsMode;
    let (anatomy, cam) = tube();
    let mut reg =
        Registration::new(&anatomy, cam.clone(), 0, RegistrationConfig::default()).unwrap();
    let truth = Vector3::new(40.0, 3.0, 0.0);
    let det = detection_of(&cam, &truth, &Vector3::x());
    let robot = RobotState {
        inserted_mm: 40.0,
        rotation_deg: 0.0,
        last_action: [0.5, 0.0],
    };
    let l = reg.lift(&det, &robot).unwrap();
    for mode in [ObsMode::Route, ObsMode::Local] {
        let a = reg.observation(&l, mode).to_flat();
        let b = reg
            .observation_for(&l.tip, Some(l.progress_mm), mode)
            .unwrap()
            .to_flat();
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-6, "{mode:?}: {a:?} vs {b:?}");
        }
        // The same tip turned the other way round its axis sees the world mirrored.
        let mut other = l.tip;
        other.bend_dir = -other.bend_dir;
        let c = reg.observation_for(&other, None, mode).unwrap().to_flat();
        assert!(a.iter().zip(&c).any(|(x, y)| (x - y).abs() > 1e-3));
    }
    let field_of = |e: PerceptionError| match e {
        PerceptionError::InvalidTipState { field, .. } => field,
        other => panic!("unexpected error {other:?}"),
    };
    let mut bad = l.tip;
    bad.tip_mm.y = f64::NAN;
    let e = reg.observation_for(&bad, None, ObsMode::Local).unwrap_err();
    assert!(e.to_string().contains("tip_mm"), "{e}");
    assert_eq!(field_of(e), "tip_mm");
    let mut bad = l.tip;
    bad.tip_dir = Vector3::zeros();
    assert_eq!(
        field_of(reg.observation_for(&bad, None, ObsMode::Local).unwrap_err()),
        "tip_dir"
    );
    let mut bad = l.tip;
    bad.bend_dir = bad.tip_dir * 2.0;
    assert_eq!(
        field_of(reg.observation_for(&bad, None, ObsMode::Local).unwrap_err()),
        "bend_dir"
    );
    let mut bad = l.tip;
    bad.inserted_mm = f64::INFINITY;
    assert_eq!(
        field_of(reg.observation_for(&bad, None, ObsMode::Local).unwrap_err()),
        "inserted_mm"
    );
    assert_eq!(
        field_of(
            reg.observation_for(&l.tip, Some(f64::NAN), ObsMode::Local)
                .unwrap_err()
        ),
        "progress_hint_mm"
    );
}

/// The registration config loads from TOML closed to unknown keys, and a negative bend-side cost
/// is refused by name.
#[test]
fn registration_config_from_toml_is_closed_and_checked() {
    use vlpr_perception::PerceptionError;
    let cfg: RegistrationConfig = toml::from_str("roll_offset_sigma = 0.5").unwrap();
    assert_eq!(cfg.roll_offset_sigma, 0.5);
    assert_eq!(
        cfg.roll_bend_side_cost,
        RegistrationConfig::default().roll_bend_side_cost
    );
    let e = toml::from_str::<RegistrationConfig>("roll_offset_sigmaa = 0.5").unwrap_err();
    assert!(e.to_string().contains("roll_offset_sigmaa"), "{e}");
    let (anatomy, cam) = tube();
    let cfg = RegistrationConfig {
        roll_bend_side_cost: -1.0,
        ..RegistrationConfig::default()
    };
    match Registration::new(&anatomy, cam, 0, cfg) {
        Err(PerceptionError::InvalidConfig { field, .. }) => {
            assert_eq!(field, "roll_bend_side_cost")
        }
        other => panic!("expected InvalidConfig, got {:?}", other.map(|_| ())),
    }
}

/// `RegistrationConfig::from_file` (what `vlpr-daemon --registration` reads): a subset of keys
/// loads over the defaults; a misspelt key, a bad value and a missing file are each a typed
/// `ConfigFile` or `InvalidConfig` error that names the file and the key or field.
#[test]
fn registration_config_from_file_names_the_file_and_the_key() {
    use vlpr_perception::PerceptionError;
    let dir = std::env::temp_dir().join(format!("vlpr-regcfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("good.toml");
    std::fs::write(&good, "tip_angle_deg = 44.0\n").unwrap();
    let cfg = RegistrationConfig::from_file(&good).unwrap();
    assert_eq!(cfg.tip_angle_deg, 44.0);
    assert_eq!(
        cfg.roll_offset_sigma,
        RegistrationConfig::default().roll_offset_sigma
    );
    let typo = dir.join("typo.toml");
    std::fs::write(&typo, "tip_angle_dg = 44.0\n").unwrap();
    match RegistrationConfig::from_file(&typo) {
        Err(PerceptionError::ConfigFile { path, reason }) => {
            assert!(path.ends_with("typo.toml"), "{path}");
            assert!(reason.contains("tip_angle_dg"), "{reason}");
        }
        other => panic!("expected ConfigFile, got {other:?}"),
    }
    let range = dir.join("range.toml");
    std::fs::write(&range, "roll_offset_sigma = -1.0\n").unwrap();
    match RegistrationConfig::from_file(&range) {
        Err(PerceptionError::InvalidConfig { field, .. }) => assert_eq!(field, "roll_offset_sigma"),
        other => panic!("expected InvalidConfig, got {other:?}"),
    }
    match RegistrationConfig::from_file(&dir.join("missing.toml")) {
        Err(PerceptionError::ConfigFile { path, .. }) => {
            assert!(path.ends_with("missing.toml"), "{path}")
        }
        other => panic!("expected ConfigFile, got {other:?}"),
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Two branches that overlap in the one view (one going toward the camera, one away, as a renal
/// artery's anterior and posterior branches can) cost the same in the image. The tip is first held
/// on the root's wall on the far side (the robot's turns resolve its depth), then advanced into the
/// far branch: with the depth-continuity term the lift follows it there; the branch is decided by the
/// last tip's depth, not by which sample comes first.
#[test]
fn overlapping_branches_are_told_apart_by_the_depth_of_the_last_tip() {
    let view = -Vector3::z();
    // Root along x to (50, 0, 0); both children run on along x, one toward the camera (-z: the
    // near one), one away from it (+z: the far one, the target), 2 mm in depth per 5 mm along.
    let root: Vec<_> = (0..=50).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
    let child = |sz: f64| -> Vec<Vector3<f64>> {
        (0..=40)
            .map(|i| Vector3::new(50.0 + i as f64, 0.0, sz * 0.4 * i as f64))
            .collect()
    };
    let anatomy = Anatomy {
        name: "overlap".into(),
        branches: vec![
            Branch::new("root", root, vec![4.0; 51], None),
            Branch::new(
                "near",
                child(-1.0),
                vec![2.0; 41],
                Some(Attach {
                    parent: 0,
                    arc_mm: 50.0,
                }),
            ),
            Branch::new(
                "far",
                child(1.0),
                vec![2.0; 41],
                Some(Attach {
                    parent: 0,
                    arc_mm: 50.0,
                }),
            ),
        ],
        insertion_mm: Vector3::zeros(),
        insertion_dir: Vector3::x(),
        targets: vec![Target {
            name: "far_end".into(),
            branch: 2,
            arc_mm: 38.0,
        }],
        wire: "0.035".into(),
    };
    let cam = ap_camera(-5.0);
    assert!((cam.view_dir() - view).norm() < 1e-9);
    let run = |cfg: RegistrationConfig, sense: f64| -> Vec<usize> {
        let mut reg = Registration::new(&anatomy, cam.clone(), 0, cfg.clone()).unwrap();
        let rho = 4.0 * cfg.wall_offset_fraction;
        let beta = cfg.tip_angle_deg.to_radians();
        let mut branches = Vec::new();
        // On the root: turned from the in-plane side of the wall to the far (+z) or near side.
        for k in 0..=10 {
            let a = (sense * 9.0 * k as f64).to_radians();
            let offset = Vector3::new(0.0, a.cos(), a.sin()) * rho;
            let truth = Vector3::new(30.0 + k as f64, 0.0, 0.0) + offset;
            let dir = Vector3::x() * beta.cos() + offset.normalize() * beta.sin();
            let robot = RobotState {
                inserted_mm: 30.0 + k as f64,
                rotation_deg: sense * 9.0 * k as f64,
                last_action: [0.3, sense * 0.3],
            };
            reg.lift(&detection_of(&cam, &truth, &dir), &robot).unwrap();
        }
        // Into the branch on that side, on its centreline, pointing along it.
        for k in 1..=30 {
            let s = k as f64;
            let truth = Vector3::new(50.0 + s, 0.0, sense * 0.4 * s);
            let dir = Vector3::new(1.0, 0.0, sense * 0.4).normalize();
            let robot = RobotState {
                inserted_mm: 50.0 + s,
                rotation_deg: sense * 90.0,
                last_action: [0.3, 0.0],
            };
            branches.push(
                reg.lift(&detection_of(&cam, &truth, &dir), &robot)
                    .unwrap()
                    .branch,
            );
        }
        branches
    };
    for (sense, want) in [(1.0, 2usize), (-1.0, 1usize)] {
        let got = run(RegistrationConfig::default(), sense);
        assert!(
            got[10..].iter().all(|&b| b == want),
            "sense {sense}: branches {got:?}, want {want} past 10 mm"
        );
    }
}
