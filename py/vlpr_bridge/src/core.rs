//! Per-environment companions of a `vlpr_sim::Env`: the phase tracker of `vlpr-reward` (context
//! source, oracle labeller, rule classifier and the reward's timing convention, see
//! `vlpr_reward::PhaseTracker`), the scripted expert and a cached renderer. This module only adds
//! the flat observation buffers and the autoreset of the batch env.

use std::sync::Arc;

use vlpr_reward::{Context, EpisodeError, Phase, PhaseTracker, RewardConfig, StepReward};
use vlpr_sim::anatomy::Anatomy;
use vlpr_sim::expert::Expert;
use vlpr_sim::render::{Crop, Frame, RenderConfig, Renderer};
use vlpr_sim::{EndReason, Env, StepInfo};

use crate::errors::{BResult, BridgeError};

/// Parses a context name into the bridge's error type.
pub fn parse_context(s: &str) -> BResult<Context> {
    s.parse().map_err(BridgeError::from)
}

impl From<EpisodeError> for BridgeError {
    fn from(e: EpisodeError) -> Self {
        match e {
            EpisodeError::Sim(e) => Self::Sim(e),
            EpisodeError::Reward(e) => Self::Reward(e),
            EpisodeError::MissingProbabilities => Self::Input(e.to_string()),
            EpisodeError::UnknownContext(_) => Self::Config(e.to_string()),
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
    /// Observation after the step, or of the new episode where the env was reset (length
    /// `env.obs_dim()`, of the env's observation mode).
    pub obs: Vec<f32>,
    /// The final observation where the env was reset in this step.
    pub final_obs: Option<Vec<f32>>,
    /// Whether the env was reset in this step.
    pub reset: bool,
}

/// A rendered image: (pixels, mask, tip_px, side).
pub type Image = (Vec<u8>, Vec<u8>, [f64; 2], usize);

/// The companions of one env.
pub struct Slot {
    phases: PhaseTracker,
    expert: Expert,
    renderer: Option<(Arc<Anatomy>, Renderer)>,
    frame: Frame,
    crop: Crop,
}

impl Slot {
    /// New companions for `ctx`, configured from the reward config.
    pub fn new(ctx: Context, cfg: &RewardConfig) -> Self {
        Self {
            phases: PhaseTracker::new(ctx, cfg),
            expert: Expert::default(),
            renderer: None,
            frame: Frame::new(),
            crop: Crop::new(),
        }
    }

    /// Oracle label of the current state.
    pub fn oracle_label(&self) -> Phase {
        self.phases.oracle_label()
    }

    /// Rule label of the current state.
    pub fn rule_label(&self) -> Phase {
        self.phases.rule_label()
    }

    /// After `env.reset`: resets the labeller and the expert, labels the first state and writes its
    /// observation into `obs`.
    pub fn on_reset(&mut self, env: &Env, obs: &mut [f32]) -> BResult<()> {
        self.expert.reset();
        let o = self.phases.on_reset(env)?;
        o.write_flat(obs)?;
        Ok(())
    }

    /// Steps `env` with `action`, computes the reward and labels, and resets the env with
    /// `autoreset_seed` when the episode ended (if given).
    pub fn step(
        &mut self,
        env: &mut Env,
        action: [f64; 2],
        external: Option<[f64; 4]>,
        cfg: &RewardConfig,
        autoreset_seed: Option<u64>,
    ) -> BResult<StepOut> {
        let st = self.phases.step(env, action, external, cfg)?;
        let mut obs = vec![0f32; env.obs_dim()];
        st.observation.write_flat(&mut obs)?;
        let mut final_obs = None;
        let mut reset = false;
        if let Some(seed) = autoreset_seed
            && st.info.end != EndReason::Running
        {
            env.reset(seed)?;
            final_obs = Some(obs.clone());
            self.on_reset(env, &mut obs)?;
            reset = true;
        }
        Ok(StepOut {
            info: st.info,
            reward: st.reward,
            probs: st.probs,
            oracle: st.oracle,
            rule: st.rule,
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
