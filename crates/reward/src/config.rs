//! All constants of the reward, the oracle labeller and the rule classifier, loaded from TOML.
//!
//! The shipped default file `crates/reward/reward.toml` is embedded as [`DEFAULT_TOML`] and equals
//! [`RewardConfig::default`] (tested). Every section has `#[serde(default)]`, so a file may give only
//! the sections it changes; unknown keys are rejected. A phase table under `[weights]` (and the
//! `[static_weights]` table), when present, must give all four entries.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::{Phase, RewardError};

/// The shipped default config, verbatim (`crates/reward/reward.toml`).
pub const DEFAULT_TOML: &str = include_str!("../reward.toml");

/// The whole reward configuration.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// λ coefficients of the risk indicator ξ.
    pub risk: RiskParams,
    /// Base weights w0 per phase.
    pub weights: PhaseWeights,
    /// The one fixed W of the static-reward baselines.
    pub static_weights: BaseWeights,
    /// Terminal terms shared by every method.
    pub terminal: TerminalParams,
    /// Thresholds of the privileged oracle labeller.
    pub oracle: OracleParams,
    /// Thresholds of the observable-feature rule classifier.
    pub rule: RuleParams,
}

/// λ_τ, λ_e, λ_κ of ξ_t = 1 − exp(−(λ_τ τ_t + λ_e e_t + λ_κ κ_t²)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RiskParams {
    /// λ_τ, per contact step.
    pub lambda_tau: f64,
    /// λ_e, per mm of centreline deviation.
    pub lambda_e: f64,
    /// λ_κ, per (1/mm)² of squared tip-trajectory curvature.
    pub lambda_kappa: f64,
}

/// The four base weights (w0_prog, w0_safe, w0_dev, w0_bend) of one W matrix, all ≥ 0.
///
/// Φ already carries the signs (−τ, −e, −κ²), so positive weights make them penalties.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaseWeights {
    /// Weight of the progress term s_{t+1} − s_t (per mm).
    pub prog: f64,
    /// Weight of the contact term −τ_{t+1} (per contact step).
    pub safe: f64,
    /// Weight of the deviation term −e_{t+1} (per mm).
    pub dev: f64,
    /// Weight of the bending term −κ²_{t+1} (per (1/mm)²).
    pub bend: f64,
}

impl BaseWeights {
    /// As a 2×2 matrix laid out like Φ: [[prog, safe], [dev, bend]].
    pub fn matrix(&self) -> [[f64; 2]; 2] {
        [[self.prog, self.safe], [self.dev, self.bend]]
    }
}

/// Base weights w0 for each phase.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhaseWeights {
    /// w0 of cruise.
    pub cruise: BaseWeights,
    /// w0 of bifurcation.
    pub bifurcation: BaseWeights,
    /// w0 of retraction (its `prog` is unused: the paper's W_retraction has 0 there).
    pub retraction: BaseWeights,
    /// w0 of final_align.
    pub final_align: BaseWeights,
}

impl PhaseWeights {
    /// The base weights of one phase.
    pub fn get(&self, phase: Phase) -> &BaseWeights {
        match phase {
            Phase::Cruise => &self.cruise,
            Phase::Bifurcation => &self.bifurcation,
            Phase::Retraction => &self.retraction,
            Phase::FinalAlign => &self.final_align,
        }
    }
}

/// Terminal terms, not in the paper, shared by every method (context-aware and static).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TerminalParams {
    /// Added on [`vlpr_sim::EndReason::Success`].
    pub success_bonus: f64,
    /// Subtracted on an unsafe end (force or penetration); a magnitude, ≥ 0.
    pub failure_penalty: f64,
}

/// Thresholds of [`crate::OracleLabeller`] (privileged sim state).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OracleParams {
    /// k: consecutive steps of tip wall contact with stalled progress that mean "stuck".
    pub stuck_contact_steps: u32,
    /// Progress per step below which the tip counts as stalled, mm.
    pub stall_progress_mm: f64,
    /// Inserted length per step above which buckling is checked, mm.
    pub buckle_insert_mm: f64,
    /// Buckling when progress_delta < this fraction of inserted_delta.
    pub buckle_advance_fraction: f64,
    /// final_align when the remaining path length is below this, mm.
    pub final_align_remaining_mm: f64,
    /// bifurcation when the next bifurcation is at most this far ahead, mm.
    pub bifurcation_ahead_mm: f64,
    /// bifurcation when the last bifurcation is at most this far behind, mm.
    pub bifurcation_after_mm: f64,
}

/// Thresholds of [`crate::RuleClassifier`] (observable features only).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RuleParams {
    /// retraction when deviation_mm > this factor × local lumen radius.
    pub deviation_lumen_factor: f64,
    /// The follow check applies only when the commanded insertion exceeds this, mm.
    pub follow_min_insert_mm: f64,
    /// retraction when tip_advance_mm < this fraction × commanded_insert_mm.
    pub follow_fraction: f64,
    /// final_align when the remaining path length is below this, mm.
    pub final_align_remaining_mm: f64,
    /// bifurcation when the next bifurcation is at most this far ahead, mm.
    pub bifurcation_ahead_mm: f64,
    /// bifurcation when the last bifurcation is at most this far behind, mm.
    pub bifurcation_after_mm: f64,
}

impl Default for RiskParams {
    fn default() -> Self {
        Self {
            lambda_tau: 0.005,
            lambda_e: 0.05,
            lambda_kappa: 1.0,
        }
    }
}

impl Default for PhaseWeights {
    fn default() -> Self {
        Self {
            cruise: BaseWeights {
                prog: 1.0,
                safe: 0.0025,
                dev: 0.02,
                bend: 0.2,
            },
            bifurcation: BaseWeights {
                prog: 0.6,
                safe: 0.005,
                dev: 0.06,
                bend: 0.5,
            },
            retraction: BaseWeights {
                prog: 0.0,
                safe: 0.005,
                dev: 0.04,
                bend: 0.3,
            },
            final_align: BaseWeights {
                prog: 0.5,
                safe: 0.004,
                dev: 0.1,
                bend: 0.5,
            },
        }
    }
}

impl Default for BaseWeights {
    /// The static baseline W (also the `[static_weights]` default).
    fn default() -> Self {
        Self {
            prog: 1.0,
            safe: 0.005,
            dev: 0.2,
            bend: 0.3,
        }
    }
}

impl Default for TerminalParams {
    fn default() -> Self {
        Self {
            success_bonus: 50.0,
            failure_penalty: 50.0,
        }
    }
}

impl Default for OracleParams {
    fn default() -> Self {
        Self {
            stuck_contact_steps: 3,
            stall_progress_mm: 0.2,
            buckle_insert_mm: 0.5,
            buckle_advance_fraction: 0.25,
            final_align_remaining_mm: 15.0,
            bifurcation_ahead_mm: 10.0,
            bifurcation_after_mm: 5.0,
        }
    }
}

impl Default for RuleParams {
    fn default() -> Self {
        Self {
            deviation_lumen_factor: 1.0,
            follow_min_insert_mm: 0.5,
            follow_fraction: 0.25,
            final_align_remaining_mm: 15.0,
            bifurcation_ahead_mm: 10.0,
            bifurcation_after_mm: 5.0,
        }
    }
}

fn check_finite(field: &str, value: f64) -> Result<(), RewardError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(RewardError::NonFinite {
            field: field.to_owned(),
            value,
        })
    }
}

fn check_non_negative(field: &str, value: f64) -> Result<(), RewardError> {
    check_finite(field, value)?;
    if value < 0.0 {
        return Err(RewardError::Negative {
            field: field.to_owned(),
            value,
        });
    }
    Ok(())
}

impl RiskParams {
    /// Checks every λ is finite and ≥ 0.
    pub fn validate(&self) -> Result<(), RewardError> {
        for (field, value) in [
            ("risk.lambda_tau", self.lambda_tau),
            ("risk.lambda_e", self.lambda_e),
            ("risk.lambda_kappa", self.lambda_kappa),
        ] {
            check_finite(field, value)?;
            if value < 0.0 {
                return Err(RewardError::NegativeLambda {
                    field: field.to_owned(),
                    value,
                });
            }
        }
        Ok(())
    }
}

impl BaseWeights {
    fn validate(&self, prefix: &str) -> Result<(), RewardError> {
        for (name, value) in [
            ("prog", self.prog),
            ("safe", self.safe),
            ("dev", self.dev),
            ("bend", self.bend),
        ] {
            check_non_negative(&format!("{prefix}.{name}"), value)?;
        }
        Ok(())
    }
}

impl RewardConfig {
    /// Parses a TOML string and validates it.
    pub fn from_toml_str(text: &str) -> Result<Self, RewardError> {
        Self::parse(text, "<string>")
    }

    /// Reads, parses and validates a TOML file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, RewardError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| RewardError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// The shipped default file, parsed (equal to [`RewardConfig::default`]).
    pub fn shipped() -> Result<Self, RewardError> {
        Self::parse(DEFAULT_TOML, "reward.toml (embedded)")
    }

    fn parse(text: &str, origin: &str) -> Result<Self, RewardError> {
        let cfg: RewardConfig = toml::from_str(text).map_err(|e| {
            let message = e.message().to_owned();
            match unknown_key(&message) {
                Some(key) => RewardError::UnknownKey {
                    key,
                    origin: origin.to_owned(),
                    message: e.to_string(),
                },
                None => RewardError::Parse {
                    origin: origin.to_owned(),
                    message: e.to_string(),
                },
            }
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every number: finite everywhere, λ ≥ 0, weights, terminal magnitudes and thresholds ≥ 0.
    pub fn validate(&self) -> Result<(), RewardError> {
        self.risk.validate()?;
        for phase in Phase::ALL {
            self.weights
                .get(phase)
                .validate(&format!("weights.{phase}"))?;
        }
        self.static_weights.validate("static_weights")?;
        check_non_negative("terminal.success_bonus", self.terminal.success_bonus)?;
        check_non_negative("terminal.failure_penalty", self.terminal.failure_penalty)?;
        let o = &self.oracle;
        for (field, value) in [
            ("oracle.stall_progress_mm", o.stall_progress_mm),
            ("oracle.buckle_insert_mm", o.buckle_insert_mm),
            ("oracle.buckle_advance_fraction", o.buckle_advance_fraction),
            (
                "oracle.final_align_remaining_mm",
                o.final_align_remaining_mm,
            ),
            ("oracle.bifurcation_ahead_mm", o.bifurcation_ahead_mm),
            ("oracle.bifurcation_after_mm", o.bifurcation_after_mm),
        ] {
            check_non_negative(field, value)?;
        }
        let r = &self.rule;
        for (field, value) in [
            ("rule.deviation_lumen_factor", r.deviation_lumen_factor),
            ("rule.follow_min_insert_mm", r.follow_min_insert_mm),
            ("rule.follow_fraction", r.follow_fraction),
            ("rule.final_align_remaining_mm", r.final_align_remaining_mm),
            ("rule.bifurcation_ahead_mm", r.bifurcation_ahead_mm),
            ("rule.bifurcation_after_mm", r.bifurcation_after_mm),
        ] {
            check_non_negative(field, value)?;
        }
        Ok(())
    }
}

/// Pulls `key` out of serde's "unknown field `key`, expected ..." message.
fn unknown_key(message: &str) -> Option<String> {
    let rest = message.split_once("unknown field `")?.1;
    let (key, _) = rest.split_once('`')?;
    Some(key.to_owned())
}
