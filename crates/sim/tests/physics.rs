//! Validation of the wire model against numbers from physics (not snapshots of our own output).
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use nalgebra::Vector3;
use vlpr_sim::anatomy::Anatomy;
use vlpr_sim::lumen::Lumen;
use vlpr_sim::wire::{self, ModelKind, SolverConfig, WireConfig, WirePreset};

fn straight_tube(len_mm: f64, radius_mm: f64) -> Anatomy {
    Anatomy::straight_tube(len_mm, radius_mm, "0.014")
}

#[test]
fn cantilever_tip_deflection_matches_beam_theory() {
    let ei = 12.0;
    let mut cfg = WireConfig::preset(WirePreset::Wire014);
    cfg.tip_ei_nmm2 = ei;
    cfg.shaft_ei_nmm2 = ei;
    cfg.preshape_angle_deg = 0.0;
    cfg.friction = 0.0;
    let lumen = Lumen::new(&straight_tube(200.0, 500.0));
    let len = 60.0;
    let mut w = wire::build(ModelKind::Cosserat, &cfg, &SolverConfig::default()).unwrap();
    w.reset(&lumen, Vector3::zeros(), Vector3::x(), len, 0.0)
        .unwrap();
    let f = 0.0005;
    w.set_tip_load_n(Vector3::new(0.0, 0.0, -f));
    for _ in 0..60 {
        w.settle(&lumen).unwrap();
    }
    let tip = w.nodes_mm()[0];
    let expected = f * len.powi(3) / (3.0 * ei);
    let got = -tip.z;
    eprintln!(
        "cantilever: got {got:.4} mm, beam theory {expected:.4} mm, tip x {:.3}",
        tip.x
    );
    assert!(
        (got - expected).abs() <= 0.05 * expected,
        "deflection {got} vs {expected}"
    );
}

fn bend_angle(nodes: &[Vector3<f64>]) -> f64 {
    // Tip offset from the shaft line (nodes 8 and 9, ~16 mm from the tip), in the tube's y-z plane.
    let a = nodes[9];
    let b = nodes[8];
    let axis = (b - a).normalize();
    let off = nodes[0] - a;
    let perp = off - axis * axis.dot(&off);
    perp.z.atan2(perp.y)
}

fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    ((a + std::f64::consts::PI).rem_euclid(t)) - std::f64::consts::PI
}

#[test]
fn proximal_rotation_turns_the_tip_bend_plane() {
    let cfg = WireConfig::preset(WirePreset::Wire014);
    let lumen = Lumen::new(&straight_tube(200.0, 1.5));
    let mut w = wire::build(ModelKind::Cosserat, &cfg, &SolverConfig::default()).unwrap();
    w.reset(&lumen, Vector3::zeros(), Vector3::x(), 40.0, 0.0)
        .unwrap();
    for _ in 0..20 {
        w.settle(&lumen).unwrap();
    }
    let a0 = bend_angle(w.nodes_mm());
    for theta_deg in [30.0f64, 90.0, 150.0, -60.0] {
        let mut w2 = w.clone();
        let steps = (theta_deg.abs() / 15.0).ceil() as usize;
        for _ in 0..steps {
            w2.actuate(&lumen, 0.0, theta_deg.to_radians() / steps as f64)
                .unwrap();
        }
        for _ in 0..30 {
            w2.settle(&lumen).unwrap();
        }
        let a1 = bend_angle(w2.nodes_mm());
        let turned = wrap(a1 - a0).to_degrees();
        eprintln!("torsion: commanded {theta_deg}°, tip bend plane turned {turned:.2}°");
        assert!(
            (turned - theta_deg).abs() <= 5.0,
            "commanded {theta_deg}, turned {turned}"
        );
    }
}

#[test]
fn pushing_50_mm_moves_the_tip_at_least_47_5_mm() {
    let cfg = WireConfig::preset(WirePreset::Wire014);
    let lumen = Lumen::new(&straight_tube(200.0, 2.0));
    let mut w = wire::build(ModelKind::Cosserat, &cfg, &SolverConfig::default()).unwrap();
    w.reset(&lumen, Vector3::zeros(), Vector3::x(), 12.0, 0.0)
        .unwrap();
    let start = w.nodes_mm()[0].x;
    for _ in 0..20 {
        w.actuate(&lumen, 2.5, 0.0).unwrap();
    }
    let moved = w.nodes_mm()[0].x - start;
    eprintln!("pushability: advanced 50 mm, tip moved {moved:.3} mm");
    assert!(moved >= 47.5, "tip moved {moved}");
}
