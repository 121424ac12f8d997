//! Per-step sequencing of the context reward around a [`vlpr_sim::Env`]: the context source, the
//! stateful oracle labeller and the rule classifier. The Python bridge and a Rust training or
//! deployment loop share it, so the timing convention lives in one place.
//!
//! Timing convention: the reward of the step t → t+1 is
//! `r_t = Σ_g p(g | o_t) ⟨W_g(ξ_t), Φ_{t+1}⟩ + terminal(end_{t+1})`, so the phase distribution is the
//! one of the state the action was taken from. For the [`Context::Oracle`] and [`Context::Rule`]
//! sources it is the one-hot label of state t (computed after the step that led to it, or after
//! reset); for [`Context::External`] it is passed with the action. The labels reported with a step
//! are those of the state after it.

use std::fmt;
use std::str::FromStr;

use vlpr_sim::features::Observation;
use vlpr_sim::{Env, SimError, StepInfo};

use crate::{
    ContextSource, OracleLabeller, Phase, RewardConfig, RewardError, RuleClassifier, RuleInput,
    StepReward, step_reward,
};

/// Where p(g | o_t) comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Context {
    /// The baselines' static reward ⟨W_static, Φ⟩ (no phase).
    Static,
    /// One-hot of the privileged oracle label.
    Oracle,
    /// One-hot of the observable-feature rule classifier.
    Rule,
    /// Probabilities passed with each step (a learned classifier).
    External,
}

impl Context {
    /// The name (`static`, `oracle`, `rule`, `external`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Static => "static",
            Self::Oracle => "oracle",
            Self::Rule => "rule",
            Self::External => "external",
        }
    }
}

impl fmt::Display for Context {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Context {
    type Err = EpisodeError;
    /// Parses `static`, `oracle`, `rule`, `external` (alias `model`).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "static" => Ok(Self::Static),
            "oracle" => Ok(Self::Oracle),
            "rule" => Ok(Self::Rule),
            "external" | "model" => Ok(Self::External),
            other => Err(EpisodeError::UnknownContext(other.to_owned())),
        }
    }
}

/// What can go wrong while sequencing a step.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    /// The simulator failed (or the env was not reset).
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The reward could not be evaluated (a bad distribution, a non-finite input).
    #[error(transparent)]
    Reward(#[from] RewardError),
    /// [`Context::External`] needs probabilities with every step.
    #[error("context `external` needs probabilities with every step")]
    MissingProbabilities,
    /// A context name that is none of `static`, `oracle`, `rule`, `external`.
    #[error("unknown context `{0}` (expected static, oracle, rule or external)")]
    UnknownContext(String),
    /// The env was never reset, or its episode ended (a divergence included) and it was not reset.
    #[error("the env must be reset first (never reset, or its episode ended)")]
    NeedsReset,
    /// An input has the wrong length.
    #[error("{what} has {got} entries, expected {expected}")]
    Shape {
        /// Which input.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// The renderer failed.
    #[error(transparent)]
    Render(#[from] vlpr_sim::render::RenderError),
    /// The error of one env of a batch.
    #[error("env {env_index}: {source}")]
    InEnv {
        /// Index of the env in its batch.
        env_index: usize,
        /// Its error.
        source: Box<EpisodeError>,
    },
}

impl EpisodeError {
    /// The env index where this is the error of one env of a batch.
    pub fn env_index(&self) -> Option<usize> {
        match self {
            Self::InEnv { env_index, .. } => Some(*env_index),
            _ => None,
        }
    }

    /// The innermost error (without the env index).
    pub fn root(&self) -> &EpisodeError {
        match self {
            Self::InEnv { source, .. } => source.root(),
            e => e,
        }
    }
}

/// One sequenced step.
#[derive(Debug, Clone)]
pub struct ContextStep {
    /// Info of the step just taken.
    pub info: StepInfo,
    /// Φ, ξ, shaping, terminal and total reward.
    pub reward: StepReward,
    /// The p(g | o_t) the reward used (zeros for [`Context::Static`]).
    pub probs: [f64; 4],
    /// Oracle label of the state after the step.
    pub oracle: Phase,
    /// Rule label of the state after the step.
    pub rule: Phase,
    /// Observation of the state after the step.
    pub observation: Observation,
}

/// The rule classifier's input from a step's info and the local lumen radius.
pub fn rule_input(info: &StepInfo, lumen_radius_mm: f64) -> RuleInput {
    RuleInput {
        next_bifurcation_mm: info.next_bifurcation_mm,
        since_bifurcation_mm: info.since_bifurcation_mm,
        remaining_mm: info.remaining_mm,
        deviation_mm: info.deviation_mm,
        tip_advance_mm: info.progress_delta_mm,
        commanded_insert_mm: info.inserted_delta_mm,
        lumen_radius_mm,
    }
}

/// The phase state of one env: labellers and the p(g | o_t) of its current state.
#[derive(Debug, Clone)]
pub struct PhaseTracker {
    context: Context,
    oracle: OracleLabeller,
    rule: RuleClassifier,
    probs: [f64; 4],
    oracle_label: Phase,
    rule_label: Phase,
}

impl PhaseTracker {
    /// A tracker for `context`, with the labeller parameters of `cfg`.
    pub fn new(context: Context, cfg: &RewardConfig) -> Self {
        Self {
            context,
            oracle: OracleLabeller::new(cfg.oracle),
            rule: RuleClassifier::new(cfg.rule),
            probs: Phase::Cruise.one_hot(),
            oracle_label: Phase::Cruise,
            rule_label: Phase::Cruise,
        }
    }

    /// The context source.
    pub fn context(&self) -> Context {
        self.context
    }

    /// Oracle label of the current state.
    pub fn oracle_label(&self) -> Phase {
        self.oracle_label
    }

    /// Rule label of the current state.
    pub fn rule_label(&self) -> Phase {
        self.rule_label
    }

    fn label(&mut self, info: &StepInfo, obs: &Observation) {
        self.oracle_label = self.oracle.label(info);
        self.rule_label = self.rule.classify(&rule_input(info, obs.lumen_radius_mm));
        self.probs = match self.context {
            Context::Rule => self.rule_label.one_hot(),
            _ => self.oracle_label.one_hot(),
        };
    }

    /// After `env.reset`: forgets the episode and labels the first state; returns its observation.
    pub fn on_reset(&mut self, env: &Env) -> Result<Observation, EpisodeError> {
        self.oracle.reset();
        let obs = env.observation()?;
        let info = env.info()?.clone();
        self.label(&info, &obs);
        Ok(obs)
    }

    /// Steps `env` with `action` and computes the reward with the current state's p(g | o_t)
    /// (`external` for [`Context::External`]), then labels the new state.
    pub fn step(
        &mut self,
        env: &mut Env,
        action: [f64; 2],
        external: Option<[f64; 4]>,
        cfg: &RewardConfig,
    ) -> Result<ContextStep, EpisodeError> {
        let prev = env.info()?.clone();
        let (source, probs) = match self.context {
            Context::Static => (ContextSource::Static, [0.0; 4]),
            Context::Oracle | Context::Rule => {
                (ContextSource::Probabilities(self.probs), self.probs)
            }
            Context::External => {
                let p = external.ok_or(EpisodeError::MissingProbabilities)?;
                (ContextSource::Probabilities(p), p)
            }
        };
        let info = env.step(action)?.clone();
        let reward = step_reward(&prev, &info, &source, cfg)?;
        let observation = env.observation()?;
        self.label(&info, &observation);
        Ok(ContextStep {
            info,
            reward,
            probs,
            oracle: self.oracle_label,
            rule: self.rule_label,
            observation,
        })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use vlpr_sim::anatomy::{AnatomyKind, generate};
    use vlpr_sim::{Scenario, SimConfig, TargetChoice};

    fn env() -> Env {
        let a = generate(AnatomyKind::Coronary, None);
        let mut env = Env::new(
            SimConfig::default(),
            Scenario::fixed(a, TargetChoice::Index(0)),
        )
        .unwrap();
        env.reset(4).unwrap();
        env
    }

    #[test]
    fn contexts_parse_and_print() {
        for c in [
            Context::Static,
            Context::Oracle,
            Context::Rule,
            Context::External,
        ] {
            assert_eq!(c.name().parse::<Context>().unwrap(), c);
        }
        assert_eq!("model".parse::<Context>().unwrap(), Context::External);
        assert!(matches!(
            "phase".parse::<Context>(),
            Err(EpisodeError::UnknownContext(s)) if s == "phase"
        ));
    }

    #[test]
    fn the_reward_uses_the_label_of_the_state_the_action_was_taken_from() {
        let cfg = RewardConfig::shipped().unwrap();
        let mut env = env();
        let mut t = PhaseTracker::new(Context::Oracle, &cfg);
        t.on_reset(&env).unwrap();
        let mut before = t.oracle_label();
        for _ in 0..40 {
            let s = t.step(&mut env, [0.6, 0.1], None, &cfg).unwrap();
            assert_eq!(s.probs, before.one_hot());
            let by_hand =
                crate::context_reward(&before.one_hot(), &s.reward.phi, s.reward.xi, &cfg).unwrap();
            assert!((s.reward.shaping - by_hand).abs() < 1e-12);
            assert_eq!(s.oracle, t.oracle_label());
            before = s.oracle;
            if s.info.end != vlpr_sim::EndReason::Running {
                break;
            }
        }
    }

    #[test]
    fn external_needs_probabilities_and_static_uses_none() {
        let cfg = RewardConfig::shipped().unwrap();
        let mut env = env();
        let mut t = PhaseTracker::new(Context::External, &cfg);
        t.on_reset(&env).unwrap();
        assert!(matches!(
            t.step(&mut env, [0.5, 0.0], None, &cfg),
            Err(EpisodeError::MissingProbabilities)
        ));
        let s = t
            .step(&mut env, [0.5, 0.0], Some([0.1, 0.2, 0.3, 0.4]), &cfg)
            .unwrap();
        assert_eq!(s.probs, [0.1, 0.2, 0.3, 0.4]);
        let mut t = PhaseTracker::new(Context::Static, &cfg);
        t.on_reset(&env).unwrap();
        assert_eq!(
            t.step(&mut env, [0.5, 0.0], None, &cfg).unwrap().probs,
            [0.0; 4]
        );
    }
}
