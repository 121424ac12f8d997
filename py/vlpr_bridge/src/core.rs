//! Per-environment companions of a `vlpr_sim::Env`: the context source, the stateful oracle
//! labeller, the rule classifier, the scripted expert and a cached renderer. Every number here is
//! computed by `vlpr-sim` and `vlpr-reward`; this module only sequences the calls.
//!
//! Timing convention (documented in the package): the reward of the step t → t+1 is
//! `r_t = Σ_g p(g | o_t) ⟨W_g(ξ_t), Φ_{t+1}⟩ + terminal(end_{t+1})`, so the phase distribution is the
//! one of the state the action was taken from. For the `oracle` and `rule` sources it is the one-hot
//! label of state t (computed after the step that led to it, or after reset); for `external` it is
//! passed with the action. The labels reported with a step are those of the state after it (the
//! state of the returned observation).

use std::sync::Arc;

use vlpr_reward::{
    ContextSource, OracleLabeller, Phase, RewardConfig, RuleClassifier, RuleInput, StepReward,
    step_reward,
};
use vlpr_sim::anatomy::Anatomy;
use vlpr_sim::expert::Expert;
use vlpr_sim::features::{OBS_DIM, Observation};
use vlpr_sim::render::{Crop, Frame, RenderConfig, Renderer};
use vlpr_sim::{EndReason, Env, StepInfo};

use crate::errors::{BResult, BridgeError};

/// Where p(g | o_t) comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Context {
    /// The baselines' static reward ⟨W_static, Φ⟩ (no phase).
    Static,
    /// One-hot of the privileged oracle label.
    Oracle,
    /// One-hot of the observable-feature rule classifier.
    Rule,
    /// Probabilities passed with each step (a learned classifier in Python).
    External,
}

impl Context {
    /// Parses `static`, `oracle`, `rule`, `external` (alias `model`).
    pub fn parse(s: &str) -> BResult<Self> {
        match s {
            "static" => Ok(Self::Static),
            "oracle" => Ok(Self::Oracle),
            "rule" => Ok(Self::Rule),
            "external" | "model" => Ok(Self::External),
            _ => Err(BridgeError::Config(format!(
                "unknown context `{s}` (expected static, oracle, rule or external)"
            ))),
        }
    }

    /// The name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Static => "static",
            Self::Oracle => "oracle",
            Self::Rule => "rule",
            Self::External => "external",
        }
    }
}

/// Everything one step yields for one environment.
#[derive(Debug, Clone)]
pub struct StepOut {
    /// Info of the step just taken (the terminal one where the env was reset afterwards).
    pub info: StepInfo,
    /// Φ, ξ, shaping, terminal and total reward.
    pub reward: StepReward,
    /// The p(g | o_t) the reward used (zeros for `static`).
    pub probs: [f64; 4],
    /// Oracle label of the state after the step.
    pub oracle: Phase,
    /// Rule label of the state after the step.
    pub rule: Phase,
    /// Observation after the step, or of the new episode where the env was reset.
    pub obs: [f32; OBS_DIM],
    /// The final observation where the env was reset in this step.
    pub final_obs: Option<[f32; OBS_DIM]>,
    /// Whether the env was reset in this step.
    pub reset: bool,
}

/// A rendered image: (pixels, mask, tip_px, side).
pub type Image = (Vec<u8>, Vec<u8>, [f64; 2], usize);

/// The companions of one env.
pub struct Slot {
    oracle: OracleLabeller,
    rule: RuleClassifier,
    expert: Expert,
    /// p(g | o_t) of the current state (oracle/rule sources).
    probs: [f64; 4],
    oracle_label: Phase,
    rule_label: Phase,
    renderer: Option<(Arc<Anatomy>, Renderer)>,
    frame: Frame,
    crop: Crop,
}

fn rule_input(info: &StepInfo, lumen_radius_mm: f64) -> RuleInput {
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

impl Slot {
    /// New companions configured from the reward config.
    pub fn new(cfg: &RewardConfig) -> Self {
        Self {
            oracle: OracleLabeller::new(cfg.oracle),
            rule: RuleClassifier::new(cfg.rule),
            expert: Expert::default(),
            probs: Phase::Cruise.one_hot(),
            oracle_label: Phase::Cruise,
            rule_label: Phase::Cruise,
            renderer: None,
            frame: Frame::new(),
            crop: Crop::new(),
        }
    }

    /// Oracle label of the current state.
    pub fn oracle_label(&self) -> Phase {
        self.oracle_label
    }

    /// Rule label of the current state.
    pub fn rule_label(&self) -> Phase {
        self.rule_label
    }

    fn label(&mut self, ctx: Context, info: &StepInfo, obs: &Observation) {
        self.oracle_label = self.oracle.label(info);
        self.rule_label = self.rule.classify(&rule_input(info, obs.lumen_radius_mm));
        self.probs = match ctx {
            Context::Rule => self.rule_label.one_hot(),
            _ => self.oracle_label.one_hot(),
        };
    }

    /// After `env.reset`: resets the labeller and the expert, labels the first state and writes its
    /// observation into `obs`.
    pub fn on_reset(&mut self, env: &Env, ctx: Context, obs: &mut [f32]) -> BResult<()> {
        self.oracle.reset();
        self.expert.reset();
        let o = env.observation()?;
        o.write_flat(obs)?;
        let info = env.info()?.clone();
        self.label(ctx, &info, &o);
        Ok(())
    }

    /// Steps `env` with `action`, computes the reward and labels, and resets the env with
    /// `autoreset_seed` when the episode ended (if given).
    pub fn step(
        &mut self,
        env: &mut Env,
        action: [f64; 2],
        ctx: Context,
        external: Option<[f64; 4]>,
        cfg: &RewardConfig,
        autoreset_seed: Option<u64>,
    ) -> BResult<StepOut> {
        let prev = env.info()?.clone();
        let (source, probs) = match ctx {
            Context::Static => (ContextSource::Static, [0.0; 4]),
            Context::Oracle | Context::Rule => {
                (ContextSource::Probabilities(self.probs), self.probs)
            }
            Context::External => {
                let p = external.ok_or_else(|| {
                    BridgeError::Input(
                        "context `external` needs probabilities with every step".into(),
                    )
                })?;
                (ContextSource::Probabilities(p), p)
            }
        };
        let info = env.step(action)?.clone();
        let reward = step_reward(&prev, &info, &source, cfg)?;
        let o = env.observation()?;
        let mut obs = [0f32; OBS_DIM];
        o.write_flat(&mut obs)?;
        self.label(ctx, &info, &o);
        let (oracle, rule) = (self.oracle_label, self.rule_label);
        let mut final_obs = None;
        let mut reset = false;
        if let Some(seed) = autoreset_seed
            && info.end != EndReason::Running
        {
            env.reset(seed)?;
            final_obs = Some(obs);
            self.on_reset(env, ctx, &mut obs)?;
            reset = true;
        }
        Ok(StepOut {
            info,
            reward,
            probs,
            oracle,
            rule,
            obs,
            final_obs,
            reset,
        })
    }

    /// The scripted expert's action for the current state.
    pub fn expert_action(&mut self, env: &Env) -> [f64; 2] {
        self.expert.act(env)
    }

    fn renderer(&mut self, env: &Env, cfg: &RenderConfig) -> BResult<&Renderer> {
        let world = env
            .world()
            .ok_or_else(|| BridgeError::Input("env used before reset".into()))?;
        let stale = self
            .renderer
            .as_ref()
            .is_none_or(|(a, _)| !Arc::ptr_eq(a, &world.anatomy));
        if stale {
            let r = Renderer::new(&world.anatomy, cfg)?;
            self.renderer = Some((world.anatomy.clone(), r));
        }
        match &self.renderer {
            Some((_, r)) => Ok(r),
            None => Err(BridgeError::Panic("renderer cache empty".into())),
        }
    }

    /// Renders the full frame of the current state.
    pub fn frame(&mut self, env: &Env, cfg: &RenderConfig) -> BResult<Image> {
        let seed = u64::from(env.info()?.step);
        let wire = env
            .wire()
            .ok_or_else(|| BridgeError::Input("env used before reset".into()))?;
        let nodes = wire.nodes_mm().to_vec();
        let radius = wire.radius_mm();
        let mut frame = std::mem::take(&mut self.frame);
        let r = self.renderer(env, cfg)?;
        let res = r.frame(&nodes, radius, seed, &mut frame);
        let out = (
            frame.pixels.clone(),
            frame.mask.clone(),
            frame.tip_px,
            frame.size_px,
        );
        self.frame = frame;
        res?;
        Ok(out)
    }

    /// Renders the tip crop I_t of the current state into `out` (side² bytes); returns the tip pixel.
    pub fn crop_into(
        &mut self,
        env: &Env,
        cfg: &RenderConfig,
        out: &mut [u8],
    ) -> BResult<[f64; 2]> {
        let seed = env
            .episode_seed()
            .unwrap_or(0)
            .wrapping_add(u64::from(env.info()?.step));
        let wire = env
            .wire()
            .ok_or_else(|| BridgeError::Input("env used before reset".into()))?;
        let nodes = wire.nodes_mm().to_vec();
        let radius = wire.radius_mm();
        let mut crop = std::mem::take(&mut self.crop);
        let r = self.renderer(env, cfg)?;
        let res = r.crop(&nodes, radius, seed, &mut crop);
        let copied = if crop.pixels.len() == out.len() {
            out.copy_from_slice(&crop.pixels);
            Ok(crop.tip_px)
        } else {
            Err(BridgeError::Config(format!(
                "crop has {} pixels, expected {}",
                crop.pixels.len(),
                out.len()
            )))
        };
        self.crop = crop;
        res?;
        copied
    }
}
