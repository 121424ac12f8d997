//! `Env` (one environment) and `BatchEnv` (N environments stepped across cores in one call): thin
//! conversions around `vlpr_reward::EpisodeEnv` and `vlpr_reward::ContextBatch`, which hold the
//! episode logic (phase tracker, autoreset, divergence handling, render seeding).

use std::sync::Arc;

use numpy::ndarray::{Array2, Array3};
use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArrayLike1, PyArrayLike2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use rayon::prelude::*;
use vlpr_reward::{Context, ContextBatch, EpisodeEnv, EpisodeStep, Fault, RewardConfig};
use vlpr_sim::anatomy::Difficulty;
use vlpr_sim::features::{GEO_DIM, GOAL_DIM, MAP_DIM, POSE_DIM};
use vlpr_sim::render::RenderConfig;
use vlpr_sim::{EndReason, Scenario, SimConfig, StepInfo, TargetChoice};

use crate::anatomy::{PyAnatomy, parse_kind};
use crate::config::{PyRenderConfig, PyRewardConfig, PySimConfig};
use crate::errors::{BResult, BridgeError, detached, guard};

/// Names of the end reasons, indexed by the `end` code in batch infos.
pub const END_REASONS: [&str; 6] = [
    "running",
    "success",
    "step_limit",
    "unsafe_force",
    "unsafe_penetration",
    "diverged",
];

fn end_code(e: EndReason) -> u8 {
    match e {
        EndReason::Running => 0,
        EndReason::Success => 1,
        EndReason::StepLimit => 2,
        EndReason::UnsafeForce => 3,
        EndReason::UnsafePenetration => 4,
        EndReason::Diverged => 5,
    }
}

fn end_name(e: EndReason) -> &'static str {
    END_REASONS
        .get(usize::from(end_code(e)))
        .copied()
        .unwrap_or("running")
}

/// Parses a context name into the bridge's error type.
fn parse_context(s: &str) -> BResult<Context> {
    s.parse().map_err(BridgeError::from)
}

fn parse_fault(s: &str) -> BResult<Fault> {
    match s {
        "diverge" => Ok(Fault::Diverge),
        "panic" => Ok(Fault::Panic),
        other => Err(BridgeError::Input(format!(
            "unknown fault `{other}` (expected diverge or panic)"
        ))),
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
                let k = parse_kind(&s)?;
                Some(Arc::new(guard(|| {
                    Ok(vlpr_sim::anatomy::generate(k, None))
                })?))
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

fn shape_err(array: &'static str, expected: String, got: &[usize]) -> BridgeError {
    BridgeError::Shape {
        array,
        expected,
        got: got.to_vec(),
    }
}

fn arr2<T: numpy::Element>(rows: usize, cols: usize, v: Vec<T>) -> BResult<Array2<T>> {
    let n = v.len();
    Array2::from_shape_vec((rows, cols), v)
        .map_err(|_| shape_err("output", format!("[{rows}, {cols}]"), &[n]))
}

fn arr3<T: numpy::Element>(a: usize, b: usize, c: usize, v: Vec<T>) -> BResult<Array3<T>> {
    let n = v.len();
    Array3::from_shape_vec((a, b, c), v)
        .map_err(|_| shape_err("output", format!("[{a}, {b}, {c}]"), &[n]))
}

/// The values of one step that the info dicts report (single and batch share this).
struct Row<'a> {
    info: &'a StepInfo,
    step: Option<&'a EpisodeStep>,
    oracle: usize,
    rule: usize,
    target: usize,
}

impl Row<'_> {
    fn phi(&self) -> [[f64; 2]; 2] {
        self.step.map_or([[0.0; 2]; 2], |s| s.reward.phi.0)
    }
    fn xi(&self) -> f64 {
        self.step.map_or(0.0, |s| s.reward.xi)
    }
    fn shaping(&self) -> f64 {
        self.step.map_or(0.0, |s| s.reward.shaping)
    }
    fn terminal(&self) -> f64 {
        self.step.map_or(0.0, |s| s.reward.terminal)
    }
    fn probs(&self) -> [f64; 4] {
        self.step.map_or([0.0; 4], |s| s.probs)
    }
    fn reset(&self) -> bool {
        self.step.is_some_and(|s| s.reset)
    }
    fn diverged(&self) -> bool {
        self.step.is_some_and(|s| s.diverged.is_some())
    }
}

/// The info dict of one env (values) or of a batch (one array per key, `[N, ...]`). The keys are
/// the same; an optional distance is None in both (the batch: an object array with None entries).
fn info_dict<'py>(py: Python<'py>, rows: &[Row<'_>], batch: bool) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let n = rows.len();
    macro_rules! col {
        ($name:expr, $f:expr) => {
            if batch {
                d.set_item(
                    $name,
                    rows.iter().map($f).collect::<Vec<_>>().into_pyarray(py),
                )?;
            } else if let Some(r) = rows.first() {
                d.set_item($name, ($f)(r))?;
            }
        };
    }
    macro_rules! vec3 {
        ($name:expr, $f:expr) => {
            if batch {
                let v: Vec<f64> = rows.iter().flat_map($f).collect();
                d.set_item($name, arr2(n, 3, v)?.into_pyarray(py))?;
            } else if let Some(r) = rows.first() {
                d.set_item($name, PyArray1::from_slice(py, &($f)(r)))?;
            }
        };
    }
    macro_rules! opt {
        ($name:expr, $f:expr) => {
            if batch {
                let l = PyList::new(py, rows.iter().map($f))?;
                let np = py.import("numpy")?;
                let kw = PyDict::new(py);
                kw.set_item("dtype", py.import("builtins")?.getattr("object")?)?;
                d.set_item($name, np.call_method("array", (l,), Some(&kw))?)?;
            } else if let Some(r) = rows.first() {
                d.set_item($name, ($f)(r))?;
            }
        };
    }
    col!("step", |r: &Row<'_>| r.info.step);
    vec3!("tip_mm", |r: &Row<'_>| r.info.tip_mm);
    vec3!("tip_dir", |r: &Row<'_>| r.info.tip_dir);
    vec3!("bend_dir", |r: &Row<'_>| r.info.bend_dir);
    col!("progress_mm", |r: &Row<'_>| r.info.progress_mm);
    col!("progress_delta_mm", |r: &Row<'_>| r.info.progress_delta_mm);
    col!("deviation_mm", |r: &Row<'_>| r.info.deviation_mm);
    col!("curvature_per_mm", |r: &Row<'_>| r.info.curvature_per_mm);
    col!("contact", |r: &Row<'_>| r.info.contact);
    col!("tip_contact", |r: &Row<'_>| r.info.tip_contact);
    col!("contact_steps", |r: &Row<'_>| r.info.contact_steps);
    col!("max_contact_force_n", |r: &Row<'_>| r
        .info
        .max_contact_force_n);
    col!("total_contact_force_n", |r: &Row<'_>| r
        .info
        .total_contact_force_n);
    col!("inserted_mm", |r: &Row<'_>| r.info.inserted_mm);
    col!("inserted_delta_mm", |r: &Row<'_>| r.info.inserted_delta_mm);
    col!("rotate_delta_rad", |r: &Row<'_>| r.info.rotate_delta_rad);
    col!("on_target_path", |r: &Row<'_>| r.info.on_target_path);
    col!("wrong_branch", |r: &Row<'_>| r.info.wrong_branch);
    col!("tip_branch", |r: &Row<'_>| r.info.tip_branch as u32);
    opt!("next_bifurcation_mm", |r: &Row<'_>| r
        .info
        .next_bifurcation_mm);
    opt!("since_bifurcation_mm", |r: &Row<'_>| r
        .info
        .since_bifurcation_mm);
    col!("remaining_mm", |r: &Row<'_>| r.info.remaining_mm);
    col!("target_distance_mm", |r: &Row<'_>| r
        .info
        .target_distance_mm);
    if batch {
        col!("end", |r: &Row<'_>| end_code(r.info.end));
    } else if let Some(r) = rows.first() {
        d.set_item("end", end_name(r.info.end))?;
    }
    col!("success", |r: &Row<'_>| r.info.end == EndReason::Success);
    col!("diverged", |r: &Row<'_>| r.diverged());
    col!("target", |r: &Row<'_>| r.target);
    col!("xi", |r: &Row<'_>| r.xi());
    col!("shaping", |r: &Row<'_>| r.shaping());
    col!("terminal_reward", |r: &Row<'_>| r.terminal());
    col!("oracle", |r: &Row<'_>| r.oracle);
    col!("rule", |r: &Row<'_>| r.rule);
    if batch {
        col!("reset", |r: &Row<'_>| r.reset());
        let phi: Vec<f64> = rows
            .iter()
            .flat_map(|r| r.phi().into_iter().flatten())
            .collect();
        d.set_item("phi", arr3(n, 2, 2, phi)?.into_pyarray(py))?;
        let probs: Vec<f64> = rows.iter().flat_map(|r| r.probs()).collect();
        d.set_item("probs", arr2(n, 4, probs)?.into_pyarray(py))?;
    } else if let Some(r) = rows.first() {
        let phi: Vec<f64> = r.phi().into_iter().flatten().collect();
        d.set_item("phi", arr2(2, 2, phi)?.into_pyarray(py))?;
        d.set_item("probs", PyArray1::from_slice(py, &r.probs()))?;
    }
    Ok(d)
}

struct Common {
    ctx: Context,
    reward: RewardConfig,
    render: RenderConfig,
    sim: SimConfig,
}

fn common(
    context: &str,
    sim_config: Option<PyRef<'_, PySimConfig>>,
    reward_config: Option<PyRef<'_, PyRewardConfig>>,
    render_config: Option<PyRef<'_, PyRenderConfig>>,
) -> BResult<Common> {
    Ok(Common {
        ctx: parse_context(context)?,
        reward: reward_config.map(|r| r.inner.clone()).unwrap_or_default(),
        render: render_config.map(|r| r.inner.clone()).unwrap_or_default(),
        sim: sim_config.map(|s| s.inner.clone()).unwrap_or_default(),
    })
}

fn action_of(a: &[f64], row: Option<usize>) -> BResult<[f64; 2]> {
    let a = <[f64; 2]>::try_from(a).map_err(|_| shape_err("action", "[2]".into(), &[a.len()]))?;
    if !a.iter().all(|v| v.is_finite()) {
        let at = row.map_or(String::new(), |r| format!(" (row {r})"));
        return Err(BridgeError::Input(format!(
            "action {a:?}{at} is not finite"
        )));
    }
    Ok(a)
}

fn image_of<'py>(
    py: Python<'py>,
    pix: &[u8],
    mask: &[u8],
    tip: [f64; 2],
    side: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let w = pix.len().checked_div(side).unwrap_or(0);
    d.set_item("pixels", arr2(side, w, pix.to_vec())?.into_pyarray(py))?;
    d.set_item("mask", arr2(side, w, mask.to_vec())?.into_pyarray(py))?;
    d.set_item("tip_px", (tip[0], tip[1]))?;
    Ok(d)
}

/// The classifier's o_t of `envs` into flat buffers (rendered across cores).
type ClassifierBufs = (Vec<u8>, Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>);
fn classifier_bufs(envs: &mut [EpisodeEnv], cfg: &RenderConfig) -> BResult<ClassifierBufs> {
    let n = envs.len();
    let s = cfg.crop_size_px;
    let mut img = vec![0u8; n * s * s];
    let mut pose = vec![0f32; n * POSE_DIM];
    let mut goal = vec![0f32; n * GOAL_DIM];
    let mut geo = vec![0f32; n * GEO_DIM];
    let mut map = vec![0f32; n * MAP_DIM];
    img.par_chunks_mut(s * s)
        .zip(pose.par_chunks_mut(POSE_DIM))
        .zip(goal.par_chunks_mut(GOAL_DIM))
        .zip(geo.par_chunks_mut(GEO_DIM))
        .zip(map.par_chunks_mut(MAP_DIM))
        .zip(envs.par_iter_mut())
        .try_for_each(|(((((im, p), g), ge), m), e)| -> BResult<()> {
            e.crop_into(cfg, im)?;
            let o = e.env().observation()?;
            p.copy_from_slice(&o.s_pose);
            g.copy_from_slice(&o.g_goal);
            ge.copy_from_slice(&o.s_geo);
            m.copy_from_slice(&e.env().map_cues()?);
            Ok(())
        })?;
    Ok((img, pose, goal, geo, map))
}

/// One guidewire navigation environment with the context reward.
#[pyclass(module = "vlpr_bridge._native", name = "Env")]
pub struct PyEnv {
    ep: EpisodeEnv,
    c: Common,
}

impl PyEnv {
    fn row<'a>(&'a self, info: &'a StepInfo, step: Option<&'a EpisodeStep>) -> Row<'a> {
        Row {
            info,
            step,
            oracle: step.map_or(self.ep.oracle_label(), |s| s.oracle).index(),
            rule: step.map_or(self.ep.rule_label(), |s| s.rule).index(),
            target: self.ep.target(),
        }
    }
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
        let c = common(context, sim_config, reward_config, render_config)?;
        let ep = guard(|| Ok(EpisodeEnv::new(c.sim.clone(), sc, c.ctx, &c.reward, 0)?))?;
        Ok(Self { ep, c })
    }

    /// Starts an episode; returns (obs float32 [obs_dim], info).
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: u64,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, Bound<'py, PyDict>)> {
        let ep = &mut self.ep;
        let (obs, info) = detached(py, move || {
            let obs = ep.reset_seed(seed)?;
            Ok((obs, ep.env().info()?.clone()))
        })?;
        let d = info_dict(py, &[self.row(&info, None)], false)?;
        Ok((PyArray1::from_slice(py, &obs), d))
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
        let a = action.as_array();
        let a = action_of(&a.iter().copied().collect::<Vec<_>>(), None)?;
        let p = match &probs {
            Some(p) => {
                let v: Vec<f64> = p.as_array().iter().copied().collect();
                Some(
                    <[f64; 4]>::try_from(v.as_slice())
                        .map_err(|_| shape_err("probs", "[4]".into(), &[v.len()]))?,
                )
            }
            None => None,
        };
        let (ep, c) = (&mut self.ep, &self.c);
        let out = detached(py, move || Ok(ep.step(a, p, &c.reward, false)?))?;
        let d = info_dict(py, &[self.row(&out.info, Some(&out))], false)?;
        Ok((
            PyArray1::from_slice(py, &out.obs),
            out.reward.total,
            out.terminated(),
            out.truncated(),
            d,
        ))
    }

    /// The scripted expert's action for the current state, float32 [2].
    fn expert_action<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let ep = &mut self.ep;
        let a = detached(py, move || {
            if ep.env().world().is_none() {
                return Err(vlpr_reward::EpisodeError::NeedsReset.into());
            }
            Ok(ep.expert_action())
        })?;
        Ok(PyArray1::from_slice(py, &[a[0] as f32, a[1] as f32]))
    }

    /// Full fluoroscopy frame: dict(pixels uint8 [H, W], mask uint8 [H, W], tip_px (x, y)).
    fn render_frame<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let (ep, cfg) = (&mut self.ep, &self.c.render);
        let f = detached(py, move || Ok(ep.frame(cfg)?.clone()))?;
        image_of(py, &f.pixels, &f.mask, f.tip_px, f.size_px)
    }

    /// The classifier's o_t: dict(image uint8 [S, S], s_pose [12], g_goal [4], s_geo [8], s_map [3])
    /// float32.
    fn classifier_inputs<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.c.render.crop_size_px;
        let (ep, cfg) = (&mut self.ep, &self.c.render);
        let (img, pose, goal, geo, map) =
            detached(py, move || classifier_bufs(std::slice::from_mut(ep), cfg))?;
        let d = PyDict::new(py);
        d.set_item("image", arr2(s, s, img)?.into_pyarray(py))?;
        d.set_item("s_pose", PyArray1::from_slice(py, &pose))?;
        d.set_item("g_goal", PyArray1::from_slice(py, &goal))?;
        d.set_item("s_geo", PyArray1::from_slice(py, &geo))?;
        d.set_item("s_map", PyArray1::from_slice(py, &map))?;
        Ok(d)
    }

    /// Makes the next step run into a fault: `diverge` (the solver reports a divergence) or `panic`.
    /// For fault drills and tests; the episode then ends as `diverged`.
    fn inject_fault(&mut self, fault: &str) -> PyResult<()> {
        self.ep.inject_fault(parse_fault(fault)?);
        Ok(())
    }

    /// Episodes of this env that ended by divergence.
    #[getter]
    fn diverged_episodes(&self) -> u64 {
        self.ep.diverged_episodes()
    }

    /// Wire node positions from the tip, mm, float64 [K, 3].
    fn wire_nodes_mm<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
        let w = self
            .ep
            .env()
            .wire()
            .ok_or(BridgeError::Episode(vlpr_reward::EpisodeError::NeedsReset))?;
        let v: Vec<f64> = w.nodes_mm().iter().flat_map(|p| [p.x, p.y, p.z]).collect();
        let n = v.len() / 3;
        Ok(arr2(n, 3, v)?.into_pyarray(py))
    }

    /// The anatomy of the running episode (None before reset).
    #[getter]
    fn anatomy(&self) -> Option<PyAnatomy> {
        self.ep.env().world().map(|w| PyAnatomy {
            inner: w.anatomy.clone(),
        })
    }

    /// Target index of the running episode (None before reset).
    #[getter]
    fn target(&self) -> Option<usize> {
        self.ep.env().world().map(|w| w.target())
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
            inner: self.ep.env().config().clone(),
        }
    }
}

/// N environments stepped in one call across cores, with autoreset in the same step.
#[pyclass(module = "vlpr_bridge._native", name = "BatchEnv")]
pub struct PyBatchEnv {
    batch: ContextBatch,
    c: Common,
}

impl PyBatchEnv {
    fn rows<'a>(&'a self, infos: &'a [StepInfo], steps: Option<&'a [EpisodeStep]>) -> Vec<Row<'a>> {
        infos
            .iter()
            .zip(self.batch.envs())
            .enumerate()
            .map(|(i, (info, e))| {
                let st = steps.and_then(|s| s.get(i));
                Row {
                    info,
                    step: st,
                    oracle: st.map_or(e.oracle_label(), |s| s.oracle).index(),
                    rule: st.map_or(e.rule_label(), |s| s.rule).index(),
                    // for an env reset in this step: the target of the episode just ended is not
                    // kept; the new one's is reported (as before)
                    target: e.target(),
                }
            })
            .collect()
    }

    fn env_mut(&mut self, index: usize) -> BResult<&mut EpisodeEnv> {
        let n = self.batch.len();
        self.batch.envs_mut().get_mut(index).ok_or_else(|| {
            BridgeError::Input(format!("env index {index} out of range for {n} envs"))
        })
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
        let c = common(context, sim_config, reward_config, render_config)?;
        let batch = guard(|| {
            Ok(ContextBatch::new(
                c.sim.clone(),
                sc,
                num_envs,
                c.ctx,
                c.reward.clone(),
                autoreset,
            )?)
        })?;
        Ok(Self { batch, c })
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
        let batch = &mut self.batch;
        let (obs, infos) = detached(py, move || {
            let obs = batch.reset(seed)?;
            let infos = batch
                .envs()
                .iter()
                .map(|e| Ok(e.env().info()?.clone()))
                .collect::<BResult<Vec<StepInfo>>>()?;
            Ok((obs, infos))
        })?;
        let d = info_dict(py, &self.rows(&infos, None), true)?;
        Ok((arr2(n, self.batch.obs_dim(), obs)?.into_pyarray(py), d))
    }

    /// Steps every environment: `actions` [N, 2]; `probs` [N, 4] is p(g | o_t) for context
    /// `external`. Returns (obs [N, obs_dim] float32, reward [N] float64, terminated [N] bool,
    /// truncated [N] bool, info dict of arrays; `final_obs` [N, obs_dim] and `reset` [N] bool for
    /// the environments that ended and were reset in this call; `diverged` [N] bool where the
    /// episode ended by divergence, counted in `diverged_episodes`).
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
            return Err(shape_err("actions", format!("[{n}, 2]"), a.shape()).into());
        }
        let acts: Vec<[f64; 2]> = a
            .rows()
            .into_iter()
            .enumerate()
            .map(|(i, r)| action_of(&r.iter().copied().collect::<Vec<_>>(), Some(i)))
            .collect::<BResult<_>>()?;
        let ps: Option<Vec<[f64; 4]>> = match &probs {
            None => None,
            Some(p) => {
                let p = p.as_array();
                if p.shape() != [n, 4] {
                    return Err(shape_err("probs", format!("[{n}, 4]"), p.shape()).into());
                }
                Some(
                    p.rows()
                        .into_iter()
                        .map(|r| {
                            let v: Vec<f64> = r.iter().copied().collect();
                            <[f64; 4]>::try_from(v.as_slice()).unwrap_or([f64::NAN; 4])
                        })
                        .collect(),
                )
            }
        };
        let batch = &mut self.batch;
        let outs = detached(py, move || Ok(batch.step(&acts, ps.as_deref())?))?;
        let dim = self.batch.obs_dim();
        let mut obs = Vec::with_capacity(n * dim);
        let mut fin = Vec::with_capacity(n * dim);
        for o in &outs {
            obs.extend_from_slice(&o.obs);
            match &o.final_obs {
                Some(f) => fin.extend_from_slice(f),
                None => fin.extend(std::iter::repeat_n(0.0, dim)),
            }
        }
        let reward: Vec<f64> = outs.iter().map(|o| o.reward.total).collect();
        let terminated: Vec<bool> = outs.iter().map(EpisodeStep::terminated).collect();
        let truncated: Vec<bool> = outs.iter().map(EpisodeStep::truncated).collect();
        let infos: Vec<StepInfo> = outs.iter().map(|o| o.info.clone()).collect();
        let d = info_dict(py, &self.rows(&infos, Some(&outs)), true)?;
        d.set_item("final_obs", arr2(n, dim, fin)?.into_pyarray(py))?;
        Ok((
            arr2(n, dim, obs)?.into_pyarray(py),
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
        let n = self.batch.len();
        let batch = &mut self.batch;
        let v: Vec<f32> = detached(py, move || {
            if batch.envs().iter().any(|e| e.env().world().is_none()) {
                return Err(vlpr_reward::EpisodeError::NeedsReset.into());
            }
            Ok(batch
                .expert_actions()
                .into_iter()
                .flatten()
                .map(|x| x as f32)
                .collect())
        })?;
        Ok(arr2(n, 2, v)?.into_pyarray(py))
    }

    /// The classifier's o_t for every env: dict(image uint8 [N, S, S], s_pose [N, 12], g_goal [N, 4],
    /// s_geo [N, 8], s_map [N, 3]) float32; rendered across cores with the GIL released.
    fn classifier_inputs<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let n = self.batch.len();
        let s = self.c.render.crop_size_px;
        let (batch, cfg) = (&mut self.batch, &self.c.render);
        let (img, pose, goal, geo, map) =
            detached(py, move || classifier_bufs(batch.envs_mut(), cfg))?;
        let d = PyDict::new(py);
        d.set_item("image", arr3(n, s, s, img)?.into_pyarray(py))?;
        d.set_item("s_pose", arr2(n, POSE_DIM, pose)?.into_pyarray(py))?;
        d.set_item("g_goal", arr2(n, GOAL_DIM, goal)?.into_pyarray(py))?;
        d.set_item("s_geo", arr2(n, GEO_DIM, geo)?.into_pyarray(py))?;
        d.set_item("s_map", arr2(n, MAP_DIM, map)?.into_pyarray(py))?;
        Ok(d)
    }

    /// The full frame of env `index`: dict(pixels, mask, tip_px).
    fn render_frame<'py>(&mut self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyDict>> {
        let cfg = self.c.render.clone();
        let ep = self.env_mut(index)?;
        let f = detached(py, move || Ok(ep.frame(&cfg)?.clone()))?;
        image_of(py, &f.pixels, &f.mask, f.tip_px, f.size_px)
    }

    /// Makes the next step of env `index` run into a fault (`diverge` or `panic`); see `Env.inject_fault`.
    fn inject_fault(&mut self, index: usize, fault: &str) -> PyResult<()> {
        let f = parse_fault(fault)?;
        self.env_mut(index)?.inject_fault(f);
        Ok(())
    }

    /// Episodes that ended by divergence, over all envs.
    #[getter]
    fn diverged_episodes(&self) -> u64 {
        self.batch.diverged_episodes()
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
            inner: self.c.sim.clone(),
        }
    }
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
        return Err(shape_err("wire_mm", "[K, 3]".into(), a.shape()).into());
    }
    let mut out = Vec::with_capacity(a.nrows());
    for r in a.rows() {
        let v: Vec<f64> = r.iter().copied().collect();
        let p = <[f64; 3]>::try_from(v.as_slice())
            .map_err(|_| shape_err("wire_mm", "[K, 3]".into(), a.shape()))?;
        out.push(nalgebra::Vector3::from(p));
    }
    Ok(out)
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

/// Steps a `vlpr_reward::ContextBatch` (the vector env's own code path: static context, autoreset
/// in the same step) `steps` times with the GIL released and no Python in the loop; returns env
/// steps per second. `actions` [steps, N, 2] gives the actions (the same ones `bench` then feeds the
/// vector env, so both run the same episodes); without it they are drawn from `seed`. `obs` is the
/// observation mode (`"route"` | `"local"`) the batch computes.
#[pyfunction]
#[pyo3(signature = (num_envs, steps, *, anatomy="coronary", seed=0, actions=None, obs="route"))]
pub fn bench_raw(
    py: Python<'_>,
    num_envs: usize,
    steps: usize,
    anatomy: &str,
    seed: u64,
    actions: Option<numpy::PyArrayLike3<'_, f64, AllowTypeChange>>,
    obs: &str,
) -> PyResult<f64> {
    let kind = parse_kind(anatomy)?;
    let mode: vlpr_sim::features::ObsMode = obs
        .parse()
        .map_err(|e: vlpr_sim::features::UnknownObsMode| BridgeError::Config(e.to_string()))?;
    let sim = SimConfig {
        observation: mode,
        ..SimConfig::default()
    };
    let given: Option<Vec<f64>> = match &actions {
        None => None,
        Some(a) => {
            let v = a.as_array();
            if v.shape() != [steps, num_envs, 2] {
                return Err(
                    shape_err("actions", format!("[{steps}, {num_envs}, 2]"), v.shape()).into(),
                );
            }
            Some(v.iter().copied().collect())
        }
    };
    detached(py, move || {
        let sc = Scenario::fixed(
            vlpr_sim::anatomy::generate(kind, None),
            TargetChoice::Random,
        );
        let mut b = ContextBatch::new(
            sim,
            sc,
            num_envs,
            Context::Static,
            RewardConfig::default(),
            true,
        )?;
        b.reset(seed)?;
        let mut rng = vlpr_sim::rng::SplitMix64::new(seed);
        let all: Vec<[f64; 2]> = match given {
            Some(v) => v.as_chunks::<2>().0.to_vec(),
            None => (0..steps * num_envs)
                .map(|_| [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)])
                .collect(),
        };
        let t0 = std::time::Instant::now();
        for acts in all.chunks_exact(num_envs.max(1)) {
            b.step(acts, None)?;
        }
        Ok((steps * num_envs) as f64 / t0.elapsed().as_secs_f64().max(1e-9))
    })
}
