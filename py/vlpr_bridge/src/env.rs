//! `Env` (one environment) and `BatchEnv` (N environments stepped across cores in one call).

use std::sync::Arc;

use numpy::ndarray::{Array2, Array3};
use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArrayLike1, PyArrayLike2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use vlpr_reward::{RewardConfig, StepReward};
use vlpr_sim::anatomy::Difficulty;
use vlpr_sim::batch::{Autoreset, episode_seed};
use vlpr_sim::features::{GEO_DIM, GOAL_DIM, POSE_DIM};
use vlpr_sim::render::RenderConfig;
use vlpr_sim::{BatchEnv, EndReason, Env, Scenario, SimConfig, StepInfo, TargetChoice};

use crate::anatomy::{PyAnatomy, parse_kind};
use crate::config::{PyRenderConfig, PyRewardConfig, PySimConfig};
use crate::core::{Slot, StepOut, parse_context};
use crate::errors::{BResult, BridgeError, detached};
use vlpr_reward::Context;

/// Names of the end reasons, indexed by the `end` code in batch infos.
pub const END_REASONS: [&str; 5] = [
    "running",
    "success",
    "step_limit",
    "unsafe_force",
    "unsafe_penetration",
];

fn end_code(e: EndReason) -> u8 {
    match e {
        EndReason::Running => 0,
        EndReason::Success => 1,
        EndReason::StepLimit => 2,
        EndReason::UnsafeForce => 3,
        EndReason::UnsafePenetration => 4,
    }
}

/// Builds a scenario from the Python arguments.
fn scenario(
    anatomy: Option<&Bound<'_, PyAny>>,
    kinds: Option<Vec<String>>,
    target: Option<&Bound<'_, PyAny>>,
    difficulty: &str,
) -> PyResult<Scenario> {
    let difficulty: Difficulty = difficulty
        .parse()
        .map_err(|e: vlpr_sim::anatomy::UnknownDifficulty| BridgeError::Config(e.to_string()))?;
    let fixed = match anatomy {
        None => None,
        Some(a) => {
            if let Ok(a) = a.extract::<PyRef<'_, PyAnatomy>>() {
                Some(a.inner.clone())
            } else if let Ok(s) = a.extract::<String>() {
                Some(Arc::new(vlpr_sim::anatomy::generate(parse_kind(&s)?, None)))
            } else {
                return Err(
                    BridgeError::Input("anatomy must be an Anatomy or a kind name".into()).into(),
                );
            }
        }
    };
    let choice = match target {
        None => TargetChoice::Random,
        Some(t) if t.is_none() => TargetChoice::Random,
        Some(t) => {
            if let Ok(i) = t.extract::<usize>() {
                TargetChoice::Index(i)
            } else if let Ok(name) = t.extract::<String>() {
                let Some(a) = &fixed else {
                    return Err(BridgeError::Config(
                        "a target name needs a fixed anatomy; use an index with kinds".into(),
                    )
                    .into());
                };
                TargetChoice::Index(a.target_index(&name).ok_or_else(|| {
                    BridgeError::Config(format!("anatomy {:?} has no target {name:?}", a.name))
                })?)
            } else {
                return Err(
                    BridgeError::Input("target must be an int, a name or None".into()).into(),
                );
            }
        }
    };
    match (fixed, kinds) {
        (Some(_), Some(_)) => {
            Err(BridgeError::Config("give either anatomy or kinds, not both".into()).into())
        }
        (Some(_), None) if difficulty != Difficulty::Easy => Err(BridgeError::Config(
            "a difficulty tier needs randomised anatomies (kinds), not a fixed anatomy".into(),
        )
        .into()),
        (Some(a), None) => Ok(Scenario::Fixed {
            anatomy: a,
            target: choice,
        }),
        (None, Some(k)) => {
            let kinds = k
                .iter()
                .map(|s| parse_kind(s))
                .collect::<PyResult<Vec<_>>>()?;
            Ok(Scenario::Randomized {
                kinds,
                target: choice,
                difficulty,
            })
        }
        (None, None) => Err(BridgeError::Config(
            "give an anatomy (Anatomy or kind name) or kinds".into(),
        )
        .into()),
    }
}

fn opt_or_none(v: Option<f64>) -> f64 {
    v.unwrap_or(f64::NAN)
}

fn info_dict<'py>(
    py: Python<'py>,
    info: &StepInfo,
    reward: Option<&StepReward>,
    probs: [f64; 4],
    oracle: usize,
    rule: usize,
    target: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("step", info.step)?;
    d.set_item("tip_mm", PyArray1::from_slice(py, &info.tip_mm))?;
    d.set_item("tip_dir", PyArray1::from_slice(py, &info.tip_dir))?;
    d.set_item("bend_dir", PyArray1::from_slice(py, &info.bend_dir))?;
    d.set_item("progress_mm", info.progress_mm)?;
    d.set_item("progress_delta_mm", info.progress_delta_mm)?;
    d.set_item("deviation_mm", info.deviation_mm)?;
    d.set_item("curvature_per_mm", info.curvature_per_mm)?;
    d.set_item("contact", info.contact)?;
    d.set_item("tip_contact", info.tip_contact)?;
    d.set_item("contact_steps", info.contact_steps)?;
    d.set_item("max_contact_force_n", info.max_contact_force_n)?;
    d.set_item("total_contact_force_n", info.total_contact_force_n)?;
    d.set_item("inserted_mm", info.inserted_mm)?;
    d.set_item("inserted_delta_mm", info.inserted_delta_mm)?;
    d.set_item("rotate_delta_rad", info.rotate_delta_rad)?;
    d.set_item("on_target_path", info.on_target_path)?;
    d.set_item("wrong_branch", info.wrong_branch)?;
    d.set_item("tip_branch", info.tip_branch)?;
    d.set_item("next_bifurcation_mm", info.next_bifurcation_mm)?;
    d.set_item("since_bifurcation_mm", info.since_bifurcation_mm)?;
    d.set_item("remaining_mm", info.remaining_mm)?;
    d.set_item("target_distance_mm", info.target_distance_mm)?;
    d.set_item("end", END_REASONS[end_code(info.end) as usize])?;
    d.set_item("success", info.end == EndReason::Success)?;
    d.set_item("target", target)?;
    let (phi, xi, shaping, terminal) = match reward {
        Some(r) => (r.phi.0, r.xi, r.shaping, r.terminal),
        None => ([[0.0; 2]; 2], 0.0, 0.0, 0.0),
    };
    let phi = Array2::from_shape_vec((2, 2), phi.iter().flatten().copied().collect())
        .map_err(|e| BridgeError::Panic(e.to_string()))?;
    d.set_item("phi", phi.into_pyarray(py))?;
    d.set_item("xi", xi)?;
    d.set_item("shaping", shaping)?;
    d.set_item("terminal_reward", terminal)?;
    d.set_item("probs", PyArray1::from_slice(py, &probs))?;
    d.set_item("oracle", oracle)?;
    d.set_item("rule", rule)?;
    Ok(d)
}

struct Common {
    ctx: Context,
    reward: RewardConfig,
    render: RenderConfig,
}

fn common(
    context: &str,
    reward_config: Option<PyRef<'_, PyRewardConfig>>,
    render_config: Option<PyRef<'_, PyRenderConfig>>,
) -> PyResult<Common> {
    Ok(Common {
        ctx: parse_context(context)?,
        reward: reward_config.map(|r| r.inner.clone()).unwrap_or_default(),
        render: render_config.map(|r| r.inner.clone()).unwrap_or_default(),
    })
}

fn probs_row(p: &[f64]) -> BResult<[f64; 4]> {
    <[f64; 4]>::try_from(p)
        .map_err(|_| BridgeError::Input(format!("probabilities need 4 entries, got {}", p.len())))
}

fn action_of(a: &[f64]) -> BResult<[f64; 2]> {
    let a = <[f64; 2]>::try_from(a)
        .map_err(|_| BridgeError::Input(format!("an action has 2 entries, got {}", a.len())))?;
    if !a.iter().all(|v| v.is_finite()) {
        return Err(BridgeError::Input(format!("action {a:?} is not finite")));
    }
    Ok(a)
}

/// One guidewire navigation environment with the context reward.
#[pyclass(module = "vlpr_bridge._native", name = "Env")]
pub struct PyEnv {
    env: Env,
    slot: Slot,
    c: Common,
}

#[pymethods]
impl PyEnv {
    #[new]
    #[pyo3(signature = (anatomy=None, *, kinds=None, target=None, context="static", sim_config=None, reward_config=None, render_config=None, difficulty="easy"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        anatomy: Option<&Bound<'_, PyAny>>,
        kinds: Option<Vec<String>>,
        target: Option<&Bound<'_, PyAny>>,
        context: &str,
        sim_config: Option<PyRef<'_, PySimConfig>>,
        reward_config: Option<PyRef<'_, PyRewardConfig>>,
        render_config: Option<PyRef<'_, PyRenderConfig>>,
        difficulty: &str,
    ) -> PyResult<Self> {
        let sc = scenario(anatomy, kinds, target, difficulty)?;
        let c = common(context, reward_config, render_config)?;
        let cfg: SimConfig = sim_config.map(|s| s.inner.clone()).unwrap_or_default();
        let env = Env::new(cfg, sc).map_err(BridgeError::from)?;
        Ok(Self {
            env,
            slot: Slot::new(c.ctx, &c.reward),
            c,
        })
    }

    /// Starts an episode; returns (obs float32 [obs_dim], info).
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: u64,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, Bound<'py, PyDict>)> {
        let (env, slot) = (&mut self.env, &mut self.slot);
        let (obs, info) = detached(py, move || {
            env.reset(seed)?;
            let mut obs = vec![0f32; env.obs_dim()];
            slot.on_reset(env, &mut obs)?;
            Ok((obs, env.info()?.clone()))
        })?;
        let target = self.env.world().map_or(0, |w| w.target());
        let d = info_dict(
            py,
            &info,
            None,
            [0.0; 4],
            self.slot.oracle_label().index(),
            self.slot.rule_label().index(),
            target,
        )?;
        Ok((obs.into_pyarray(py), d))
    }

    /// Applies an action a ∈ [-1, 1]²; `probs` is p(g | o_t) for context `external`.
    /// Returns (obs, reward, terminated, truncated, info).
    #[pyo3(signature = (action, *, probs=None))]
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyArrayLike1<'py, f64, AllowTypeChange>,
        probs: Option<PyArrayLike1<'py, f64, AllowTypeChange>>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f32>>,
        f64,
        bool,
        bool,
        Bound<'py, PyDict>,
    )> {
        let a = action_of(
            action
                .as_slice()
                .map_err(|e| BridgeError::Input(e.to_string()))?,
        )?;
        let p = match &probs {
            Some(p) => Some(probs_row(
                p.as_slice()
                    .map_err(|e| BridgeError::Input(e.to_string()))?,
            )?),
            None => None,
        };
        let (env, slot, c) = (&mut self.env, &mut self.slot, &self.c);
        let out: StepOut = detached(py, move || slot.step(env, a, p, &c.reward, None))?;
        let target = self.env.world().map_or(0, |w| w.target());
        let d = info_dict(
            py,
            &out.info,
            Some(&out.reward),
            out.probs,
            out.oracle.index(),
            out.rule.index(),
            target,
        )?;
        let terminated = out.info.end.is_terminal();
        let truncated = out.info.end == EndReason::StepLimit;
        Ok((
            out.obs.into_pyarray(py),
            out.reward.total,
            terminated,
            truncated,
            d,
        ))
    }

    /// The scripted expert's action for the current state, float32 [2].
    fn expert_action<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        let a = self.slot.expert_action(&self.env);
        vec![a[0] as f32, a[1] as f32].into_pyarray(py)
    }

    /// Full fluoroscopy frame: dict(pixels uint8 [H, W], mask uint8 [H, W], tip_px (x, y)).
    fn render_frame<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let (env, slot, cfg) = (&self.env, &mut self.slot, &self.c.render);
        let (pix, mask, tip, n) = detached(py, move || slot.frame(env, cfg))?;
        let d = PyDict::new(py);
        d.set_item(
            "pixels",
            Array2::from_shape_vec((n, n), pix)
                .map_err(|e| BridgeError::Panic(e.to_string()))?
                .into_pyarray(py),
        )?;
        d.set_item(
            "mask",
            Array2::from_shape_vec((n, n), mask)
                .map_err(|e| BridgeError::Panic(e.to_string()))?
                .into_pyarray(py),
        )?;
        d.set_item("tip_px", (tip[0], tip[1]))?;
        Ok(d)
    }

    /// The classifier's o_t: dict(image uint8 [S, S], s_pose [12], g_goal [4], s_geo [8]) float32.
    fn classifier_inputs<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.c.render.crop_size_px;
        let (env, slot, cfg) = (&self.env, &mut self.slot, &self.c.render);
        let (img, o) = detached(py, move || {
            let mut img = vec![0u8; s * s];
            slot.crop_into(env, cfg, &mut img)?;
            Ok((img, env.observation()?))
        })?;
        let d = PyDict::new(py);
        d.set_item(
            "image",
            Array2::from_shape_vec((s, s), img)
                .map_err(|e| BridgeError::Panic(e.to_string()))?
                .into_pyarray(py),
        )?;
        d.set_item("s_pose", PyArray1::from_slice(py, &o.s_pose))?;
        d.set_item("g_goal", PyArray1::from_slice(py, &o.g_goal))?;
        d.set_item("s_geo", PyArray1::from_slice(py, &o.s_geo))?;
        Ok(d)
    }

    /// Wire node positions from the tip, mm, float64 [K, 3].
    fn wire_nodes_mm<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
        let w = self
            .env
            .wire()
            .ok_or_else(|| BridgeError::Input("env used before reset".into()))?;
        let v: Vec<f64> = w.nodes_mm().iter().flat_map(|p| [p.x, p.y, p.z]).collect();
        let n = v.len() / 3;
        Ok(Array2::from_shape_vec((n, 3), v)
            .map_err(|e| BridgeError::Panic(e.to_string()))?
            .into_pyarray(py))
    }

    /// The anatomy of the running episode (None before reset).
    #[getter]
    fn anatomy(&self) -> Option<PyAnatomy> {
        self.env.world().map(|w| PyAnatomy {
            inner: w.anatomy.clone(),
        })
    }

    /// Target index of the running episode (None before reset).
    #[getter]
    fn target(&self) -> Option<usize> {
        self.env.world().map(|w| w.target())
    }

    /// The context source name.
    #[getter]
    fn context(&self) -> &'static str {
        self.c.ctx.name()
    }

    /// The simulator configuration.
    #[getter]
    fn sim_config(&self) -> PySimConfig {
        PySimConfig {
            inner: self.env.config().clone(),
        }
    }
}

/// N environments stepped in one call across cores, with autoreset in the same step.
#[pyclass(module = "vlpr_bridge._native", name = "BatchEnv")]
pub struct PyBatchEnv {
    batch: BatchEnv,
    slots: Vec<Slot>,
    episodes: Vec<u64>,
    base_seed: u64,
    autoreset: bool,
    c: Common,
}

type BatchOut = (Vec<StepOut>, Vec<usize>);

impl PyBatchEnv {
    fn targets(&self) -> Vec<usize> {
        self.batch
            .envs()
            .iter()
            .map(|e| e.world().map_or(0, |w| w.target()))
            .collect()
    }
}

#[pymethods]
impl PyBatchEnv {
    #[new]
    #[pyo3(signature = (num_envs, anatomy=None, *, kinds=None, target=None, context="static", sim_config=None, reward_config=None, render_config=None, autoreset=true, difficulty="easy"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        num_envs: usize,
        anatomy: Option<&Bound<'_, PyAny>>,
        kinds: Option<Vec<String>>,
        target: Option<&Bound<'_, PyAny>>,
        context: &str,
        sim_config: Option<PyRef<'_, PySimConfig>>,
        reward_config: Option<PyRef<'_, PyRewardConfig>>,
        render_config: Option<PyRef<'_, PyRenderConfig>>,
        autoreset: bool,
        difficulty: &str,
    ) -> PyResult<Self> {
        let sc = scenario(anatomy, kinds, target, difficulty)?;
        let c = common(context, reward_config, render_config)?;
        let cfg: SimConfig = sim_config.map(|s| s.inner.clone()).unwrap_or_default();
        let batch =
            BatchEnv::new(cfg, sc, num_envs, Autoreset::Disabled).map_err(BridgeError::from)?;
        let slots = (0..num_envs).map(|_| Slot::new(c.ctx, &c.reward)).collect();
        Ok(Self {
            batch,
            slots,
            episodes: vec![0; num_envs],
            base_seed: 0,
            autoreset,
            c,
        })
    }

    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.batch.len()
    }

    fn __len__(&self) -> usize {
        self.batch.len()
    }

    /// Resets every environment; env i's k-th episode uses `vlpr_sim::batch::episode_seed(seed, i, k)`.
    /// Returns (obs float32 [N, obs_dim], info dict of arrays).
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: u64,
    ) -> PyResult<(Bound<'py, numpy::PyArray2<f32>>, Bound<'py, PyDict>)> {
        let n = self.batch.len();
        let dim = self.batch.obs_dim();
        let (batch, slots) = (&mut self.batch, &mut self.slots);
        let obs = detached(py, move || {
            batch.reset(seed)?;
            let mut obs = vec![0f32; n * dim];
            obs.par_chunks_mut(dim)
                .zip(slots.par_iter_mut())
                .zip(batch.envs().par_iter())
                .try_for_each(|((o, s), e)| s.on_reset(e, o))?;
            Ok(obs)
        })?;
        self.base_seed = seed;
        self.episodes.iter_mut().for_each(|e| *e = 0);
        let infos: BResult<Vec<StepInfo>> = self
            .batch
            .envs()
            .iter()
            .map(|e| Ok(e.info()?.clone()))
            .collect();
        let outs: Vec<StepOut> = infos?
            .into_iter()
            .zip(&self.slots)
            .map(|(info, s)| StepOut {
                info,
                reward: StepReward {
                    phi: vlpr_reward::Phi::default(),
                    xi: 0.0,
                    shaping: 0.0,
                    terminal: 0.0,
                    total: 0.0,
                },
                probs: [0.0; 4],
                oracle: s.oracle_label(),
                rule: s.rule_label(),
                obs: Vec::new(),
                final_obs: None,
                reset: false,
            })
            .collect();
        let d = batch_info(py, &outs, &self.targets(), dim)?;
        Ok((
            Array2::from_shape_vec((n, dim), obs)
                .map_err(|e| BridgeError::Panic(e.to_string()))?
                .into_pyarray(py),
            d,
        ))
    }

    /// Steps every environment: `actions` [N, 2]; `probs` [N, 4] is p(g | o_t) for context
    /// `external`. Returns (obs [N, obs_dim] float32, reward [N] float64, terminated [N] bool,
    /// truncated [N] bool, info dict of arrays; `final_obs` [N, obs_dim] and `reset` [N] bool for
    /// the environments that ended and were reset in this call).
    #[pyo3(signature = (actions, *, probs=None))]
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyArrayLike2<'py, f64, AllowTypeChange>,
        probs: Option<PyArrayLike2<'py, f64, AllowTypeChange>>,
    ) -> PyResult<(
        Bound<'py, numpy::PyArray2<f32>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyDict>,
    )> {
        let n = self.batch.len();
        let a = actions.as_array();
        if a.shape() != [n, 2] {
            return Err(BridgeError::Input(format!(
                "actions must have shape [{n}, 2], got {:?}",
                a.shape()
            ))
            .into());
        }
        let acts: Vec<[f64; 2]> = a
            .rows()
            .into_iter()
            .map(|r| action_of(&[r[0], r[1]]))
            .collect::<BResult<_>>()?;
        let ps: Option<Vec<[f64; 4]>> = match &probs {
            None => None,
            Some(p) => {
                let p = p.as_array();
                if p.shape() != [n, 4] {
                    return Err(BridgeError::Input(format!(
                        "probs must have shape [{n}, 4], got {:?}",
                        p.shape()
                    ))
                    .into());
                }
                Some(
                    p.rows()
                        .into_iter()
                        .map(|r| [r[0], r[1], r[2], r[3]])
                        .collect(),
                )
            }
        };
        let (base, auto) = (self.base_seed, self.autoreset);
        let (batch, slots, episodes, c) = (
            &mut self.batch,
            &mut self.slots,
            &mut self.episodes,
            &self.c,
        );
        let (outs, targets): BatchOut = detached(py, move || {
            let outs = batch
                .envs_mut()
                .par_iter_mut()
                .zip(slots.par_iter_mut())
                .zip(episodes.par_iter_mut())
                .enumerate()
                .map(|(i, ((env, slot), ep))| {
                    let seed = auto.then(|| episode_seed(base, i, *ep + 1));
                    let out =
                        slot.step(env, acts[i], ps.as_ref().map(|p| p[i]), &c.reward, seed)?;
                    if out.reset {
                        *ep += 1;
                    }
                    Ok(out)
                })
                .collect::<BResult<Vec<_>>>()?;
            let targets = batch
                .envs()
                .iter()
                .map(|e| e.world().map_or(0, |w| w.target()))
                .collect();
            Ok((outs, targets))
        })?;
        let dim = self.batch.obs_dim();
        let mut obs = Vec::with_capacity(n * dim);
        for o in &outs {
            obs.extend_from_slice(&o.obs);
        }
        let reward: Vec<f64> = outs.iter().map(|o| o.reward.total).collect();
        let terminated: Vec<bool> = outs.iter().map(|o| o.info.end.is_terminal()).collect();
        let truncated: Vec<bool> = outs
            .iter()
            .map(|o| o.info.end == EndReason::StepLimit)
            .collect();
        let d = batch_info(py, &outs, &targets, dim)?;
        Ok((
            Array2::from_shape_vec((n, dim), obs)
                .map_err(|e| BridgeError::Panic(e.to_string()))?
                .into_pyarray(py),
            reward.into_pyarray(py),
            terminated.into_pyarray(py),
            truncated.into_pyarray(py),
            d,
        ))
    }

    /// The scripted expert's actions for the current states, float32 [N, 2].
    fn expert_actions<'py>(
        &mut self,
        py: Python<'py>,
    ) -> PyResult<Bound<'py, numpy::PyArray2<f32>>> {
        let (batch, slots) = (&self.batch, &mut self.slots);
        let v: Vec<f32> = detached(py, move || {
            Ok(batch
                .envs()
                .par_iter()
                .zip(slots.par_iter_mut())
                .flat_map_iter(|(e, s)| s.expert_action(e).map(|x| x as f32))
                .collect())
        })?;
        let n = v.len() / 2;
        Ok(Array2::from_shape_vec((n, 2), v)
            .map_err(|e| BridgeError::Panic(e.to_string()))?
            .into_pyarray(py))
    }

    /// The classifier's o_t for every env: dict(image uint8 [N, S, S], s_pose [N, 12], g_goal [N, 4],
    /// s_geo [N, 8]) float32; rendered across cores with the GIL released.
    fn classifier_inputs<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let n = self.batch.len();
        let s = self.c.render.crop_size_px;
        let (batch, slots, cfg) = (&self.batch, &mut self.slots, &self.c.render);
        let (img, pose, goal, geo) = detached(py, move || {
            let mut img = vec![0u8; n * s * s];
            let mut pose = vec![0f32; n * POSE_DIM];
            let mut goal = vec![0f32; n * GOAL_DIM];
            let mut geo = vec![0f32; n * GEO_DIM];
            img.par_chunks_mut(s * s)
                .zip(pose.par_chunks_mut(POSE_DIM))
                .zip(goal.par_chunks_mut(GOAL_DIM))
                .zip(geo.par_chunks_mut(GEO_DIM))
                .zip(batch.envs().par_iter().zip(slots.par_iter_mut()))
                .try_for_each(|((((im, p), g), ge), (e, sl))| -> BResult<()> {
                    sl.crop_into(e, cfg, im)?;
                    let o = e.observation()?;
                    p.copy_from_slice(&o.s_pose);
                    g.copy_from_slice(&o.g_goal);
                    ge.copy_from_slice(&o.s_geo);
                    Ok(())
                })?;
            Ok((img, pose, goal, geo))
        })?;
        let d = PyDict::new(py);
        let err = |e: numpy::ndarray::ShapeError| BridgeError::Panic(e.to_string());
        d.set_item(
            "image",
            Array3::from_shape_vec((n, s, s), img)
                .map_err(err)?
                .into_pyarray(py),
        )?;
        d.set_item(
            "s_pose",
            Array2::from_shape_vec((n, POSE_DIM), pose)
                .map_err(err)?
                .into_pyarray(py),
        )?;
        d.set_item(
            "g_goal",
            Array2::from_shape_vec((n, GOAL_DIM), goal)
                .map_err(err)?
                .into_pyarray(py),
        )?;
        d.set_item(
            "s_geo",
            Array2::from_shape_vec((n, GEO_DIM), geo)
                .map_err(err)?
                .into_pyarray(py),
        )?;
        Ok(d)
    }

    /// The full frame of env `index`: dict(pixels, mask, tip_px).
    fn render_frame<'py>(&mut self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyDict>> {
        let env = self
            .batch
            .envs()
            .get(index)
            .ok_or_else(|| BridgeError::Input(format!("env index {index} out of range")))?;
        let slot = self
            .slots
            .get_mut(index)
            .ok_or_else(|| BridgeError::Input(format!("env index {index} out of range")))?;
        let cfg = &self.c.render;
        let (pix, mask, tip, n) = detached(py, move || slot.frame(env, cfg))?;
        let d = PyDict::new(py);
        d.set_item(
            "pixels",
            Array2::from_shape_vec((n, n), pix)
                .map_err(|e| BridgeError::Panic(e.to_string()))?
                .into_pyarray(py),
        )?;
        d.set_item(
            "mask",
            Array2::from_shape_vec((n, n), mask)
                .map_err(|e| BridgeError::Panic(e.to_string()))?
                .into_pyarray(py),
        )?;
        d.set_item("tip_px", (tip[0], tip[1]))?;
        Ok(d)
    }

    /// The context source name.
    #[getter]
    fn context(&self) -> &'static str {
        self.c.ctx.name()
    }

    /// The simulator configuration.
    #[getter]
    fn sim_config(&self) -> PySimConfig {
        PySimConfig {
            inner: self
                .batch
                .envs()
                .first()
                .map(|e| e.config().clone())
                .unwrap_or_default(),
        }
    }
}

fn batch_info<'py>(
    py: Python<'py>,
    outs: &[StepOut],
    targets: &[usize],
    obs_dim: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let n = outs.len();
    let d = PyDict::new(py);
    macro_rules! col {
        ($name:expr, $f:expr) => {
            d.set_item(
                $name,
                outs.iter().map($f).collect::<Vec<_>>().into_pyarray(py),
            )?;
        };
    }
    macro_rules! col3 {
        ($name:expr, $f:expr) => {
            let v: Vec<f64> = outs.iter().flat_map($f).collect();
            d.set_item(
                $name,
                Array2::from_shape_vec((n, 3), v)
                    .map_err(|e| BridgeError::Panic(e.to_string()))?
                    .into_pyarray(py),
            )?;
        };
    }
    col!("step", |o| o.info.step);
    col3!("tip_mm", |o| o.info.tip_mm);
    col3!("tip_dir", |o| o.info.tip_dir);
    col3!("bend_dir", |o| o.info.bend_dir);
    col!("progress_mm", |o| o.info.progress_mm);
    col!("progress_delta_mm", |o| o.info.progress_delta_mm);
    col!("deviation_mm", |o| o.info.deviation_mm);
    col!("curvature_per_mm", |o| o.info.curvature_per_mm);
    col!("contact", |o| o.info.contact);
    col!("tip_contact", |o| o.info.tip_contact);
    col!("contact_steps", |o| o.info.contact_steps);
    col!("max_contact_force_n", |o| o.info.max_contact_force_n);
    col!("total_contact_force_n", |o| o.info.total_contact_force_n);
    col!("inserted_mm", |o| o.info.inserted_mm);
    col!("inserted_delta_mm", |o| o.info.inserted_delta_mm);
    col!("rotate_delta_rad", |o| o.info.rotate_delta_rad);
    col!("on_target_path", |o| o.info.on_target_path);
    col!("wrong_branch", |o| o.info.wrong_branch);
    col!("tip_branch", |o| o.info.tip_branch as u32);
    col!("next_bifurcation_mm", |o| opt_or_none(
        o.info.next_bifurcation_mm
    ));
    col!("since_bifurcation_mm", |o| opt_or_none(
        o.info.since_bifurcation_mm
    ));
    col!("remaining_mm", |o| o.info.remaining_mm);
    col!("target_distance_mm", |o| o.info.target_distance_mm);
    col!("end", |o| end_code(o.info.end));
    col!("success", |o| o.info.end == EndReason::Success);
    col!("xi", |o| o.reward.xi);
    col!("shaping", |o| o.reward.shaping);
    col!("terminal_reward", |o| o.reward.terminal);
    col!("oracle", |o| o.oracle.index() as u8);
    col!("rule", |o| o.rule.index() as u8);
    col!("reset", |o| o.reset);
    d.set_item("target", targets.to_vec().into_pyarray(py))?;
    let phi: Vec<f64> = outs
        .iter()
        .flat_map(|o| o.reward.phi.0.into_iter().flatten())
        .collect();
    d.set_item(
        "phi",
        Array3::from_shape_vec((n, 2, 2), phi)
            .map_err(|e| BridgeError::Panic(e.to_string()))?
            .into_pyarray(py),
    )?;
    let probs: Vec<f64> = outs.iter().flat_map(|o| o.probs).collect();
    d.set_item(
        "probs",
        Array2::from_shape_vec((n, 4), probs)
            .map_err(|e| BridgeError::Panic(e.to_string()))?
            .into_pyarray(py),
    )?;
    let mut fin: Vec<f32> = Vec::with_capacity(n * obs_dim);
    for o in outs {
        match &o.final_obs {
            Some(f) => fin.extend_from_slice(f),
            None => fin.extend(std::iter::repeat_n(0.0, obs_dim)),
        }
    }
    d.set_item(
        "final_obs",
        Array2::from_shape_vec((n, obs_dim), fin)
            .map_err(|e| BridgeError::Panic(e.to_string()))?
            .into_pyarray(py),
    )?;
    Ok(d)
}

/// A fluoroscopy renderer of one anatomy, for wires given by the caller.
#[pyclass(module = "vlpr_bridge._native", name = "Renderer", frozen)]
pub struct PyRenderer {
    inner: vlpr_sim::render::Renderer,
}

#[pymethods]
impl PyRenderer {
    #[new]
    #[pyo3(signature = (anatomy, *, config=None))]
    fn new(
        py: Python<'_>,
        anatomy: PyRef<'_, PyAnatomy>,
        config: Option<PyRef<'_, PyRenderConfig>>,
    ) -> PyResult<Self> {
        let a = anatomy.inner.clone();
        let cfg = config.map(|c| c.inner.clone()).unwrap_or_default();
        let inner = detached(py, move || Ok(vlpr_sim::render::Renderer::new(&a, &cfg)?))?;
        Ok(Self { inner })
    }

    /// Full frame of a wire (nodes from the tip, mm, [K, 3]): dict(pixels, mask, tip_px).
    #[pyo3(signature = (wire_mm, *, wire_radius_mm, seed=0))]
    fn frame<'py>(
        &self,
        py: Python<'py>,
        wire_mm: PyArrayLike2<'py, f64, AllowTypeChange>,
        wire_radius_mm: f64,
        seed: u64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let nodes = wire_nodes(&wire_mm)?;
        let r = &self.inner;
        let f = detached(py, move || {
            let mut f = vlpr_sim::render::Frame::new();
            r.frame(&nodes, wire_radius_mm, seed, &mut f)?;
            Ok(f)
        })?;
        image_dict(py, f.pixels, f.mask, f.tip_px, f.size_px)
    }

    /// Tip crop I_t of a wire: dict(pixels, mask, tip_px).
    #[pyo3(signature = (wire_mm, *, wire_radius_mm, seed=0))]
    fn crop<'py>(
        &self,
        py: Python<'py>,
        wire_mm: PyArrayLike2<'py, f64, AllowTypeChange>,
        wire_radius_mm: f64,
        seed: u64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let nodes = wire_nodes(&wire_mm)?;
        let r = &self.inner;
        let c = detached(py, move || {
            let mut c = vlpr_sim::render::Crop::new();
            r.crop(&nodes, wire_radius_mm, seed, &mut c)?;
            Ok(c)
        })?;
        image_dict(py, c.pixels, c.mask, c.tip_px, c.size_px)
    }

    /// Pixel (x, y) of a world point, mm.
    fn world_to_pixel(&self, point_mm: [f64; 3]) -> (f64, f64) {
        let p = self
            .inner
            .world_to_pixel(&nalgebra::Vector3::from(point_mm));
        (p[0], p[1])
    }

    /// Side of the full frame, px.
    #[getter]
    fn image_size_px(&self) -> usize {
        self.inner.image_size_px()
    }

    /// Pixel spacing of the full frame, mm.
    #[getter]
    fn mm_per_px(&self) -> f64 {
        self.inner.mm_per_px()
    }
}

fn wire_nodes(w: &PyArrayLike2<'_, f64, AllowTypeChange>) -> PyResult<Vec<nalgebra::Vector3<f64>>> {
    let a = w.as_array();
    if a.shape().get(1) != Some(&3) {
        return Err(BridgeError::Input(format!(
            "wire_mm must have shape [K, 3], got {:?}",
            a.shape()
        ))
        .into());
    }
    Ok(a.rows()
        .into_iter()
        .map(|r| nalgebra::Vector3::new(r[0], r[1], r[2]))
        .collect())
}

fn image_dict<'py>(
    py: Python<'py>,
    pix: Vec<u8>,
    mask: Vec<u8>,
    tip: [f64; 2],
    n: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let w = pix.len().checked_div(n).unwrap_or(0);
    d.set_item(
        "pixels",
        Array2::from_shape_vec((n, w), pix)
            .map_err(|e| BridgeError::Panic(e.to_string()))?
            .into_pyarray(py),
    )?;
    d.set_item(
        "mask",
        Array2::from_shape_vec((n, w), mask)
            .map_err(|e| BridgeError::Panic(e.to_string()))?
            .into_pyarray(py),
    )?;
    d.set_item("tip_px", (tip[0], tip[1]))?;
    Ok(d)
}

/// Steps a `vlpr_sim::BatchEnv` (autoreset in the same step, random actions from a fixed seed)
/// `steps` times with the GIL released and no Python in the loop; returns env steps per second.
#[pyfunction]
#[pyo3(signature = (num_envs, steps, *, anatomy="coronary", seed=0))]
pub fn bench_raw(
    py: Python<'_>,
    num_envs: usize,
    steps: usize,
    anatomy: &str,
    seed: u64,
) -> PyResult<f64> {
    let kind = parse_kind(anatomy)?;
    detached(py, move || {
        let sc = Scenario::fixed(
            vlpr_sim::anatomy::generate(kind, None),
            TargetChoice::Random,
        );
        let mut b = BatchEnv::new(SimConfig::default(), sc, num_envs, Autoreset::SameStep)?;
        b.reset(seed)?;
        let mut rng = vlpr_sim::rng::SplitMix64::new(seed);
        let t0 = std::time::Instant::now();
        for _ in 0..steps {
            let acts: Vec<[f64; 2]> = (0..num_envs)
                .map(|_| [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)])
                .collect();
            b.step(&acts)?;
        }
        Ok((steps * num_envs) as f64 / t0.elapsed().as_secs_f64().max(1e-9))
    })
}
