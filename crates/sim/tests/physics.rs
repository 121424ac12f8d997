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

/// The 0.035" preset with its graded rod switched on for every length (the env grades only long
/// paths; the wire model takes the config as it is).
fn graded_035() -> WireConfig {
    let cfg = WireConfig::preset(WirePreset::Wire035);
    assert!(cfg.proximal_segment_mm > cfg.segment_mm);
    cfg
}

#[test]
fn a_graded_cantilever_matches_beam_theory() {
    // 300 mm of wire: 100 mm at 3 mm, then segments growing to 20 mm. Beam theory for the whole
    // length holds as well as on the uniform rod (5 %).
    let ei = 200.0;
    let mut cfg = graded_035();
    cfg.tip_ei_nmm2 = ei;
    cfg.shaft_ei_nmm2 = ei;
    cfg.preshape_angle_deg = 0.0;
    cfg.friction = 0.0;
    let lumen = Lumen::new(&Anatomy::straight_tube(400.0, 2000.0, "0.035"));
    let len = 300.0;
    let mut w = wire::build(ModelKind::Cosserat, &cfg, &SolverConfig::default()).unwrap();
    w.reset(&lumen, Vector3::zeros(), Vector3::x(), len, 0.0)
        .unwrap();
    let uniform_nodes = (len / cfg.segment_mm).round() as usize + 1;
    assert!(
        w.nodes_mm().len() < uniform_nodes * 2 / 3,
        "{} nodes on the graded rod, {uniform_nodes} on a uniform one",
        w.nodes_mm().len()
    );
    let f = 1e-5;
    w.set_tip_load_n(Vector3::new(0.0, 0.0, -f));
    // The drag regularisation makes a long cantilever creep to equilibrium: settle until the tip
    // stops moving.
    let mut last = f64::INFINITY;
    for _ in 0..1000 {
        w.settle(&lumen).unwrap();
        let z = w.nodes_mm()[0].z;
        if (z - last).abs() < 1e-6 {
            break;
        }
        last = z;
    }
    let tip = w.nodes_mm()[0];
    let expected = f * len.powi(3) / (3.0 * ei);
    let got = -tip.z;
    eprintln!("graded cantilever: got {got:.4} mm, beam theory {expected:.4} mm");
    assert!(
        (got - expected).abs() <= 0.05 * expected,
        "deflection {got} vs {expected}"
    );
}

#[test]
fn a_graded_rod_pushes_its_tip_as_far_as_a_uniform_one() {
    // 300 mm inserted in a tube of the wire's own scale, pushed 50 mm: the tip follows as on the
    // uniform rod, within 1 %.
    let lumen = Lumen::new(&Anatomy::straight_tube(600.0, 4.0, "0.035"));
    let moved = |cfg: &WireConfig| {
        let mut w = wire::build(ModelKind::Cosserat, cfg, &SolverConfig::default()).unwrap();
        w.reset(&lumen, Vector3::zeros(), Vector3::x(), 300.0, 0.0)
            .unwrap();
        let start = w.nodes_mm()[0].x;
        for _ in 0..20 {
            w.actuate(&lumen, 2.5, 0.0).unwrap();
        }
        (w.nodes_mm()[0].x - start, w.nodes_mm().len())
    };
    let (graded, n_graded) = moved(&graded_035());
    let (uniform, n_uniform) = moved(&graded_035().uniform());
    eprintln!(
        "push 50 mm: graded {graded:.3} mm ({n_graded} nodes), uniform {uniform:.3} mm ({n_uniform} nodes)"
    );
    assert!(n_graded < n_uniform);
    assert!(graded >= 47.5, "tip moved {graded}");
    assert!(
        (graded - uniform).abs() <= 0.5,
        "graded {graded} vs uniform {uniform}"
    );
}
