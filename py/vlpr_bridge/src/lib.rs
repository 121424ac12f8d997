//! `vlpr_bridge._native`: PyO3 bindings of `vlpr-sim` and `vlpr-reward`.
//!
//! The layer converts and maps errors; simulation, features, reward, labels and rendering are the
//! crates' own functions. Every step, reset, rollout and render runs with the GIL released, and no
//! panic crosses into Python (see [`errors`]).
#![allow(missing_docs)]

use pyo3::prelude::*;

mod anatomy;
mod config;
mod core;
mod env;
mod errors;
mod reward;

/// The native module.
#[pymodule]
#[pyo3(name = "_native")]
fn native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::register(m)?;
    m.add_class::<config::PySimConfig>()?;
    m.add_class::<config::PyRewardConfig>()?;
    m.add_class::<config::PyRenderConfig>()?;
    m.add_class::<anatomy::PyAnatomy>()?;
    m.add_class::<env::PyEnv>()?;
    m.add_class::<env::PyBatchEnv>()?;
    m.add_class::<env::PyRenderer>()?;
    m.add_function(wrap_pyfunction!(anatomy::load_anatomy, m)?)?;
    m.add_function(wrap_pyfunction!(env::bench_raw, m)?)?;
    reward::register(m)?;
    m.add("OBS_DIM", vlpr_sim::features::OBS_DIM)?;
    m.add("POSE_DIM", vlpr_sim::features::POSE_DIM)?;
    m.add("ENV_DIM", vlpr_sim::features::ENV_DIM)?;
    m.add("GOAL_DIM", vlpr_sim::features::GOAL_DIM)?;
    m.add("GEO_DIM", vlpr_sim::features::GEO_DIM)?;
    m.add("LAYOUT_VERSION", vlpr_sim::features::LAYOUT_VERSION)?;
    m.add("OBS_NAMES", vlpr_sim::features::OBS_NAMES.to_vec())?;
    m.add("LOCAL_ENV_DIM", vlpr_sim::features::LOCAL_ENV_DIM)?;
    m.add("LOCAL_OBS_DIM", vlpr_sim::features::LOCAL_OBS_DIM)?;
    m.add(
        "LOCAL_LAYOUT_VERSION",
        vlpr_sim::features::LOCAL_LAYOUT_VERSION,
    )?;
    m.add(
        "LOCAL_OBS_NAMES",
        vlpr_sim::features::LOCAL_OBS_NAMES.to_vec(),
    )?;
    m.add(
        "OBS_MODES",
        vlpr_sim::features::ObsMode::ALL
            .iter()
            .map(|k| k.as_str())
            .collect::<Vec<_>>(),
    )?;
    m.add(
        "PHASES",
        vlpr_reward::Phase::ALL
            .iter()
            .map(|p| p.name())
            .collect::<Vec<_>>(),
    )?;
    m.add("END_REASONS", env::END_REASONS.to_vec())?;
    m.add(
        "ANATOMY_KINDS",
        vlpr_sim::anatomy::AnatomyKind::ALL
            .iter()
            .map(|k| k.as_str())
            .collect::<Vec<_>>(),
    )?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
