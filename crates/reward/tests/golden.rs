//! Golden values, computed by hand (arithmetic written out next to each number).
#![allow(clippy::unwrap_used)]

use vlpr_reward::*;
use vlpr_sim::{EndReason, StepInfo};

fn close(a: f64, b: f64) {
    assert!((a - b).abs() <= 1e-12 * (1.0 + b.abs()), "{a} != {b}");
}

#[test]
fn xi_with_default_lambdas() {
    // λ = (0.005, 0.05, 1.0); τ = 10, e = 1 mm, κ = 0.5 /mm
    // exponent = 0.005·10 + 0.05·1 + 1.0·0.25 = 0.05 + 0.05 + 0.25 = 0.35
    // ξ = 1 − e^−0.35 = 1 − 0.7046880897187134 = 0.29531191028128656
    let cfg = RewardConfig::default();
    close(
        risk(10.0, 1.0, 0.5, &cfg.risk).unwrap(),
        0.295_311_910_281_286_56,
    );
    // sign of κ does not matter (it enters squared)
    close(
        risk(10.0, 1.0, -0.5, &cfg.risk).unwrap(),
        0.295_311_910_281_286_56,
    );
    assert_eq!(risk(0.0, 0.0, 0.0, &cfg.risk).unwrap(), 0.0);
}

#[test]
fn xi_with_custom_lambdas_from_toml() {
    // λ = (0.1, 0.5, 2.0); τ = 5, e = 2, κ = 0.5: exponent = 0.5 + 1.0 + 0.5 = 2
    // ξ = 1 − e^−2 = 0.8646647167633873
    let cfg = RewardConfig::from_toml_str(
        "[risk]\nlambda_tau = 0.1\nlambda_e = 0.5\nlambda_kappa = 2.0\n",
    )
    .unwrap();
    close(
        risk(5.0, 2.0, 0.5, &cfg.risk).unwrap(),
        0.864_664_716_763_387_3,
    );
}

#[test]
fn weights_at_half_risk() {
    // ξ = 0.5: (1 − ξ) = 0.5, (1 + ξ) = 1.5, default w0
    let cfg = RewardConfig::default();
    let w = |g| weights(g, 0.5, &cfg).unwrap();
    let c = w(Phase::Cruise); // 1·0.5, 0.0025·1.5, 0.02, 0.2
    close(c[0][0], 0.5);
    close(c[0][1], 0.00375);
    close(c[1][0], 0.02);
    close(c[1][1], 0.2);
    close(w(Phase::Bifurcation)[0][0], 0.3); // 0.6·0.5
    close(w(Phase::Bifurcation)[0][1], 0.0075); // 0.005·1.5
    close(w(Phase::Bifurcation)[1][0], 0.09); // 0.06·1.5
    close(w(Phase::Bifurcation)[1][1], 0.75); // 0.5·1.5
    assert_eq!(w(Phase::Retraction)[0][0], 0.0);
    close(w(Phase::Retraction)[1][0], 0.06); // 0.04·1.5
    close(w(Phase::Retraction)[1][1], 0.45); // 0.3·1.5
    close(w(Phase::FinalAlign)[0][1], 0.006); // 0.004·1.5
    close(w(Phase::FinalAlign)[1][0], 0.15); // 0.1·1.5
}

#[test]
fn context_reward_for_a_mixed_distribution() {
    // Φ = [[2, −11], [−0.5, −0.04]] (advance 2 mm, τ = 11, e = 0.5, κ = 0.2), ξ = 0.5, default w0.
    // cruise      0.5·2  + 0.00375·(−11) + 0.02·(−0.5) + 0.2·(−0.04)  = 1 − 0.04125 − 0.01 − 0.008 = 0.94075
    // bifurcation 0.3·2  + 0.0075·(−11)  + 0.09·(−0.5) + 0.75·(−0.04) = 0.6 − 0.0825 − 0.045 − 0.03 = 0.4425
    // retraction  0·2    + 0.0075·(−11)  + 0.06·(−0.5) + 0.45·(−0.04) = −0.0825 − 0.03 − 0.018    = −0.1305
    // final_align 0.25·2 + 0.006·(−11)   + 0.15·(−0.5) + 0.75·(−0.04) = 0.5 − 0.066 − 0.075 − 0.03 = 0.329
    // p = (0.4, 0.3, 0.2, 0.1): r = 0.3763 + 0.13275 − 0.0261 + 0.0329 = 0.51585
    let cfg = RewardConfig::default();
    let phi = Phi::new(2.0, 11.0, 0.5, 0.2);
    assert_eq!(phi.0, [[2.0, -11.0], [-0.5, -0.04000000000000001]]);
    let r = |p: [f64; 4]| context_reward(&p, &phi, 0.5, &cfg).unwrap();
    close(r(Phase::Cruise.one_hot()), 0.94075);
    close(r(Phase::Bifurcation.one_hot()), 0.4425);
    close(r(Phase::Retraction.one_hot()), -0.1305);
    close(r(Phase::FinalAlign.one_hot()), 0.329);
    close(r([0.4, 0.3, 0.2, 0.1]), 0.51585);

    let mut out = [0.0; 2];
    context_reward_batch(
        &[[0.4, 0.3, 0.2, 0.1], Phase::Cruise.one_hot()],
        &[phi.0; 2],
        &[0.5; 2],
        &cfg,
        &mut out,
    )
    .unwrap();
    close(out[0], 0.51585);
    close(out[1], 0.94075);
}

#[test]
fn static_reward_of_the_baselines() {
    // W_static = [[1, 0.005], [0.2, 0.3]]; Φ as above:
    // 1·2 + 0.005·(−11) + 0.2·(−0.5) + 0.3·(−0.04) = 2 − 0.055 − 0.1 − 0.012 = 1.833
    let cfg = RewardConfig::default();
    close(
        static_reward(&Phi::new(2.0, 11.0, 0.5, 0.2), &cfg).unwrap(),
        1.833,
    );
}

fn info(
    progress_mm: f64,
    contact_steps: u32,
    deviation_mm: f64,
    curvature_per_mm: f64,
    end: EndReason,
) -> StepInfo {
    StepInfo {
        progress_mm,
        contact_steps,
        deviation_mm,
        curvature_per_mm,
        end,
        ..StepInfo::default()
    }
}

#[test]
fn full_step_uses_xi_at_t_and_phi_at_t_plus_1() {
    // t:   s = 10, τ = 10, e = 1, κ = 0.5  → ξ_t = 0.29531191028128656 (see above)
    // t+1: s = 12, τ = 11, e = 0.5, κ = 0.2 → Φ = [[2, −11], [−0.5, −0.04]]
    // cruise: 2(1 − ξ) − 0.0025·11·(1 + ξ) − 0.02·0.5 − 0.2·0.04 = 1.9545 − 2.0275 ξ = 1.3557551019046914
    // terminal: success, +50
    let cfg = RewardConfig::default();
    let prev = info(10.0, 10, 1.0, 0.5, EndReason::Running);
    let next = info(12.0, 11, 0.5, 0.2, EndReason::Success);
    let model = RewardModel::new(cfg.clone()).unwrap();
    let s = model
        .step(&prev, &next, &ContextSource::Phase(Phase::Cruise))
        .unwrap();
    close(s.xi, 0.295_311_910_281_286_56);
    assert_eq!(s.phi, Phi::new(2.0, 11.0, 0.5, 0.2));
    close(s.shaping, 1.355_755_101_904_691_4);
    assert_eq!(s.terminal, 50.0);
    close(s.total, 51.355_755_101_904_69);
    // the same step as a distribution equals the hard label
    let d = model
        .step(
            &prev,
            &next,
            &ContextSource::Probabilities(Phase::Cruise.one_hot()),
        )
        .unwrap();
    assert_eq!(d, s);
    // static baseline: 1.833 + 50, and an unsafe end costs 50 for every method
    let st = step_reward(&prev, &next, &ContextSource::Static, &cfg).unwrap();
    close(st.total, 51.833);
    let unsafe_next = StepInfo {
        end: EndReason::UnsafeForce,
        ..next.clone()
    };
    close(
        step_reward(&prev, &unsafe_next, &ContextSource::Static, &cfg)
            .unwrap()
            .total,
        1.833 - 50.0,
    );
    let trunc = StepInfo {
        end: EndReason::StepLimit,
        ..next
    };
    assert_eq!(
        step_reward(&prev, &trunc, &ContextSource::Static, &cfg)
            .unwrap()
            .terminal,
        0.0
    );
}
