//! The rapier rigid-chain baseline behind the `WireModel` trait: pushability in a straight tube, lumen
//! containment, determinism, deep copies, and a full env run on the coronary reference.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use nalgebra::Vector3;
use vlpr_sim::anatomy::{Anatomy, AnatomyKind, Branch, Target};
use vlpr_sim::lumen::Lumen;
use vlpr_sim::wire::{self, ModelKind, SolverConfig, WireConfig, WireModel, WirePreset};
use vlpr_sim::{Env, Scenario, SimConfig, TargetChoice};

fn straight_tube(len_mm: f64, radius_mm: f64) -> Anatomy {
    Anatomy::straight_tube(len_mm, radius_mm, "0.014")
}

fn rapier_wire() -> Box<dyn WireModel> {
    wire::build(
        ModelKind::Rapier,
        &WireConfig::preset(WirePreset::Wire014),
        &SolverConfig::default(),
    )
    .unwrap()
}

/// Largest clearance (distance past the wire-centre limit) over all nodes, mm.
fn worst_clearance(lumen: &Lumen, w: &dyn WireModel) -> f64 {
    w.nodes_mm()
        .iter()
        .map(|p| lumen.query_global(p, w.radius_mm()).clearance_mm)
        .fold(f64::MIN, f64::max)
}

fn push(lumen: &Lumen, w: &mut dyn WireModel, total_mm: f64, step_mm: f64) -> f64 {
    let steps = (total_mm / step_mm).round() as usize;
    let mut worst = f64::MIN;
    for _ in 0..steps {
        w.actuate(lumen, step_mm, 0.0).unwrap();
        worst = worst.max(worst_clearance(lumen, w));
    }
    worst
}

#[test]
fn pushing_30_mm_advances_the_tip_and_stays_in_the_lumen() {
    let lumen = Lumen::new(&straight_tube(200.0, 1.5));
    let mut w = rapier_wire();
    w.reset(&lumen, Vector3::zeros(), Vector3::x(), 20.0, 0.0)
        .unwrap();
    let n = w.nodes_mm().len();
    assert_eq!(w.contact_forces_n().len(), n);
    assert_eq!(w.hosts().len(), n);
    assert_eq!(
        w.physics_steps_per_actuation(),
        SolverConfig::default().rapier_steps
    );
    let tip0 = w.nodes_mm()[0];
    let worst = push(&lumen, w.as_mut(), 30.0, 1.5).max(worst_clearance(&lumen, w.as_ref()));
    let tip1 = w.nodes_mm()[0];
    let advance = tip1.x - tip0.x;
    let r = w.radius_mm();
    eprintln!(
        "rapier push 30 mm: tip advanced {advance:.2} mm, inserted {:.1} mm, {} nodes, worst clearance {worst:.4} mm (wire radius {r} mm), max wall force {:.4} N",
        w.inserted_mm(),
        w.nodes_mm().len(),
        w.contact_forces_n().iter().cloned().fold(0.0, f64::max)
    );
    assert!((w.inserted_mm() - 50.0).abs() < 1e-9);
    assert_eq!(*w.nodes_mm().last().unwrap(), Vector3::zeros());
    assert!(advance >= 15.0, "tip advanced only {advance} mm of 30");
    assert!(worst <= 0.1 * r, "a node left the lumen by {worst} mm");
    // Retract again: segments leave at the insertion point.
    let before = w.nodes_mm().len();
    for _ in 0..10 {
        w.actuate(&lumen, -2.0, 0.0).unwrap();
    }
    assert!((w.inserted_mm() - 30.0).abs() < 1e-9);
    assert!(w.nodes_mm().len() < before);
    assert!(worst_clearance(&lumen, w.as_ref()) <= 0.1 * r);
}

#[test]
fn pushing_in_a_bent_tube_stays_in_the_lumen() {
    // A 90° bend of 20 mm radius after 20 mm straight.
    let mut pts = Vec::new();
    for i in 0..20 {
        pts.push(Vector3::new(i as f64, 0.0, 0.0));
    }
    for i in 0..=31 {
        let a = i as f64 / 31.0 * std::f64::consts::FRAC_PI_2;
        pts.push(Vector3::new(
            20.0 + 20.0 * a.sin(),
            20.0 * (1.0 - a.cos()),
            0.0,
        ));
    }
    for i in 1..40 {
        pts.push(Vector3::new(40.0, 20.0 + i as f64, 0.0));
    }
    let n = pts.len();
    let anatomy = Anatomy {
        name: "bend".into(),
        branches: vec![Branch::new("main", pts, vec![1.5; n], None)],
        insertion_mm: Vector3::zeros(),
        insertion_dir: Vector3::x(),
        targets: vec![Target {
            name: "end".into(),
            branch: 0,
            arc_mm: 60.0,
        }],
        wire: "0.014".into(),
    };
    let lumen = Lumen::new(&anatomy);
    let mut w = rapier_wire();
    w.reset(&lumen, Vector3::zeros(), Vector3::x(), 10.0, 0.0)
        .unwrap();
    let worst = push(&lumen, w.as_mut(), 45.0, 1.5);
    let tip = w.nodes_mm()[0];
    eprintln!("rapier bend: tip at {tip:?}, worst clearance {worst:.4} mm");
    assert!(
        worst <= 0.1 * w.radius_mm(),
        "a node left the lumen by {worst} mm"
    );
    assert!(
        w.contact_forces_n()
            .iter()
            .all(|f| f.is_finite() && *f >= 0.0)
    );
}

#[test]
fn the_pre_shaped_tip_bends_and_proximal_rotation_turns_it() {
    let lumen = Lumen::new(&straight_tube(200.0, 6.0));
    let mut w = rapier_wire();
    w.reset(&lumen, Vector3::zeros(), Vector3::x(), 40.0, 0.0)
        .unwrap();
    for _ in 0..5 {
        w.settle(&lumen).unwrap();
    }
    let tip = w.nodes_mm()[0];
    let offset = (tip.y * tip.y + tip.z * tip.z).sqrt();
    let d0 = w.bend_dir();
    let mut w2 = w.box_clone();
    for _ in 0..12 {
        w2.actuate(&lumen, 0.0, std::f64::consts::PI / 12.0)
            .unwrap();
    }
    for _ in 0..10 {
        w2.settle(&lumen).unwrap();
    }
    let d1 = w2.bend_dir();
    eprintln!(
        "rapier pre-shape: tip offset {offset:.2} mm, bend_dir {d0:?} -> after 180° {d1:?} (y-z dot {:.3})",
        d0.y * d1.y + d0.z * d1.z
    );
    assert!(offset > 1.0, "pre-shaped tip offset {offset} mm");
    let tip_dir = (w.nodes_mm()[0] - w.nodes_mm()[1]).normalize();
    assert!(
        (d0.norm() - 1.0).abs() < 1e-6 && d0.dot(&tip_dir).abs() < 1e-3,
        "bend_dir not a unit normal of the tip"
    );
    // Compare the bend in the tube's cross-section (y-z).
    let cross = d0.y * d1.y + d0.z * d1.z;
    assert!(
        cross < 0.0,
        "a half turn at the proximal end did not flip the bend"
    );
}

fn run(w: &mut dyn WireModel, lumen: &Lumen) -> Vec<Vector3<f64>> {
    for k in 0..12 {
        w.actuate(lumen, 1.5, if k % 3 == 0 { 0.3 } else { -0.1 })
            .unwrap();
    }
    w.nodes_mm().to_vec()
}

#[test]
fn same_inputs_give_the_same_outputs() {
    let lumen = Lumen::new(&straight_tube(200.0, 1.5));
    let mut a = rapier_wire();
    let mut b = rapier_wire();
    a.reset(&lumen, Vector3::zeros(), Vector3::x(), 20.0, 0.2)
        .unwrap();
    b.reset(&lumen, Vector3::zeros(), Vector3::x(), 20.0, 0.2)
        .unwrap();
    assert_eq!(run(a.as_mut(), &lumen), run(b.as_mut(), &lumen));
    assert_eq!(a.contact_forces_n(), b.contact_forces_n());
    assert_eq!(a.bend_dir(), b.bend_dir());
}

#[test]
fn box_clone_then_stepping_both_is_equal() {
    let lumen = Lumen::new(&straight_tube(200.0, 1.5));
    let mut a = rapier_wire();
    a.reset(&lumen, Vector3::zeros(), Vector3::x(), 20.0, 0.0)
        .unwrap();
    run(a.as_mut(), &lumen);
    let mut b = a.box_clone();
    assert_eq!(a.nodes_mm(), b.nodes_mm());
    assert_eq!(run(a.as_mut(), &lumen), run(b.as_mut(), &lumen));
    assert_eq!(a.hosts(), b.hosts());
    assert_eq!(a.rotation_rad(), b.rotation_rad());
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let lumen = Lumen::new(&straight_tube(100.0, 1.5));
    let mut w = rapier_wire();
    assert!(w.actuate(&lumen, 1.0, 0.0).is_err(), "actuate before reset");
    assert!(
        w.reset(&lumen, Vector3::zeros(), Vector3::zeros(), 20.0, 0.0)
            .is_err()
    );
    assert!(
        w.reset(&lumen, Vector3::zeros(), Vector3::x(), f64::NAN, 0.0)
            .is_err()
    );
    w.reset(&lumen, Vector3::zeros(), Vector3::x(), 20.0, 0.0)
        .unwrap();
    assert!(w.actuate(&lumen, f64::INFINITY, 0.0).is_err());
    assert!(w.actuate(&lumen, 0.0, f64::NAN).is_err());
    // Retracting past the minimum length clamps at one segment.
    w.actuate(&lumen, -100.0, 0.0).unwrap();
    assert!(w.inserted_mm() >= WireConfig::default().segment_mm - 1e-9);
    assert_eq!(w.nodes_mm().len(), 2);
}

#[test]
fn coronary_env_runs_with_the_rapier_model() {
    let cfg = SimConfig {
        model: ModelKind::Rapier,
        ..Default::default()
    };
    let anatomy = vlpr_sim::anatomy::generate(AnatomyKind::Coronary, None);
    let mut env = Env::new(cfg, Scenario::fixed(anatomy, TargetChoice::Index(0))).unwrap();
    env.reset(0).unwrap();
    let start = std::time::Instant::now();
    let steps = 20;
    for k in 0..steps {
        let info = env.step([1.0, 0.0]).unwrap();
        assert!(info.tip_mm.iter().all(|v| v.is_finite()));
        assert!(
            k + 1 == steps || !info.end.is_terminal(),
            "episode ended early: {:?}",
            info.end
        );
    }
    let ms = start.elapsed().as_secs_f64() * 1e3 / steps as f64;
    let w = env.wire().unwrap();
    eprintln!(
        "rapier coronary env: {ms:.2} ms per env step, inserted {:.1} mm, {} nodes",
        w.inserted_mm(),
        w.nodes_mm().len()
    );
    assert!(w.nodes_mm().iter().all(|p| p.iter().all(|v| v.is_finite())));
}
