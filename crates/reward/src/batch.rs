//! The training and evaluation path in one place: [`EpisodeEnv`] is one environment's episode (the
//! simulator [`Env`], its [`PhaseTracker`], the scripted expert, the renderer with its seeding rule,
//! the autoreset counter and the divergence handling), and [`ContextBatch`] steps N of them across
//! cores (rayon) with the same-step autoreset. The Python bridge, a Rust training loop and the
//! benchmarks all call these; they convert, they do not re-implement.
//!
//! Seeds: env `i`'s `k`-th episode uses [`episode_seed`]`(base, i, k)`; rendering a state uses
//! [`render_seed`]`(episode seed, step)` for the full frame and the tip crop alike. Each env owns its
//! RNG and state, so results do not depend on the number of threads.
//!
//! Divergence: where the simulator reports [`SimError::Diverged`] (or the step panics), the episode
//! ends as a truncation with [`EndReason::Diverged`]: the step reports the last good state with zero
//! reward, the env is counted ([`EpisodeEnv::diverged_episodes`]), and it must be reset before it is
//! stepped again ([`EpisodeError::NeedsReset`] otherwise); in a [`ContextBatch`] with autoreset it
//! starts its next episode in the same call and the other envs are untouched.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;

use rayon::prelude::*;
use vlpr_sim::anatomy::Anatomy;
use vlpr_sim::batch::episode_seed;
use vlpr_sim::expert::Expert;
use vlpr_sim::features::Observation;
use vlpr_sim::render::{Crop, Frame, RenderConfig, Renderer};
use vlpr_sim::{EndReason, Env, Scenario, SimConfig, SimError, StepInfo};

use crate::{Context, EpisodeError, Phase, PhaseTracker, RewardConfig, StepReward};

/// The render-noise seed of a state: the same rule for the full frame and the tip crop.
pub fn render_seed(episode_seed: u64, step: u32) -> u64 {
    episode_seed.wrapping_add(u64::from(step))
}

/// A fault the next step of an env runs into (tests and fault drills).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// The solver reports a divergence.
    Diverge,
    /// The step panics.
    Panic,
}

/// Everything one step yields for one env.
#[derive(Debug, Clone)]
pub struct EpisodeStep {
    /// Info of the step just taken (the terminal one where the env was reset afterwards).
    pub info: StepInfo,
    /// Φ, ξ, shaping, terminal and total reward (zero for a diverged step).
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
    /// Why the step diverged, where it did.
    pub diverged: Option<String>,
}

impl EpisodeStep {
    /// True where the episode ended in a terminal state (success or unsafe).
    pub fn terminated(&self) -> bool {
        self.info.end.is_terminal()
    }

    /// True where the episode was cut short (step limit or divergence).
    pub fn truncated(&self) -> bool {
        matches!(self.info.end, EndReason::StepLimit | EndReason::Diverged)
    }
}

/// Where the policy observation comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ObservationSource {
    /// The feature function on the simulator's tip state (`Env::observation`).
    #[default]
    Simulator,
}

/// One environment's episode: env, phase tracker, expert, renderer, autoreset counter.
pub struct EpisodeEnv {
    env: Env,
    phases: PhaseTracker,
    expert: Expert,
    renderer: Option<(Arc<Anatomy>, Renderer)>,
    frame: Frame,
    crop: Crop,
    source: ObservationSource,
    index: usize,
    base_seed: u64,
    episode: u64,
    needs_reset: bool,
    last_obs: Vec<f32>,
    diverged_episodes: u64,
    fault: Option<Fault>,
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

impl EpisodeEnv {
    /// Env number `index` of a batch (its seeds are `episode_seed(base, index, k)`).
    pub fn new(
        sim: SimConfig,
        scenario: Scenario,
        context: Context,
        reward: &RewardConfig,
        index: usize,
    ) -> Result<Self, EpisodeError> {
        Ok(Self {
            env: Env::new(sim, scenario)?,
            phases: PhaseTracker::new(context, reward),
            expert: Expert::default(),
            renderer: None,
            frame: Frame::new(),
            crop: Crop::new(),
            source: ObservationSource::default(),
            index,
            base_seed: 0,
            episode: 0,
            needs_reset: true,
            last_obs: Vec::new(),
            diverged_episodes: 0,
            fault: None,
        })
    }

    /// The simulator env.
    pub fn env(&self) -> &Env {
        &self.env
    }

    /// The context source.
    pub fn context(&self) -> Context {
        self.phases.context()
    }

    /// Oracle label of the current state.
    pub fn oracle_label(&self) -> Phase {
        self.phases.oracle_label()
    }

    /// Rule label of the current state.
    pub fn rule_label(&self) -> Phase {
        self.phases.rule_label()
    }

    /// Target index of the running episode (0 before the first reset).
    pub fn target(&self) -> usize {
        self.env.world().map_or(0, |w| w.target())
    }

    /// Length of this env's observation (of its observation mode).
    pub fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }

    /// Episodes of this env that ended by divergence.
    pub fn diverged_episodes(&self) -> u64 {
        self.diverged_episodes
    }

    /// Whether the env must be reset before its next step.
    pub fn needs_reset(&self) -> bool {
        self.needs_reset
    }

    /// Makes the next step run into `fault` (fault drills and tests).
    pub fn inject_fault(&mut self, fault: Fault) {
        self.fault = Some(fault);
    }

    /// The observation of the current state, from the [`ObservationSource`]. `privileged` is the
    /// simulator's own observation of the state (computed by the phase tracker for the labels);
    /// a perception source computes a `TipState` from the rendered frame instead and calls
    /// `vlpr_sim::features::features_at` with it here.
    fn observe(&self, privileged: &Observation) -> Result<Vec<f32>, EpisodeError> {
        let mut out = vec![0f32; self.env.obs_dim()];
        match self.source {
            ObservationSource::Simulator => privileged.write_flat(&mut out)?,
        }
        Ok(out)
    }

    /// Starts episode `episode` of this env (seed `episode_seed(base, index, episode)`).
    pub fn reset_episode(
        &mut self,
        base_seed: u64,
        episode: u64,
    ) -> Result<Vec<f32>, EpisodeError> {
        self.base_seed = base_seed;
        self.episode = episode;
        self.reset_seed(episode_seed(base_seed, self.index, episode))
    }

    /// Starts an episode with an explicit simulator seed.
    pub fn reset_seed(&mut self, seed: u64) -> Result<Vec<f32>, EpisodeError> {
        self.needs_reset = true;
        self.env.reset(seed)?;
        self.expert.reset();
        let o = self.phases.on_reset(&self.env)?;
        let obs = self.observe(&o)?;
        self.last_obs.clone_from(&obs);
        self.needs_reset = false;
        Ok(obs)
    }

    /// Steps with `action`; `external` is p(g | o_t) for [`Context::External`]. With `autoreset` an
    /// ended episode (divergence included) is followed by the next one in the same call.
    pub fn step(
        &mut self,
        action: [f64; 2],
        external: Option<[f64; 4]>,
        cfg: &RewardConfig,
        autoreset: bool,
    ) -> Result<EpisodeStep, EpisodeError> {
        if self.needs_reset {
            return Err(EpisodeError::NeedsReset);
        }
        let prev = self.env.info()?.clone();
        let fault = self.fault.take();
        let (phases, env) = (&mut self.phases, &mut self.env);
        let res = catch_unwind(AssertUnwindSafe(|| {
            match fault {
                Some(Fault::Diverge) => {
                    return Err(EpisodeError::Sim(SimError::Diverged(
                        "injected divergence".into(),
                    )));
                }
                Some(Fault::Panic) => panic!("injected panic"),
                None => {}
            }
            phases.step(env, action, external, cfg)
        }));
        let mut out = match res {
            Ok(Ok(st)) => {
                let obs = self.observe(&st.observation)?;
                self.last_obs.clone_from(&obs);
                EpisodeStep {
                    info: st.info,
                    reward: st.reward,
                    probs: st.probs,
                    oracle: st.oracle,
                    rule: st.rule,
                    obs,
                    final_obs: None,
                    reset: false,
                    diverged: None,
                }
            }
            Ok(Err(EpisodeError::Sim(SimError::Diverged(m)))) => self.diverged_step(prev, m),
            Ok(Err(e)) => return Err(e),
            Err(p) => self.diverged_step(prev, format!("panic: {}", panic_message(p.as_ref()))),
        };
        if out.info.end != EndReason::Running {
            self.needs_reset = true;
            if autoreset {
                let fin = std::mem::take(&mut out.obs);
                out.obs = self.reset_next()?;
                out.final_obs = Some(fin);
                out.reset = true;
            }
        }
        Ok(out)
    }

    /// The step report of a divergence: the last good state, ended as [`EndReason::Diverged`].
    fn diverged_step(&mut self, prev: StepInfo, why: String) -> EpisodeStep {
        self.diverged_episodes += 1;
        self.needs_reset = true;
        let info = StepInfo {
            step: prev.step + 1,
            end: EndReason::Diverged,
            progress_delta_mm: 0.0,
            inserted_delta_mm: 0.0,
            rotate_delta_rad: 0.0,
            ..prev
        };
        EpisodeStep {
            info,
            reward: StepReward {
                phi: crate::Phi::default(),
                xi: 0.0,
                shaping: 0.0,
                terminal: 0.0,
                total: 0.0,
            },
            probs: [0.0; 4],
            oracle: self.phases.oracle_label(),
            rule: self.phases.rule_label(),
            obs: self.last_obs.clone(),
            final_obs: None,
            reset: false,
            diverged: Some(why),
        }
    }

    /// Starts the next episode; an episode whose reset itself diverges is skipped (counted), up
    /// to three times.
    fn reset_next(&mut self) -> Result<Vec<f32>, EpisodeError> {
        let mut last = None;
        for _ in 0..3 {
            self.episode += 1;
            match self.reset_episode(self.base_seed, self.episode) {
                Ok(o) => return Ok(o),
                Err(EpisodeError::Sim(SimError::Diverged(m))) => {
                    self.diverged_episodes += 1;
                    last = Some(m);
                }
                Err(e) => return Err(e),
            }
        }
        Err(EpisodeError::Sim(SimError::Diverged(format!(
            "three consecutive resets diverged: {}",
            last.unwrap_or_default()
        ))))
    }

    /// The scripted expert's action for the current state.
    pub fn expert_action(&mut self) -> [f64; 2] {
        self.expert.act(&self.env)
    }

    fn renderer(&mut self, cfg: &RenderConfig) -> Result<&Renderer, EpisodeError> {
        let world = self.env.world().ok_or(EpisodeError::NeedsReset)?;
        let stale = self
            .renderer
            .as_ref()
            .is_none_or(|(a, _)| !Arc::ptr_eq(a, &world.anatomy));
        if stale {
            let r = Renderer::new(&world.anatomy, cfg)?;
            self.renderer = Some((world.anatomy.clone(), r));
        }
        self.renderer
            .as_ref()
            .map(|(_, r)| r)
            .ok_or(EpisodeError::NeedsReset)
    }

    fn wire_and_seed(&self) -> Result<(Vec<nalgebra::Vector3<f64>>, f64, u64), EpisodeError> {
        let wire = self.env.wire().ok_or(EpisodeError::NeedsReset)?;
        let seed = render_seed(self.env.episode_seed().unwrap_or(0), self.env.info()?.step);
        Ok((wire.nodes_mm().to_vec(), wire.radius_mm(), seed))
    }

    /// Renders the full fluoroscopy frame of the current state.
    pub fn frame(&mut self, cfg: &RenderConfig) -> Result<&Frame, EpisodeError> {
        let (nodes, radius, seed) = self.wire_and_seed()?;
        let mut frame = std::mem::take(&mut self.frame);
        let res = self
            .renderer(cfg)
            .and_then(|r| Ok(r.frame(&nodes, radius, seed, &mut frame)?));
        self.frame = frame;
        res?;
        Ok(&self.frame)
    }

    /// Renders the tip crop I_t of the current state into `out` (side² bytes); returns the tip pixel.
    pub fn crop_into(
        &mut self,
        cfg: &RenderConfig,
        out: &mut [u8],
    ) -> Result<[f64; 2], EpisodeError> {
        let (nodes, radius, seed) = self.wire_and_seed()?;
        let mut crop = std::mem::take(&mut self.crop);
        let res = self
            .renderer(cfg)
            .and_then(|r| Ok(r.crop(&nodes, radius, seed, &mut crop)?));
        let copied = if crop.pixels.len() == out.len() {
            out.copy_from_slice(&crop.pixels);
            Ok(crop.tip_px)
        } else {
            Err(EpisodeError::Shape {
                what: "crop",
                expected: out.len(),
                got: crop.pixels.len(),
            })
        };
        self.crop = crop;
        res?;
        copied
    }
}

/// N [`EpisodeEnv`]s stepped in one call across cores, with optional same-step autoreset.
pub struct ContextBatch {
    envs: Vec<EpisodeEnv>,
    reward: RewardConfig,
    autoreset: bool,
}

/// An error of one env of a batch, with its index.
fn in_env(i: usize) -> impl Fn(EpisodeError) -> EpisodeError {
    move |e| EpisodeError::InEnv {
        env_index: i,
        source: Box::new(e),
    }
}

impl ContextBatch {
    /// `n` envs of one scenario and context.
    pub fn new(
        sim: SimConfig,
        scenario: Scenario,
        n: usize,
        context: Context,
        reward: RewardConfig,
        autoreset: bool,
    ) -> Result<Self, EpisodeError> {
        if n == 0 {
            return Err(EpisodeError::Sim(SimError::InvalidConfig(
                "batch env needs at least one environment".into(),
            )));
        }
        let envs = (0..n)
            .map(|i| EpisodeEnv::new(sim.clone(), scenario.clone(), context, &reward, i))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            envs,
            reward,
            autoreset,
        })
    }

    /// Number of envs.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Always false (a batch has at least one env).
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The envs.
    pub fn envs(&self) -> &[EpisodeEnv] {
        &self.envs
    }

    /// Mutable envs.
    pub fn envs_mut(&mut self) -> &mut [EpisodeEnv] {
        &mut self.envs
    }

    /// The reward configuration.
    pub fn reward_config(&self) -> &RewardConfig {
        &self.reward
    }

    /// Length of one env's observation (every env of a batch shares the simulator config, hence
    /// the observation mode).
    pub fn obs_dim(&self) -> usize {
        self.envs.first().map_or(0, EpisodeEnv::obs_dim)
    }

    /// Diverged episodes over all envs.
    pub fn diverged_episodes(&self) -> u64 {
        self.envs.iter().map(EpisodeEnv::diverged_episodes).sum()
    }

    /// Resets every env to its episode 0 of `seed`; returns the observations, `N × obs_dim`.
    pub fn reset(&mut self, seed: u64) -> Result<Vec<f32>, EpisodeError> {
        let obs: Vec<Vec<f32>> = self
            .envs
            .par_iter_mut()
            .enumerate()
            .map(|(i, e)| e.reset_episode(seed, 0).map_err(in_env(i)))
            .collect::<Result<_, _>>()?;
        Ok(obs.into_iter().flatten().collect())
    }

    /// Steps every env (`actions.len() == N`; `probs` one row per env for `external`).
    pub fn step(
        &mut self,
        actions: &[[f64; 2]],
        probs: Option<&[[f64; 4]]>,
    ) -> Result<Vec<EpisodeStep>, EpisodeError> {
        let n = self.envs.len();
        if actions.len() != n {
            return Err(EpisodeError::Shape {
                what: "actions",
                expected: n,
                got: actions.len(),
            });
        }
        if let Some(p) = probs
            && p.len() != n
        {
            return Err(EpisodeError::Shape {
                what: "probs",
                expected: n,
                got: p.len(),
            });
        }
        let (cfg, auto) = (&self.reward, self.autoreset);
        self.envs
            .par_iter_mut()
            .zip(actions.par_iter())
            .enumerate()
            .map(|(i, (e, a))| {
                let p = probs.and_then(|p| p.get(i).copied());
                e.step(*a, p, cfg, auto).map_err(in_env(i))
            })
            .collect()
    }

    /// The scripted expert's actions.
    pub fn expert_actions(&mut self) -> Vec<[f64; 2]> {
        self.envs
            .par_iter_mut()
            .map(EpisodeEnv::expert_action)
            .collect()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use vlpr_sim::TargetChoice;
    use vlpr_sim::anatomy::{AnatomyKind, generate};

    fn batch(n: usize, autoreset: bool) -> ContextBatch {
        let sc = Scenario::fixed(generate(AnatomyKind::Coronary, None), TargetChoice::Random);
        ContextBatch::new(
            SimConfig::default(),
            sc,
            n,
            Context::Oracle,
            RewardConfig::shipped().unwrap(),
            autoreset,
        )
        .unwrap()
    }

    #[test]
    fn a_diverged_env_is_truncated_counted_and_reset_while_the_others_go_on() {
        let mut a = batch(3, true);
        let mut b = batch(3, true);
        a.reset(9).unwrap();
        b.reset(9).unwrap();
        let acts = [[0.7, 0.1], [0.5, -0.2], [0.9, 0.0]];
        for _ in 0..3 {
            a.step(&acts, None).unwrap();
            b.step(&acts, None).unwrap();
        }
        a.envs_mut()[1].inject_fault(Fault::Diverge);
        let sa = a.step(&acts, None).unwrap();
        let sb = b.step(&acts, None).unwrap();
        assert_eq!(sa[1].info.end, EndReason::Diverged);
        assert!(sa[1].truncated() && !sa[1].terminated() && sa[1].reset);
        assert!(sa[1].diverged.is_some());
        assert_eq!(sa[1].reward.total, 0.0);
        assert_eq!(a.diverged_episodes(), 1);
        // the other envs are exactly as in the batch without the fault
        for i in [0, 2] {
            assert_eq!(sa[i].obs, sb[i].obs);
            assert_eq!(sa[i].reward.total.to_bits(), sb[i].reward.total.to_bits());
        }
        // env 1 started its next episode: the same observation as a fresh reset of episode 1
        let mut fresh = batch(3, true);
        let o = fresh.envs_mut()[1].reset_episode(9, 1).unwrap();
        assert_eq!(sa[1].obs, o);
        a.envs_mut()[0].inject_fault(Fault::Panic);
        let s = a.step(&acts, None).unwrap();
        assert_eq!(s[0].info.end, EndReason::Diverged);
        assert!(s[0].diverged.as_deref().unwrap().contains("panic"));
        assert_eq!(a.diverged_episodes(), 2);
    }

    #[test]
    fn without_autoreset_a_failed_env_is_never_stepped_again_before_a_reset() {
        let mut a = batch(2, false);
        a.reset(1).unwrap();
        a.envs_mut()[0].inject_fault(Fault::Diverge);
        let s = a.step(&[[0.5, 0.0], [0.5, 0.0]], None).unwrap();
        assert_eq!(s[0].info.end, EndReason::Diverged);
        assert!(!s[0].reset);
        let e = a.step(&[[0.5, 0.0], [0.5, 0.0]], None).unwrap_err();
        assert!(matches!(
            e,
            EpisodeError::InEnv { env_index: 0, ref source } if matches!(**source, EpisodeError::NeedsReset)
        ));
        a.envs_mut()[0].reset_episode(1, 1).unwrap();
        a.step(&[[0.5, 0.0], [0.5, 0.0]], None).unwrap();
    }

    #[test]
    fn frame_and_crop_share_one_seed_rule() {
        let mut a = batch(1, false);
        a.reset(5).unwrap();
        let cfg = RenderConfig::default();
        let e = &mut a.envs_mut()[0];
        let s1 = e.frame(&cfg).unwrap().pixels.clone();
        let s2 = e.frame(&cfg).unwrap().pixels.clone();
        assert_eq!(s1, s2);
        let seed = render_seed(e.env().episode_seed().unwrap(), 0);
        let w = e.env().wire().unwrap();
        let r = Renderer::new(&e.env().world().unwrap().anatomy, &cfg).unwrap();
        let mut f = Frame::new();
        r.frame(w.nodes_mm(), w.radius_mm(), seed, &mut f).unwrap();
        assert_eq!(f.pixels, s1);
        let mut c = Crop::new();
        r.crop(w.nodes_mm(), w.radius_mm(), seed, &mut c).unwrap();
        let mut out = vec![0u8; c.pixels.len()];
        e.crop_into(&cfg, &mut out).unwrap();
        assert_eq!(out, c.pixels);
    }
}
