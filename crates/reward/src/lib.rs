//! vlpr-reward: the VL-PR context-aware reward (paper, Methodology C), the static reward of the
//! baselines, the shared terminal terms, the privileged oracle phase labeller and the
//! observable-feature rule classifier.
//!
//! The reward of a step from t to t+1 is
//!
//! * Φ(s_t, a_t, s_{t+1}) = [[s_{t+1} − s_t, −τ_{t+1}], [−e_{t+1}, −κ²_{t+1}]] ([`Phi`]),
//! * ξ_t = 1 − exp(−(λ_τ τ_t + λ_e e_t + λ_κ κ_t²)) ([`risk`]) — note ξ uses the values at **t**
//!   while Φ uses those at **t+1**, as in the paper,
//! * W_g(ξ_t), the paper's four phase matrices built from base weights w0 ([`weights`]),
//! * r_t = Σ_g p_g ⟨W_g(ξ_t), Φ⟩_F ([`context_reward`]), or ⟨W_static, Φ⟩_F for the baselines
//!   ([`static_reward`]), plus a terminal term shared by every method ([`terminal_reward`]).
//!
//! All constants live in [`RewardConfig`], loaded from TOML; the shipped defaults are
//! `crates/reward/reward.toml` ([`DEFAULT_TOML`]). Dependency direction: this crate reads
//! [`vlpr_sim::StepInfo`]; the simulator knows nothing about reward weights. See `docs/reward.md`.
//!
//! # Example
//!
//! ```
//! use vlpr_reward::{context_reward, risk, weights, Phase, Phi, RewardConfig};
//!
//! # fn main() -> Result<(), vlpr_reward::RewardError> {
//! let cfg = RewardConfig::from_toml_str("[risk]\nlambda_tau = 0.02\nlambda_e = 0.3\nlambda_kappa = 1.0\n")?;
//! // State at t: 10 contact steps, 1 mm off the centreline, straight tip.
//! let xi = risk(10.0, 1.0, 0.0, &cfg.risk)?; // 1 - exp(-0.5)
//! assert!((xi - 0.393_469_340_287_366_6).abs() < 1e-12);
//! // Step to t+1: advanced 2 mm, one more contact step, 0.5 mm off, curvature 0.1/mm.
//! let phi = Phi::new(2.0, 11.0, 0.5, 0.1);
//! // The MLLM is 70 % sure this is cruise, 30 % bifurcation.
//! let r = context_reward(&[0.7, 0.3, 0.0, 0.0], &phi, xi, &cfg)?;
//! let by_hand = 0.7 * vlpr_reward::frobenius(&weights(Phase::Cruise, xi, &cfg)?, &phi.0)
//!     + 0.3 * vlpr_reward::frobenius(&weights(Phase::Bifurcation, xi, &cfg)?, &phi.0);
//! assert!((r - by_hand).abs() < 1e-12);
//! // Retraction never rewards progress.
//! assert_eq!(weights(Phase::Retraction, xi, &cfg)?[0][0], 0.0);
//! # Ok(())
//! # }
//! ```
#![warn(missing_docs)]
// No panicking index on library paths (issue 10): tests, benches and examples may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]

pub mod batch;
mod config;
mod episode;
mod error;
mod oracle;
mod phase;
mod reward;
mod rule;

pub use batch::{ContextBatch, EpisodeEnv, EpisodeStep, Fault, ObservationSource, render_seed};
pub use config::{
    BaseWeights, DEFAULT_TOML, OracleParams, PhaseWeights, RewardConfig, RiskParams, RuleParams,
    TerminalParams,
};
pub use episode::{Context, ContextStep, EpisodeError, PhaseTracker, rule_input};
pub use error::RewardError;
pub use oracle::OracleLabeller;
pub use phase::Phase;
pub use reward::{
    ContextSource, PROB_SUM_TOLERANCE, Phi, RewardModel, StepReward, check_distribution,
    context_reward, context_reward_batch, frobenius, risk, risk_batch, risk_from_step,
    static_reward, step_reward, terminal_reward, weights,
};
pub use rule::{RuleClassifier, RuleInput};
