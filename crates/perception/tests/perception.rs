//! Scenario tests: bad input, preprocessing, detection on rendered frames, topology tracking.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::Vector3;
use vlpr_perception::{
    CameraModel, Detection, DetectionMode, GrayFrame, PerceptionConfig, PerceptionError, Pipeline,
    Registration, RegistrationConfig, RobotState, TipPx, VesselPrior, XrayPreprocess,
};
use vlpr_sim::anatomy::{Anatomy, AnatomyKind, Attach, Branch, Target, generate};
use vlpr_sim::render::{Frame, RenderConfig, Renderer};
use vlpr_sim::{Env, Scenario, SimConfig, TargetChoice};

fn line_frame(w: usize, h: usize, bg: u8, ink: u8, from: [usize; 2], to_x: usize) -> Vec<u8> {
    let mut px = vec![bg; w * h];
    for x in from[0]..=to_x {
        for y in from[1]..from[1] + 2 {
            px[y * w + x] = ink;
        }
    }
    px
}

#[test]
fn bad_frames_are_typed_errors() {
    assert!(matches!(
        GrayFrame::new(0, 10, &[]),
        Err(PerceptionError::EmptyFrame {
            width: 0,
            height: 10
        })
    ));
    assert!(matches!(
        GrayFrame::new(4, 4, &[0; 15]),
        Err(PerceptionError::BufferSize {
            expected: 16,
            got: 15,
            ..
        })
    ));
    let mut out = Vec::new();
    assert!(matches!(
        XrayPreprocess::default().apply(2, 2, &[0; 11], &mut out),
        Err(PerceptionError::BufferSize { channels: 3, .. })
    ));
    assert!(matches!(
        Pipeline::new(PerceptionConfig {
            seed_response: 1.5,
            ..PerceptionConfig::default()
        }),
        Err(PerceptionError::InvalidConfig {
            field: "seed_response",
            ..
        })
    ));
}

#[test]
fn a_frame_without_a_wire_gives_confidence_zero() {
    let mut p = Pipeline::new(PerceptionConfig::default()).unwrap();
    // Flat field with a soft gradient and a wide dark band (a step-like structure, not a line).
    let (w, h) = (128, 96);
    let mut px = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let band = if (40..70).contains(&x) { 60 } else { 0 };
            px[y * w + x] = (200 - band - (x / 8) as i32) as u8;
        }
    }
    let det = p.process(&GrayFrame::new(w, h, &px).unwrap()).unwrap();
    assert!(det.tip.is_none());
    assert_eq!(det.confidence, 0.0);
    assert!(det.centreline_px.is_empty());
    assert_eq!(det.wire_px, 0);
}

#[test]
fn rgb_preprocessing_gives_an_xray_look_that_the_detector_reads() {
    // A camera frame: a bright yellow wire on a dark blue backdrop.
    let (w, h) = (96, 80);
    let mut rgb = vec![0u8; w * h * 3];
    for p in rgb.chunks_exact_mut(3) {
        p.copy_from_slice(&[20, 30, 90]);
    }
    for x in 10..=60 {
        for y in 40..42 {
            let i = (y * w + x) * 3;
            rgb[i..i + 3].copy_from_slice(&[240, 220, 40]);
        }
    }
    let mut gray = Vec::new();
    XrayPreprocess::default()
        .apply(w, h, &rgb, &mut gray)
        .unwrap();
    assert_eq!(gray.len(), w * h);
    // Inverted and stretched: the backdrop is bright, the wire dark.
    assert!(gray[5 * w + 5] >= 200, "backdrop {}", gray[5 * w + 5]);
    assert!(gray[40 * w + 30] <= 20, "wire {}", gray[40 * w + 30]);
    let mut p = Pipeline::new(PerceptionConfig::default()).unwrap();
    let det = p.process(&GrayFrame::new(w, h, &gray).unwrap()).unwrap();
    let tip = det.tip.expect("the wire is found");
    assert!(det.confidence > 0.5, "{}", det.confidence);
    // No entry prior: the tip is one end of the line; its direction points along the line.
    let at_end = (tip.tip_px[0] - 61.0).abs() < 1.5 || (tip.tip_px[0] - 10.0).abs() < 1.5;
    assert!(
        at_end && (tip.tip_px[1] - 41.0).abs() < 1.0,
        "{:?}",
        tip.tip_px
    );
    assert!(tip.dir_px[0].abs() > 0.99);
    // The image crate's types work too.
    let img = image::RgbImage::from_raw(w as u32, h as u32, rgb).unwrap();
    let g = XrayPreprocess::default().apply_image(&img).unwrap();
    assert_eq!(g.as_raw(), &gray);
}

#[test]
fn tracking_follows_a_moving_line_and_relocks_after_a_jump() {
    let (w, h) = (200, 120);
    let mut p = Pipeline::new(PerceptionConfig::default()).unwrap();
    // The wire enters at its left end.
    p.set_prior(VesselPrior {
        width: w,
        height: h,
        mask: vec![1; w * h],
        entry_px: Some([10.5, 61.0]),
    })
    .unwrap();
    let mut modes = Vec::new();
    for (k, end) in [60usize, 64, 68, 72, 150].iter().enumerate() {
        let px = line_frame(w, h, 200, 50, [10, 60], *end);
        let det = p.process(&GrayFrame::new(w, h, &px).unwrap()).unwrap();
        let tip = det.tip.expect("found");
        {
            let _ = k;
            assert!(
                (tip.tip_px[0] - (*end as f64 + 1.0)).abs() < 1.5,
                "frame {k}: {:?}",
                tip.tip_px
            );
        }
        modes.push(det.mode);
    }
    assert_eq!(modes[1], DetectionMode::Tracked);
    // The last jump leaves the tracked region: re-detected in full.
    assert_eq!(modes[4], DetectionMode::FullFrame);
}

fn coronary_scene(steps: usize) -> (Anatomy, Renderer, Env) {
    let anatomy = generate(AnatomyKind::Coronary, None);
    let renderer = Renderer::new(&anatomy, &RenderConfig::default()).unwrap();
    let mut env = Env::new(
        SimConfig::default(),
        Scenario::fixed(anatomy.clone(), TargetChoice::Index(0)),
    )
    .unwrap();
    env.reset(11).unwrap();
    for _ in 0..steps {
        env.step([1.0, 0.0]).unwrap();
    }
    (anatomy, renderer, env)
}

#[test]
fn rendered_frames_give_a_sub_pixel_tip_and_a_lift_on_the_vessel() {
    let (anatomy, renderer, mut env) = coronary_scene(4);
    let cam = CameraModel::from_renderer(&renderer).unwrap();
    // The camera model reproduces the renderer's projection.
    let p = Vector3::new(3.0, -7.0, 2.0);
    let (a, b) = (cam.world_to_pixel(&p), renderer.world_to_pixel(&p));
    assert!((a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9);
    let mut reg = Registration::new(&anatomy, cam, 0, RegistrationConfig::default()).unwrap();
    let mut pipe = Pipeline::new(PerceptionConfig::default()).unwrap();
    pipe.set_prior(reg.vessel_prior()).unwrap();
    let mut frame = Frame::new();
    for k in 0..6u64 {
        let w = env.wire().unwrap();
        renderer
            .frame(w.nodes_mm(), w.radius_mm(), k, &mut frame)
            .unwrap();
        let det = pipe
            .process(&GrayFrame::new(frame.size_px, frame.size_px, &frame.pixels).unwrap())
            .unwrap();
        let tip = det.tip.expect("visible");
        let err_px = ((tip.tip_px[0] - frame.tip_px[0]).powi(2)
            + (tip.tip_px[1] - frame.tip_px[1]).powi(2))
        .sqrt();
        assert!(err_px < 2.0, "frame {k}: {err_px} px");
        assert!(det.confidence >= 0.5);
        if k > 0 {
            assert_eq!(det.mode, DetectionMode::Tracked);
        }
        let truth = env.tip_state().unwrap();
        let robot = RobotState {
            inserted_mm: w.inserted_mm(),
            rotation_deg: 0.0,
            last_action: [1.0, 0.0],
        };
        let lifted = reg.lift(det, &robot).unwrap();
        assert!(lifted.measured);
        assert!((lifted.tip.tip_mm - truth.tip_mm).norm() < 3.0);
        assert!((lifted.tip.tip_dir.norm() - 1.0).abs() < 1e-9);
        assert!(lifted.tip.bend_dir.dot(&lifted.tip.tip_dir).abs() < 1e-6);
        assert_eq!(lifted.tip.inserted_mm, robot.inserted_mm);
        for mode in vlpr_sim::features::ObsMode::ALL {
            let obs = reg.observation(&lifted, mode).to_flat();
            assert_eq!(obs.len(), mode.dim());
            assert!(obs.iter().all(|v| v.is_finite()));
        }
        env.step([0.6, 0.0]).unwrap();
    }
    // A frame of another size is refused, naming both sizes.
    let small = vec![200u8; 64 * 64];
    assert!(matches!(
        pipe.process(&GrayFrame::new(64, 64, &small).unwrap()),
        Err(PerceptionError::FrameSizeMismatch {
            got_width: 64,
            view_width: 512,
            ..
        })
    ));
    let det = Detection {
        width: 64,
        height: 64,
        ..Detection::default()
    };
    assert!(matches!(
        reg.lift(&det, &RobotState::default()),
        Err(PerceptionError::FrameSizeMismatch { .. })
    ));
    let bad = RobotState {
        inserted_mm: f64::NAN,
        ..RobotState::default()
    };
    let det = Detection {
        width: 512,
        height: 512,
        ..Detection::default()
    };
    assert!(matches!(
        reg.lift(&det, &bad),
        Err(PerceptionError::NonFiniteRobotState {
            field: "inserted_mm",
            ..
        })
    ));
}

#[test]
fn a_view_without_anatomy_or_target_is_refused() {
    let cam =
        CameraModel::new(Vector3::zeros(), Vector3::x(), -Vector3::y(), 0.2, 512, 512).unwrap();
    let empty = Anatomy {
        name: "empty".into(),
        branches: vec![],
        insertion_mm: Vector3::zeros(),
        insertion_dir: Vector3::x(),
        targets: vec![],
        wire: "0.014".into(),
    };
    assert!(matches!(
        Registration::new(&empty, cam.clone(), 0, RegistrationConfig::default()),
        Err(PerceptionError::NoAnatomy(_))
    ));
    let tube = Anatomy::straight_tube(40.0, 2.0, "0.014");
    assert!(matches!(
        Registration::new(&tube, cam, 3, RegistrationConfig::default()),
        Err(PerceptionError::TargetOutOfRange { index: 3, count: 1 })
    ));
    assert!(matches!(
        CameraModel::new(Vector3::zeros(), Vector3::x(), Vector3::x(), 0.2, 8, 8),
        Err(PerceptionError::InvalidCamera(_))
    ));
}

/// Two vessels that overlap in projection: the root along +x at depth 0, and a child that dives to
/// depth -15 mm at x = 10 and then runs right under the root. The lift of a tip moving along the
/// root stays on the root (no jump to the overlapping vessel), and one moving along the child stays
/// on the child.
#[test]
fn topology_tracking_never_swaps_overlapping_vessels() {
    let root: Vec<_> = (0..=60).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
    let mut child = vec![];
    for k in 0..=15 {
        child.push(Vector3::new(10.0, 0.0, -(k as f64)));
    }
    for i in 1..=40 {
        child.push(Vector3::new(10.0 + i as f64, 0.0, -15.0));
    }
    let (nr, nc) = (root.len(), child.len());
    let anatomy = Anatomy {
        name: "overlap".into(),
        branches: vec![
            Branch::new("root", root, vec![2.0; nr], None),
            Branch::new(
                "child",
                child,
                vec![2.0; nc],
                Some(Attach {
                    parent: 0,
                    arc_mm: 10.0,
                }),
            ),
        ],
        insertion_mm: Vector3::zeros(),
        insertion_dir: Vector3::x(),
        targets: vec![
            Target {
                name: "root_end".into(),
                branch: 0,
                arc_mm: 55.0,
            },
            Target {
                name: "child_end".into(),
                branch: 1,
                arc_mm: 50.0,
            },
        ],
        wire: "0.014".into(),
    };
    // View along -z: both vessels project onto the same line y = 0 beyond x = 10.
    let cam = CameraModel::new(
        Vector3::new(-20.0, 50.0, 0.0),
        Vector3::x(),
        -Vector3::y(),
        0.2,
        512,
        512,
    )
    .unwrap();
    let det_at = |x_mm: f64| {
        let p = cam.world_to_pixel(&Vector3::new(x_mm, 0.0, 0.0));
        Detection {
            width: 512,
            height: 512,
            tip: Some(TipPx {
                tip_px: p,
                dir_px: [1.0, 0.0],
                bend_px: None,
                turn_rad: 0.0,
            }),
            confidence: 0.9,
            ..Detection::default()
        }
    };
    for (target, branch, depth, ins_offset) in [(0usize, 0usize, 0.0, 0.0), (1, 1, -15.0, 15.0)] {
        let mut reg =
            Registration::new(&anatomy, cam.clone(), target, RegistrationConfig::default())
                .unwrap();
        // The child is reached only along it: the inserted length says which vessel the tip is in
        // when the track starts, then the track keeps it.
        let first_x = if branch == 0 { 5.0 } else { 12.0 };
        let mut x = first_x;
        while x < 50.0 {
            let robot = RobotState {
                inserted_mm: x + ins_offset,
                rotation_deg: 0.0,
                last_action: [1.0, 0.0],
            };
            let l = reg.lift(&det_at(x), &robot).unwrap();
            if x > 14.0 {
                assert_eq!(l.branch, branch, "target {target} at x = {x}");
                // Across the lumen the roll filter places the tip (on the wall, within the
                // 2 mm radius of the centreline); the vessels are 15 mm apart in depth.
                assert!(
                    (l.tip.tip_mm.z - depth).abs() <= 2.0,
                    "x = {x}: {:?}",
                    l.tip.tip_mm
                );
            }
            // Along the imaged direction, its elevation at most the narrow-lumen tip angle (27°).
            assert!(l.tip.tip_dir.x > 0.88, "{:?}", l.tip.tip_dir);
            x += 2.5;
        }
    }
    // Far more wire inserted than the tip's distance along the tree accounts for: not trusted.
    let mut reg =
        Registration::new(&anatomy, cam.clone(), 0, RegistrationConfig::default()).unwrap();
    let robot = RobotState {
        inserted_mm: 100.0,
        rotation_deg: 0.0,
        last_action: [1.0, 0.0],
    };
    let l = reg.lift(&det_at(30.0), &robot).unwrap();
    assert!(l.measured && l.confidence < 0.5, "{}", l.confidence);
}

#[test]
fn the_learned_tip_check_lowers_the_confidence_of_a_tip_it_scores_wrong() {
    // A rendered frame of the coronary reference, a few pushes in.
    let anatomy = generate(AnatomyKind::Coronary, None);
    let renderer = Renderer::new(&anatomy, &RenderConfig::default()).unwrap();
    let mut env = Env::new(
        SimConfig::default(),
        Scenario::fixed(anatomy.clone(), TargetChoice::Index(0)),
    )
    .unwrap();
    env.reset(3).unwrap();
    for _ in 0..12 {
        env.step([1.0, 0.0]).unwrap();
    }
    let wire = env.wire().unwrap();
    let mut frame = Frame::new();
    renderer
        .frame(wire.nodes_mm(), wire.radius_mm(), 0, &mut frame)
        .unwrap();
    let gf = GrayFrame::new(frame.size_px, frame.size_px, &frame.pixels).unwrap();
    let reg = Registration::new(
        &anatomy,
        CameraModel::from_renderer(&renderer).unwrap(),
        0,
        RegistrationConfig::default(),
    )
    .unwrap();
    let run = |cfg: PerceptionConfig| {
        let mut p = Pipeline::new(cfg).unwrap();
        p.set_prior(reg.vessel_prior()).unwrap();
        let d = p.process_full_frame(&gf).unwrap();
        (d.confidence, d.tip_p_wrong, d.tip.map(|t| t.tip_px))
    };
    let (c_off, p_off, tip_off) = run(PerceptionConfig {
        tip_verifier: false,
        ..PerceptionConfig::default()
    });
    assert!(p_off.is_none());
    assert!(c_off > 0.5, "{c_off}");
    // The shipped check passes this clean tip.
    let (c_on, p_on, tip_on) = run(PerceptionConfig::default());
    let p_on = p_on.expect("the check ran");
    assert!((0.0..0.5).contains(&p_on), "{p_on}");
    assert_eq!((c_on, tip_on), (c_off, tip_off));
    // A threshold under its score: the same tip, its confidence lowered as the fold tests do.
    let (c_low, _, tip_low) = run(PerceptionConfig {
        tip_verifier_threshold: p_on * 0.5,
        ..PerceptionConfig::default()
    });
    assert_eq!(tip_low, tip_off);
    assert!((c_low - 0.3 * c_off).abs() < 1e-12, "{c_low} vs {c_off}");
    // Out of range: a typed error naming the field.
    assert!(matches!(
        Pipeline::new(PerceptionConfig {
            tip_verifier_threshold: 0.0,
            ..PerceptionConfig::default()
        }),
        Err(PerceptionError::InvalidConfig {
            field: "tip_verifier_threshold",
            ..
        })
    ));
}
