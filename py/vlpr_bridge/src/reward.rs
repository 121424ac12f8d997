//! The `vlpr-reward` functions (Φ, ξ, W_g, context/static/terminal reward) on NumPy arrays.

use numpy::ndarray::Array2;
use numpy::{
    AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArrayLike1, PyArrayLike2, PyArrayLike3,
    PyArrayMethods,
};
use pyo3::prelude::*;
use vlpr_reward::{Phase, Phi, RewardConfig};
use vlpr_sim::EndReason;

use crate::config::PyRewardConfig;
use crate::errors::{BridgeError, detached, guard};

fn cfg(c: Option<PyRef<'_, PyRewardConfig>>) -> RewardConfig {
    c.map(|c| c.inner.clone()).unwrap_or_default()
}

fn phase_of(p: &Bound<'_, PyAny>) -> PyResult<Phase> {
    if let Ok(i) = p.extract::<usize>() {
        return Phase::from_index(i).ok_or_else(|| {
            BridgeError::Input(format!("phase index {i} out of range 0..=3")).into()
        });
    }
    let s: String = p
        .extract()
        .map_err(|_| BridgeError::Input("phase must be a name or an index".into()))?;
    Ok(s.parse::<Phase>().map_err(BridgeError::from)?)
}

/// ξ = 1 − exp(−(λ_τ τ + λ_e e + λ_κ κ²)) of one state.
#[pyfunction]
#[pyo3(signature = (tau, e, kappa, *, config=None))]
fn risk(tau: f64, e: f64, kappa: f64, config: Option<PyRef<'_, PyRewardConfig>>) -> PyResult<f64> {
    let c = cfg(config);
    Ok(guard(|| Ok(vlpr_reward::risk(tau, e, kappa, &c.risk)?))?)
}

/// ξ of N states (float64 [N]).
#[pyfunction]
#[pyo3(signature = (tau, e, kappa, *, config=None))]
fn risk_batch<'py>(
    py: Python<'py>,
    tau: PyArrayLike1<'py, f64, AllowTypeChange>,
    e: PyArrayLike1<'py, f64, AllowTypeChange>,
    kappa: PyArrayLike1<'py, f64, AllowTypeChange>,
    config: Option<PyRef<'py, PyRewardConfig>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let c = cfg(config);
    let (t, e, k) = (
        tau.to_vec().map_err(not_contig)?,
        e.to_vec().map_err(not_contig)?,
        kappa.to_vec().map_err(not_contig)?,
    );
    let out = detached(py, move || {
        let mut out = vec![0.0; t.len()];
        vlpr_reward::risk_batch(&t, &e, &k, &c.risk, &mut out)?;
        Ok(out)
    })?;
    Ok(out.into_pyarray(py))
}

fn not_contig(e: impl std::fmt::Display) -> PyErr {
    BridgeError::Input(e.to_string()).into()
}

/// W_g(ξ), float64 [2, 2]; `phase` is a name (`cruise`, …) or an index 0..=3.
#[pyfunction]
#[pyo3(signature = (phase, xi, *, config=None))]
fn weights<'py>(
    py: Python<'py>,
    phase: &Bound<'py, PyAny>,
    xi: f64,
    config: Option<PyRef<'py, PyRewardConfig>>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (p, c) = (phase_of(phase)?, cfg(config));
    let w = guard(|| Ok(vlpr_reward::weights(p, xi, &c)?))?;
    mat(py, &w)
}

fn mat<'py>(py: Python<'py>, m: &[[f64; 2]; 2]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    Ok(
        Array2::from_shape_vec((2, 2), m.iter().flatten().copied().collect())
            .map_err(|e| BridgeError::Panic(e.to_string()))?
            .into_pyarray(py),
    )
}

/// Φ = [[Δs, −τ], [−e, −κ²]], float64 [2, 2].
#[pyfunction]
fn phi<'py>(
    py: Python<'py>,
    progress_delta_mm: f64,
    tau: f64,
    deviation_mm: f64,
    curvature_per_mm: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    mat(
        py,
        &Phi::new(progress_delta_mm, tau, deviation_mm, curvature_per_mm).0,
    )
}

fn shape_error(array: &'static str, expected: &str, got: &[usize]) -> PyErr {
    BridgeError::Shape {
        array,
        expected: expected.to_owned(),
        got: got.to_vec(),
    }
    .into()
}

fn rows4(p: &PyArrayLike2<'_, f64, AllowTypeChange>) -> PyResult<Vec<[f64; 4]>> {
    let a = p.as_array();
    if a.shape().get(1) != Some(&4) {
        return Err(shape_error("probs", "[N, 4]", a.shape()));
    }
    let mut out = Vec::with_capacity(a.nrows());
    for r in a.rows() {
        let v: Vec<f64> = r.iter().copied().collect();
        out.push(
            <[f64; 4]>::try_from(v.as_slice())
                .map_err(|_| shape_error("probs", "[N, 4]", a.shape()))?,
        );
    }
    Ok(out)
}

fn mats(p: &PyArrayLike3<'_, f64, AllowTypeChange>) -> PyResult<Vec<[[f64; 2]; 2]>> {
    let a = p.as_array();
    if a.shape().get(1..) != Some(&[2, 2][..]) {
        return Err(shape_error("phi", "[N, 2, 2]", a.shape()));
    }
    let mut out = Vec::with_capacity(a.len_of(numpy::ndarray::Axis(0)));
    for m in a.outer_iter() {
        let v: Vec<f64> = m.iter().copied().collect();
        let f = <[f64; 4]>::try_from(v.as_slice())
            .map_err(|_| shape_error("phi", "[N, 2, 2]", a.shape()))?;
        out.push([[f[0], f[1]], [f[2], f[3]]]);
    }
    Ok(out)
}

/// r = Σ_g p_g ⟨W_g(ξ), Φ⟩_F per row: probs [N, 4], phi [N, 2, 2], xi [N] → float64 [N].
#[pyfunction]
#[pyo3(signature = (probs, phi, xi, *, config=None))]
fn context_reward<'py>(
    py: Python<'py>,
    probs: PyArrayLike2<'py, f64, AllowTypeChange>,
    phi: PyArrayLike3<'py, f64, AllowTypeChange>,
    xi: PyArrayLike1<'py, f64, AllowTypeChange>,
    config: Option<PyRef<'py, PyRewardConfig>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let c = cfg(config);
    let (p, f, x) = (
        rows4(&probs)?,
        mats(&phi)?,
        xi.to_vec().map_err(not_contig)?,
    );
    let out = detached(py, move || {
        let mut out = vec![0.0; p.len()];
        vlpr_reward::context_reward_batch(&p, &f, &x, &c, &mut out)?;
        Ok(out)
    })?;
    Ok(out.into_pyarray(py))
}

/// ⟨W_static, Φ⟩_F per row: phi [N, 2, 2] → float64 [N].
#[pyfunction]
#[pyo3(signature = (phi, *, config=None))]
fn static_reward<'py>(
    py: Python<'py>,
    phi: PyArrayLike3<'py, f64, AllowTypeChange>,
    config: Option<PyRef<'py, PyRewardConfig>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let c = cfg(config);
    let ms = mats(&phi)?;
    let out = guard(|| {
        Ok(ms
            .iter()
            .map(|m| vlpr_reward::static_reward(&Phi(*m), &c))
            .collect::<Result<Vec<_>, _>>()?)
    })?;
    Ok(out.into_pyarray(py))
}

/// The terminal term of an end reason (`success`, `unsafe_force`, …).
#[pyfunction]
#[pyo3(signature = (end, *, config=None))]
fn terminal_reward(end: &str, config: Option<PyRef<'_, PyRewardConfig>>) -> PyResult<f64> {
    let e = match end {
        "running" => EndReason::Running,
        "success" => EndReason::Success,
        "step_limit" => EndReason::StepLimit,
        "unsafe_force" => EndReason::UnsafeForce,
        "unsafe_penetration" => EndReason::UnsafePenetration,
        "diverged" => EndReason::Diverged,
        _ => return Err(BridgeError::Input(format!("unknown end reason `{end}`")).into()),
    };
    let c = cfg(config);
    Ok(guard(|| Ok(vlpr_reward::terminal_reward(e, &c)))?)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(risk, m)?)?;
    m.add_function(wrap_pyfunction!(risk_batch, m)?)?;
    m.add_function(wrap_pyfunction!(weights, m)?)?;
    m.add_function(wrap_pyfunction!(phi, m)?)?;
    m.add_function(wrap_pyfunction!(context_reward, m)?)?;
    m.add_function(wrap_pyfunction!(static_reward, m)?)?;
    m.add_function(wrap_pyfunction!(terminal_reward, m)?)?;
    Ok(())
}
