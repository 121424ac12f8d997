//! Φ, the risk indicator ξ, the phase weights W_g(ξ), the context-aware reward r_t, the static
//! baseline reward and the shared terminal terms.
//!
//! Time convention (the paper's): Φ(s_t, a_t, s_{t+1}) uses the state *after* the action,
//! (s_{t+1} − s_t, τ_{t+1}, e_{t+1}, κ_{t+1}), while ξ_t uses the state *before* it, (τ_t, e_t, κ_t).
//! With two consecutive [`StepInfo`]s, Φ comes from `next` (and `prev` for the progress
//! difference) and ξ from `prev`.

use vlpr_sim::{EndReason, StepInfo};

use crate::{BaseWeights, Phase, RewardConfig, RewardError, RiskParams};

/// Tolerance on Σ p_g = 1.
pub const PROB_SUM_TOLERANCE: f64 = 1e-5;

/// The 2×2 reward-component matrix Φ = [[φ_prog, φ_safe], [φ_dev, φ_bend]]
/// = [[s_{t+1} − s_t, −τ_{t+1}], [−e_{t+1}, −κ²_{t+1}]].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Phi(pub [[f64; 2]; 2]);

impl Phi {
    /// Φ from the raw quantities at t+1: progress s_{t+1} − s_t (mm), contact count τ_{t+1},
    /// deviation e_{t+1} (mm) and curvature κ_{t+1} (1/mm).
    pub fn new(progress_delta_mm: f64, tau: f64, deviation_mm: f64, curvature_per_mm: f64) -> Self {
        Phi([
            [progress_delta_mm, -tau],
            [-deviation_mm, -curvature_per_mm * curvature_per_mm],
        ])
    }

    /// Φ(s_t, a_t, s_{t+1}) from the step infos at t (`prev`) and t+1 (`next`): progress is
    /// `next.progress_mm − prev.progress_mm`, the other three entries are `next`'s
    /// `contact_steps`, `deviation_mm` and `curvature_per_mm`.
    pub fn from_step(prev: &StepInfo, next: &StepInfo) -> Self {
        Self::new(
            next.progress_mm - prev.progress_mm,
            f64::from(next.contact_steps),
            next.deviation_mm,
            next.curvature_per_mm,
        )
    }

    /// φ_prog = s_{t+1} − s_t, mm.
    pub fn prog(&self) -> f64 {
        self.0[0][0]
    }
    /// φ_safe = −τ_{t+1}.
    pub fn safe(&self) -> f64 {
        self.0[0][1]
    }
    /// φ_dev = −e_{t+1}, mm.
    pub fn dev(&self) -> f64 {
        self.0[1][0]
    }
    /// φ_bend = −κ²_{t+1}, 1/mm².
    pub fn bend(&self) -> f64 {
        self.0[1][1]
    }
}

impl From<[[f64; 2]; 2]> for Phi {
    fn from(m: [[f64; 2]; 2]) -> Self {
        Phi(m)
    }
}

/// Frobenius inner product ⟨A, B⟩_F = Σ_ij A_ij B_ij.
pub fn frobenius(a: &[[f64; 2]; 2], b: &[[f64; 2]; 2]) -> f64 {
    a[0][0] * b[0][0] + a[0][1] * b[0][1] + a[1][0] * b[1][0] + a[1][1] * b[1][1]
}

fn field(name: &str, row: Option<usize>) -> String {
    match row {
        Some(r) => format!("{name}[{r}]"),
        None => name.to_owned(),
    }
}

fn finite(name: &str, row: Option<usize>, value: f64) -> Result<f64, RewardError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(RewardError::NonFinite {
            field: field(name, row),
            value,
        })
    }
}

fn risk_at(
    tau: f64,
    e: f64,
    kappa: f64,
    params: &RiskParams,
    row: Option<usize>,
) -> Result<f64, RewardError> {
    params.validate()?;
    for (name, v) in [("tau", tau), ("e", e)] {
        finite(name, row, v)?;
        if v < 0.0 {
            return Err(RewardError::OutOfRange {
                field: field(name, row),
                value: v,
                expected: "[0, inf)",
            });
        }
    }
    finite("kappa", row, kappa)?;
    let x = params.lambda_tau * tau + params.lambda_e * e + params.lambda_kappa * kappa * kappa;
    // x is finite unless the terms overflow; an infinite x means "certain risk", xi = 1.
    if x.is_nan() {
        return Err(RewardError::NonFinite {
            field: field("risk exponent", row),
            value: x,
        });
    }
    Ok(-(-x).exp_m1())
}

/// The risk indicator ξ_t = 1 − exp(−(λ_τ τ_t + λ_e e_t + λ_κ κ_t²)) from the values at t
/// (contact steps τ_t ≥ 0, deviation e_t ≥ 0 in mm, curvature κ_t in 1/mm).
///
/// ξ ∈ [0, 1): it is 0 for zero inputs and rises to 1; in f64 it rounds to exactly 1.0 once the
/// exponent passes about 37. Errors on non-finite or negative τ/e, non-finite κ, or bad λ.
pub fn risk(tau: f64, e: f64, kappa: f64, params: &RiskParams) -> Result<f64, RewardError> {
    risk_at(tau, e, kappa, params, None)
}

/// ξ_t from the step info at t (`contact_steps`, `deviation_mm`, `curvature_per_mm`).
pub fn risk_from_step(info_t: &StepInfo, params: &RiskParams) -> Result<f64, RewardError> {
    risk(
        f64::from(info_t.contact_steps),
        info_t.deviation_mm,
        info_t.curvature_per_mm,
        params,
    )
}

fn check_len(name: &'static str, got: usize, expected: usize) -> Result<(), RewardError> {
    if got == expected {
        Ok(())
    } else {
        Err(RewardError::LengthMismatch {
            name,
            got,
            expected,
        })
    }
}

/// [`risk`] over rows: `out[i] = ξ(tau[i], e[i], kappa[i])`. All slices must have one length;
/// errors name the row (`tau[3]`).
pub fn risk_batch(
    tau: &[f64],
    e: &[f64],
    kappa: &[f64],
    params: &RiskParams,
    out: &mut [f64],
) -> Result<(), RewardError> {
    let n = tau.len();
    check_len("e", e.len(), n)?;
    check_len("kappa", kappa.len(), n)?;
    check_len("out", out.len(), n)?;
    let rows = out.iter_mut().zip(tau).zip(e).zip(kappa);
    for (i, (((o, &tau), &e), &kappa)) in rows.enumerate() {
        *o = risk_at(tau, e, kappa, params, Some(i))?;
    }
    Ok(())
}

fn check_xi(xi: f64, row: Option<usize>) -> Result<f64, RewardError> {
    finite("xi", row, xi)?;
    if !(0.0..=1.0).contains(&xi) {
        return Err(RewardError::OutOfRange {
            field: field("xi", row),
            value: xi,
            expected: "[0, 1]",
        });
    }
    Ok(xi)
}

/// The paper's W_g(ξ) for base weights `w0`, without input checks.
fn weights_unchecked(phase: Phase, xi: f64, w0: &BaseWeights) -> [[f64; 2]; 2] {
    let down = 1.0 - xi;
    let up = 1.0 + xi;
    match phase {
        Phase::Cruise => [[w0.prog * down, w0.safe * up], [w0.dev, w0.bend]],
        Phase::Bifurcation | Phase::FinalAlign => {
            [[w0.prog * down, w0.safe * up], [w0.dev * up, w0.bend * up]]
        }
        Phase::Retraction => [[0.0, w0.safe * up], [w0.dev * up, w0.bend * up]],
    }
}

fn weights_at(
    phase: Phase,
    xi: f64,
    cfg: &RewardConfig,
    row: Option<usize>,
) -> Result<[[f64; 2]; 2], RewardError> {
    let xi = check_xi(xi, row)?;
    let w = weights_unchecked(phase, xi, cfg.weights.get(phase));
    for (v, name) in w.iter().flatten().zip(["prog", "safe", "dev", "bend"]) {
        if !v.is_finite() {
            return Err(RewardError::NonFinite {
                field: format!("weights.{phase}.{name}"),
                value: *v,
            });
        }
    }
    Ok(w)
}

/// The weight matrix W_g(ξ) of the paper for phase `g`, laid out like Φ:
///
/// | phase        | prog          | safe          | dev           | bend          |
/// |--------------|---------------|---------------|---------------|---------------|
/// | cruise       | w0·(1 − ξ)    | w0·(1 + ξ)    | w0            | w0            |
/// | bifurcation  | w0·(1 − ξ)    | w0·(1 + ξ)    | w0·(1 + ξ)    | w0·(1 + ξ)    |
/// | retraction   | 0             | w0·(1 + ξ)    | w0·(1 + ξ)    | w0·(1 + ξ)    |
/// | final_align  | w0·(1 − ξ)    | w0·(1 + ξ)    | w0·(1 + ξ)    | w0·(1 + ξ)    |
///
/// with w0 the phase's base weights from `cfg.weights`. ξ must be finite and in [0, 1].
pub fn weights(phase: Phase, xi: f64, cfg: &RewardConfig) -> Result<[[f64; 2]; 2], RewardError> {
    weights_at(phase, xi, cfg, None)
}

/// Checks that `p` is a distribution: finite, non-negative, |Σ p − 1| ≤ 1e-5. `row` names it in the error.
pub fn check_distribution(p: &[f64; 4], row: usize) -> Result<(), RewardError> {
    let sum: f64 = p.iter().sum();
    let min = p.iter().copied().fold(f64::INFINITY, f64::min);
    let ok =
        p.iter().all(|v| v.is_finite() && *v >= 0.0) && (sum - 1.0).abs() <= PROB_SUM_TOLERANCE;
    if ok {
        Ok(())
    } else {
        // `f64::min` skips NaN; report NaN as the min so the message shows it.
        let min = if p.iter().any(|v| v.is_nan()) {
            f64::NAN
        } else {
            min
        };
        Err(RewardError::NotADistribution { row, sum, min })
    }
}

fn check_phi(phi: &[[f64; 2]; 2], row: Option<usize>) -> Result<(), RewardError> {
    for (i, r) in phi.iter().enumerate() {
        for (j, v) in r.iter().enumerate() {
            if !v.is_finite() {
                let base = match row {
                    Some(k) => format!("phi[{k}]"),
                    None => "phi".to_owned(),
                };
                return Err(RewardError::NonFinite {
                    field: format!("{base}[{i}][{j}]"),
                    value: *v,
                });
            }
        }
    }
    Ok(())
}

fn context_reward_at(
    p: &[f64; 4],
    phi: &[[f64; 2]; 2],
    xi: f64,
    cfg: &RewardConfig,
    row: Option<usize>,
) -> Result<f64, RewardError> {
    check_distribution(p, row.unwrap_or(0))?;
    check_phi(phi, row)?;
    let mut r = 0.0;
    // `p` is in index order, as `Phase::ALL` is.
    for (phase, &pg) in Phase::ALL.into_iter().zip(p) {
        if pg != 0.0 {
            r += pg * frobenius(&weights_at(phase, xi, cfg, row)?, phi);
        } else {
            // Still validate ξ and the weights so a bad input never passes silently.
            weights_at(phase, xi, cfg, row)?;
        }
    }
    finite("reward", row, r)
}

/// The context-aware reward r_t = Σ_g p_g ⟨W_g(ξ_t), Φ⟩_F.
///
/// `p` is indexed in [`Phase`] order and must be a distribution (finite, ≥ 0, summing to 1 within
/// 1e-5); Φ must be finite; ξ finite in [0, 1].
pub fn context_reward(
    p: &[f64; 4],
    phi: &Phi,
    xi: f64,
    cfg: &RewardConfig,
) -> Result<f64, RewardError> {
    context_reward_at(p, &phi.0, xi, cfg, None)
}

/// [`context_reward`] over rows: `out[i] = r(probs[i], phi[i], xi[i])`. All slices must have one
/// length; errors name the offending row.
pub fn context_reward_batch(
    probs: &[[f64; 4]],
    phi: &[[[f64; 2]; 2]],
    xi: &[f64],
    cfg: &RewardConfig,
    out: &mut [f64],
) -> Result<(), RewardError> {
    let n = probs.len();
    check_len("phi", phi.len(), n)?;
    check_len("xi", xi.len(), n)?;
    check_len("out", out.len(), n)?;
    let rows = out.iter_mut().zip(probs).zip(phi).zip(xi);
    for (i, (((o, p), phi), &xi)) in rows.enumerate() {
        *o = context_reward_at(p, phi, xi, cfg, Some(i))?;
    }
    Ok(())
}

/// The static reward of the baselines: ⟨W_static, Φ⟩_F with the one fixed `cfg.static_weights`
/// (no ξ scaling, no phase).
pub fn static_reward(phi: &Phi, cfg: &RewardConfig) -> Result<f64, RewardError> {
    check_phi(&phi.0, None)?;
    finite(
        "reward",
        None,
        frobenius(&cfg.static_weights.matrix(), &phi.0),
    )
}

/// The terminal term, shared by every method: `+success_bonus` on success, `−failure_penalty` on an
/// unsafe end (force or penetration), 0 while running and on truncation (step limit, divergence).
pub fn terminal_reward(end: EndReason, cfg: &RewardConfig) -> f64 {
    match end {
        EndReason::Success => cfg.terminal.success_bonus,
        EndReason::UnsafeForce | EndReason::UnsafePenetration => -cfg.terminal.failure_penalty,
        EndReason::Running | EndReason::StepLimit | EndReason::Diverged => 0.0,
    }
}

/// Where the phase context of a step comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ContextSource {
    /// The static baseline: one fixed W, no phase.
    Static,
    /// A distribution over the phases (MLLM or a learned classifier), in [`Phase`] order.
    Probabilities([f64; 4]),
    /// A hard label (oracle or rule classifier): the one-hot distribution.
    Phase(Phase),
}

/// The reward of one step, with its parts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReward {
    /// Φ(s_t, a_t, s_{t+1}).
    pub phi: Phi,
    /// ξ_t (computed for every source; unused by [`ContextSource::Static`]).
    pub xi: f64,
    /// The shaping part: r_t (context) or ⟨W_static, Φ⟩ (static).
    pub shaping: f64,
    /// The terminal term of `next.end`.
    pub terminal: f64,
    /// `shaping + terminal`.
    pub total: f64,
}

/// The full per-step reward for a context source: Φ from (`prev`, `next`), ξ from `prev`, the
/// shaping term of the source, plus the terminal term of `next.end`.
pub fn step_reward(
    prev: &StepInfo,
    next: &StepInfo,
    source: &ContextSource,
    cfg: &RewardConfig,
) -> Result<StepReward, RewardError> {
    let phi = Phi::from_step(prev, next);
    let xi = risk_from_step(prev, &cfg.risk)?;
    let shaping = match source {
        ContextSource::Static => static_reward(&phi, cfg)?,
        ContextSource::Probabilities(p) => context_reward(p, &phi, xi, cfg)?,
        ContextSource::Phase(g) => context_reward(&g.one_hot(), &phi, xi, cfg)?,
    };
    let terminal = terminal_reward(next.end, cfg);
    Ok(StepReward {
        phi,
        xi,
        shaping,
        terminal,
        total: shaping + terminal,
    })
}

/// A validated config bundled with the per-step reward computation.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RewardModel {
    cfg: RewardConfig,
}

impl RewardModel {
    /// Validates `cfg` and wraps it.
    pub fn new(cfg: RewardConfig) -> Result<Self, RewardError> {
        cfg.validate()?;
        Ok(Self { cfg })
    }

    /// The config.
    pub fn config(&self) -> &RewardConfig {
        &self.cfg
    }

    /// See [`step_reward`].
    pub fn step(
        &self,
        prev: &StepInfo,
        next: &StepInfo,
        source: &ContextSource,
    ) -> Result<StepReward, RewardError> {
        step_reward(prev, next, source, &self.cfg)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn cfg() -> RewardConfig {
        RewardConfig::default()
    }

    fn phase() -> impl Strategy<Value = Phase> {
        (0usize..4).prop_map(|i| Phase::from_index(i).unwrap_or(Phase::Cruise))
    }

    fn phi() -> impl Strategy<Value = Phi> {
        (-3.0f64..3.0, 0.0f64..100.0, 0.0f64..3.0, 0.0f64..1.0)
            .prop_map(|(ds, t, e, k)| Phi::new(ds, t, e, k))
    }

    fn dist() -> impl Strategy<Value = [f64; 4]> {
        prop::array::uniform4(0.0f64..1.0).prop_filter_map("non-zero", |a| {
            let s: f64 = a.iter().sum();
            (s > 1e-3).then(|| a.map(|v| v / s))
        })
    }

    proptest! {
        #[test]
        fn one_hot_gives_exactly_the_inner_product(g in phase(), phi in phi(), xi in 0.0f64..1.0) {
            let r = context_reward(&g.one_hot(), &phi, xi, &cfg()).unwrap();
            let w = weights(g, xi, &cfg()).unwrap();
            prop_assert_eq!(r, frobenius(&w, &phi.0));
        }

        #[test]
        fn reward_is_linear_in_p(p in dist(), q in dist(), a in 0.0f64..1.0, phi in phi(), xi in 0.0f64..1.0) {
            let c = cfg();
            let mix: [f64; 4] = std::array::from_fn(|i| a * p[i] + (1.0 - a) * q[i]);
            let lhs = context_reward(&mix, &phi, xi, &c).unwrap();
            let rhs = a * context_reward(&p, &phi, xi, &c).unwrap()
                + (1.0 - a) * context_reward(&q, &phi, xi, &c).unwrap();
            prop_assert!((lhs - rhs).abs() <= 1e-9 * (1.0 + lhs.abs()), "{lhs} vs {rhs}");
            // and equal to the explicit sum over phases
            let sum: f64 = Phase::ALL.iter()
                .map(|g| p[g.index()] * frobenius(&weights(*g, xi, &c).unwrap(), &phi.0)).sum();
            let r = context_reward(&p, &phi, xi, &c).unwrap();
            prop_assert!((r - sum).abs() <= 1e-12 * (1.0 + r.abs()));
        }

        #[test]
        fn retraction_never_rewards_progress(phi in phi(), extra in 0.0f64..10.0, xi in 0.0f64..=1.0) {
            let c = cfg();
            let w = weights(Phase::Retraction, xi, &c).unwrap();
            prop_assert_eq!(w[0][0], 0.0);
            let p = Phase::Retraction.one_hot();
            let more = Phi([[phi.prog().abs() + extra, phi.safe()], [phi.dev(), phi.bend()]]);
            let base = context_reward(&p, &phi, xi, &c).unwrap();
            let bigger = context_reward(&p, &more, xi, &c).unwrap();
            prop_assert!(bigger <= base, "{bigger} > {base}");
            prop_assert_eq!(bigger, base);
        }

        #[test]
        fn retraction_ignores_progress_even_with_nonzero_base(xi in 0.0f64..=1.0, w in 0.0f64..10.0) {
            let mut c = cfg();
            c.weights.retraction.prog = w;
            prop_assert_eq!(weights(Phase::Retraction, xi, &c).unwrap()[0][0], 0.0);
        }

        #[test]
        fn xi_in_unit_interval_and_monotone(
            tau in 0.0f64..100.0, e in 0.0f64..3.0, k in -1.0f64..1.0,
            dt in 0.0f64..10.0, de in 0.0f64..3.0, dk in 0.0f64..1.0,
        ) {
            let r = RiskParams::default();
            let xi = risk(tau, e, k, &r).unwrap();
            prop_assert!((0.0..1.0).contains(&xi), "xi = {xi}");
            prop_assert!(risk(tau + dt, e, k, &r).unwrap() >= xi);
            prop_assert!(risk(tau, e + de, k, &r).unwrap() >= xi);
            // non-decreasing in |kappa| (kappa enters squared)
            let k2 = k.abs() + dk;
            prop_assert!(risk(tau, e, k2, &r).unwrap() >= xi);
        }

        #[test]
        fn xi_monotone_for_any_non_negative_lambdas(
            lt in 0.0f64..1.0, le in 0.0f64..1.0, lk in 0.0f64..1.0,
            tau in 0.0f64..50.0, e in 0.0f64..3.0, k in 0.0f64..1.0, d in 0.0f64..5.0,
        ) {
            let r = RiskParams { lambda_tau: lt, lambda_e: le, lambda_kappa: lk };
            let xi = risk(tau, e, k, &r).unwrap();
            // xi < 1 exactly while the exponent is moderate; f64 rounds it to 1.0 past ~37.
            let x = lt * tau + le * e + lk * k * k;
            prop_assert!((0.0..=1.0).contains(&xi));
            prop_assert!(x > 30.0 || xi < 1.0, "xi = {xi} at exponent {x}");
            prop_assert!(risk(tau + d, e, k, &r).unwrap() >= xi);
            prop_assert!(risk(tau, e + d, k, &r).unwrap() >= xi);
            prop_assert!(risk(tau, e, k + d, &r).unwrap() >= xi);
        }

        #[test]
        fn weights_scale_as_the_paper_says(g in phase(), xi in 0.0f64..=1.0) {
            let c = cfg();
            let w0 = c.weights.get(g);
            let w = weights(g, xi, &c).unwrap();
            let (down, up) = (1.0 - xi, 1.0 + xi);
            let expect = match g {
                Phase::Cruise => [[w0.prog * down, w0.safe * up], [w0.dev, w0.bend]],
                Phase::Bifurcation | Phase::FinalAlign =>
                    [[w0.prog * down, w0.safe * up], [w0.dev * up, w0.bend * up]],
                Phase::Retraction => [[0.0, w0.safe * up], [w0.dev * up, w0.bend * up]],
            };
            prop_assert_eq!(w, expect);
            // at xi = 0 every entry (but retraction's prog) is the base weight
            let w_zero = weights(g, 0.0, &c).unwrap();
            let base = w0.matrix();
            prop_assert_eq!(w_zero[0][1], base[0][1]);
            prop_assert_eq!(w_zero[1], base[1]);
            // prog never increases with risk, safe never decreases
            prop_assert!(w[0][0] <= w_zero[0][0]);
            prop_assert!(w[0][1] >= w_zero[0][1]);
        }

        #[test]
        fn batch_equals_scalar(rows in prop::collection::vec((dist(), phi(), 0.0f64..1.0), 0..16)) {
            let c = cfg();
            let probs: Vec<[f64; 4]> = rows.iter().map(|r| r.0).collect();
            let phis: Vec<[[f64; 2]; 2]> = rows.iter().map(|r| r.1 .0).collect();
            let xis: Vec<f64> = rows.iter().map(|r| r.2).collect();
            let mut out = vec![0.0; rows.len()];
            context_reward_batch(&probs, &phis, &xis, &c, &mut out).unwrap();
            for (i, r) in rows.iter().enumerate() {
                prop_assert_eq!(out[i], context_reward(&r.0, &r.1, r.2, &c).unwrap());
            }
        }
    }

    #[test]
    fn batch_errors_name_the_row() {
        let c = cfg();
        let probs = [[1.0, 0.0, 0.0, 0.0], [0.5, 0.4, 0.0, 0.0]];
        let phis = [Phi::new(1.0, 2.0, 0.5, 0.1).0; 2];
        let mut out = [0.0; 2];
        let err = context_reward_batch(&probs, &phis, &[0.1, 0.1], &c, &mut out).unwrap_err();
        assert!(
            matches!(err, RewardError::NotADistribution { row: 1, sum, .. } if (sum - 0.9).abs() < 1e-12),
            "{err}"
        );

        let probs = [[1.0, 0.0, 0.0, 0.0]; 3];
        let mut phis = [Phi::new(1.0, 2.0, 0.5, 0.1).0; 3];
        phis[2][1][0] = f64::NAN;
        let mut out = [0.0; 3];
        let err = context_reward_batch(&probs, &phis, &[0.1; 3], &c, &mut out).unwrap_err();
        assert!(
            matches!(&err, RewardError::NonFinite { field, .. } if field == "phi[2][1][0]"),
            "{err}"
        );

        let err = context_reward_batch(
            &probs,
            &[Phi::default().0; 3],
            &[0.1, f64::INFINITY, 0.1],
            &c,
            &mut out,
        )
        .unwrap_err();
        assert!(
            matches!(&err, RewardError::NonFinite { field, .. } if field == "xi[1]"),
            "{err}"
        );

        let err = context_reward_batch(&probs, &[Phi::default().0; 2], &[0.1; 3], &c, &mut out)
            .unwrap_err();
        assert!(
            matches!(
                err,
                RewardError::LengthMismatch {
                    name: "phi",
                    got: 2,
                    expected: 3
                }
            ),
            "{err}"
        );

        let mut xi = [0.0; 2];
        let err = risk_batch(&[1.0, -1.0], &[0.0; 2], &[0.0; 2], &c.risk, &mut xi).unwrap_err();
        assert!(
            matches!(&err, RewardError::OutOfRange { field, .. } if field == "tau[1]"),
            "{err}"
        );
    }

    #[test]
    fn bad_probabilities_are_rejected() {
        let c = cfg();
        let phi = Phi::new(1.0, 0.0, 0.0, 0.0);
        for p in [
            [0.5, 0.5, 0.5, 0.0],
            [1.2, -0.2, 0.0, 0.0],
            [f64::NAN, 0.0, 0.0, 1.0],
            [0.0; 4],
            [f64::INFINITY, 0.0, 0.0, 0.0],
        ] {
            let err = context_reward(&p, &phi, 0.0, &c).unwrap_err();
            assert!(
                matches!(err, RewardError::NotADistribution { row: 0, .. }),
                "{p:?}: {err}"
            );
        }
        // within tolerance is fine
        assert!(context_reward(&[0.25, 0.25, 0.25, 0.25 + 5e-6], &phi, 0.0, &c).is_ok());
    }

    #[test]
    fn bad_inputs_are_errors_not_nan() {
        let c = cfg();
        let p = Phase::Cruise.one_hot();
        assert!(matches!(
            risk(f64::NAN, 0.0, 0.0, &c.risk),
            Err(RewardError::NonFinite { .. })
        ));
        assert!(matches!(
            risk(0.0, -1.0, 0.0, &c.risk),
            Err(RewardError::OutOfRange { .. })
        ));
        let neg = RiskParams {
            lambda_e: -0.1,
            ..RiskParams::default()
        };
        assert!(matches!(
            risk(0.0, 0.0, 0.0, &neg),
            Err(RewardError::NegativeLambda { .. })
        ));
        assert!(matches!(
            weights(Phase::Cruise, 1.5, &c),
            Err(RewardError::OutOfRange { .. })
        ));
        assert!(matches!(
            weights(Phase::Cruise, -0.1, &c),
            Err(RewardError::OutOfRange { .. })
        ));
        let nan_phi = Phi::new(f64::NAN, 0.0, 0.0, 0.0);
        assert!(matches!(
            context_reward(&p, &nan_phi, 0.0, &c),
            Err(RewardError::NonFinite { .. })
        ));
        assert!(matches!(
            static_reward(&nan_phi, &c),
            Err(RewardError::NonFinite { .. })
        ));
        let mut broken = cfg();
        broken.weights.cruise.dev = f64::NAN;
        let err = weights(Phase::Cruise, 0.2, &broken).unwrap_err();
        assert!(
            matches!(&err, RewardError::NonFinite { field, .. } if field == "weights.cruise.dev"),
            "{err}"
        );
        assert!(RewardModel::new(broken).is_err());
        // a huge exponent saturates to xi = 1, not NaN
        assert_eq!(risk(1e300, 1e300, 1e300, &c.risk).unwrap(), 1.0);
    }

    #[test]
    fn terminal_terms() {
        let c = cfg();
        assert_eq!(terminal_reward(EndReason::Success, &c), 50.0);
        assert_eq!(terminal_reward(EndReason::UnsafeForce, &c), -50.0);
        assert_eq!(terminal_reward(EndReason::UnsafePenetration, &c), -50.0);
        assert_eq!(terminal_reward(EndReason::StepLimit, &c), 0.0);
        assert_eq!(terminal_reward(EndReason::Running, &c), 0.0);
    }
}
