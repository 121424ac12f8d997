//! N environments stepped in one call across cores (rayon). Each environment owns its RNG and
//! state, so results do not depend on the number of threads.

use crate::env::{Env, Scenario};
use crate::{EndReason, SimConfig, SimError, StepInfo};
use rayon::prelude::*;

/// When an ended environment starts its next episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Autoreset {
    /// Never: stepping an ended environment is an error; call `reset_one`.
    #[default]
    Disabled,
    /// In the same call that ended it (Stable-Baselines3 style): the returned observation is the
    /// first of the new episode and the final one is kept in [`BatchStep::final_obs`].
    SameStep,
}

/// The result of one batch step.
#[derive(Debug, Clone, Default)]
pub struct BatchStep {
    /// Per-env info of the step just taken.
    pub infos: Vec<StepInfo>,
    /// Observations after the step (after autoreset where it happened), `N × obs_dim`.
    pub obs: Vec<f32>,
    /// For environments that ended and were reset in this call, their final observation.
    pub final_obs: Vec<Option<Vec<f32>>>,
}

/// Mixes a base seed, an env index and an episode counter into an episode seed.
pub fn episode_seed(base: u64, env: usize, episode: u64) -> u64 {
    let mut z = base
        ^ (env as u64).wrapping_mul(0xD1B5_4A32_D192_ED03)
        ^ episode.wrapping_mul(0x8CB9_2BA7_2F3D_8DD7);
    z = (z ^ (z >> 33)).wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    z ^ (z >> 33)
}

/// One env's share of a batch step: info, observation, final observation if it was reset, reset flag.
type EnvStepOut = (StepInfo, Vec<f32>, Option<Vec<f32>>, bool);

/// A batch of environments.
pub struct BatchEnv {
    envs: Vec<Env>,
    base_seed: u64,
    episodes: Vec<u64>,
    autoreset: Autoreset,
}

impl BatchEnv {
    /// `n` environments of one scenario.
    pub fn new(
        cfg: SimConfig,
        scenario: Scenario,
        n: usize,
        autoreset: Autoreset,
    ) -> Result<Self, SimError> {
        if n == 0 {
            return Err(SimError::InvalidConfig(
                "batch env needs at least one environment".into(),
            ));
        }
        let envs = (0..n)
            .map(|_| Env::new(cfg.clone(), scenario.clone()))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            envs,
            base_seed: 0,
            episodes: vec![0; n],
            autoreset,
        })
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Always false (a batch has at least one env).
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The environments.
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }

    /// Mutable environments.
    pub fn envs_mut(&mut self) -> &mut [Env] {
        &mut self.envs
    }

    /// Resets every environment; env i's k-th episode uses `episode_seed(seed, i, k)`.
    pub fn reset(&mut self, seed: u64) -> Result<Vec<StepInfo>, SimError> {
        self.base_seed = seed;
        self.episodes.iter_mut().for_each(|e| *e = 0);
        let base = self.base_seed;
        self.envs
            .par_iter_mut()
            .enumerate()
            .map(|(i, env)| env.reset(episode_seed(base, i, 0)).cloned())
            .collect()
    }

    /// Resets one environment with an explicit seed.
    pub fn reset_one(&mut self, i: usize, seed: u64) -> Result<StepInfo, SimError> {
        let env = self
            .envs
            .get_mut(i)
            .ok_or_else(|| SimError::InvalidConfig(format!("env index {i} out of range")))?;
        env.reset(seed).cloned()
    }

    /// Length of one env's flat observation (every env of a batch shares the config).
    pub fn obs_dim(&self) -> usize {
        self.envs.first().map_or(0, Env::obs_dim)
    }

    /// Observations of every environment, `N × obs_dim`.
    pub fn observations(&self, out: &mut [f32]) -> Result<(), SimError> {
        let obs_dim = self.obs_dim();
        if out.len() != self.envs.len() * obs_dim {
            return Err(SimError::InvalidConfig(format!(
                "observation buffer has {} floats, expected {}",
                out.len(),
                self.envs.len() * obs_dim
            )));
        }
        out.par_chunks_mut(obs_dim)
            .zip(self.envs.par_iter())
            .try_for_each(|(o, env)| env.observation_into(o))
    }

    /// Steps every environment with its action (`actions.len() == N`).
    pub fn step(&mut self, actions: &[[f64; 2]]) -> Result<BatchStep, SimError> {
        let n = self.envs.len();
        if actions.len() != n {
            return Err(SimError::InvalidAction(format!(
                "got {} actions for {n} environments",
                actions.len()
            )));
        }
        let base = self.base_seed;
        let auto = self.autoreset;
        let obs_dim = self.obs_dim();
        let results: Vec<Result<EnvStepOut, SimError>> = self
            .envs
            .par_iter_mut()
            .zip(self.episodes.par_iter_mut())
            .zip(actions.par_iter())
            .enumerate()
            .map(|(i, ((env, ep), a))| {
                let info = env.step(*a)?.clone();
                let mut obs = vec![0f32; obs_dim];
                env.observation_into(&mut obs)?;
                let mut final_obs = None;
                let mut reset = false;
                if auto == Autoreset::SameStep && info.end != EndReason::Running {
                    *ep += 1;
                    env.reset(episode_seed(base, i, *ep))?;
                    let mut o2 = vec![0f32; obs_dim];
                    env.observation_into(&mut o2)?;
                    final_obs = Some(std::mem::replace(&mut obs, o2));
                    reset = true;
                }
                Ok((info, obs, final_obs, reset))
            })
            .collect();
        let mut out = BatchStep {
            infos: Vec::with_capacity(n),
            obs: Vec::with_capacity(n * obs_dim),
            final_obs: Vec::with_capacity(n),
        };
        for r in results {
            let (info, obs, fin, _) = r?;
            out.infos.push(info);
            out.obs.extend_from_slice(&obs);
            out.final_obs.push(fin);
        }
        Ok(out)
    }
}
