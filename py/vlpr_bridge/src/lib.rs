//! `vlpr_bridge._native`: PyO3 bindings of `vlpr-sim` and `vlpr-reward`.
//!
//! The layer converts and maps errors; simulation, features, reward, labels and rendering are the
//! crates' own functions. Every step, reset, rollout and render runs with the GIL released, and no
//! panic crosses into Python (see [`errors`]).
#![allow(missing_docs)]
// No panicking index on library paths (issue 10): tests may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

mod anatomy;
mod config;
mod env;
mod errors;
mod perception;
mod reward;

/// `{layout name: {"version", "names", "blocks": {block: names}, "entries": [{name, block, raw,
/// scale, clamp_max, absent}]}}` of every layout of `vlpr_sim::layout`.
fn layouts(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    use vlpr_sim::layout::{LAYOUTS, Scale};
    let out = PyDict::new(py);
    for l in LAYOUTS {
        let d = PyDict::new(py);
        d.set_item("version", l.version())?;
        d.set_item("names", l.names())?;
        let blocks = PyDict::new(py);
        let entries = PyList::empty(py);
        for b in l.blocks {
            blocks.set_item(b.name, b.entries.iter().map(|e| e.name).collect::<Vec<_>>())?;
            for e in b.entries {
                let ed = PyDict::new(py);
                ed.set_item("name", e.name)?;
                ed.set_item("block", b.name)?;
                ed.set_item("raw", e.raw)?;
                let scale = match e.scale {
                    Scale::Identity => ("identity", 1.0),
                    Scale::Div(v) => ("div", v),
                    Scale::Mul(v) => ("mul", v),
                };
                ed.set_item("scale", scale)?;
                ed.set_item("clamp_max", e.clamp_max)?;
                ed.set_item("absent", e.absent)?;
                entries.append(ed)?;
            }
        }
        d.set_item("blocks", blocks)?;
        d.set_item("entries", entries)?;
        out.set_item(l.name, d)?;
    }
    Ok(out)
}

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
    m.add_function(wrap_pyfunction!(anatomy::anatomy_draws, m)?)?;
    m.add_function(wrap_pyfunction!(anatomy::episode_seeds, m)?)?;
    m.add_function(wrap_pyfunction!(env::bench_raw, m)?)?;
    reward::register(m)?;
    perception::register(m)?;
    m.add("OBS_DIM", vlpr_sim::features::OBS_DIM)?;
    m.add("POSE_DIM", vlpr_sim::features::POSE_DIM)?;
    m.add("ENV_DIM", vlpr_sim::features::ENV_DIM)?;
    m.add("GOAL_DIM", vlpr_sim::features::GOAL_DIM)?;
    m.add("GEO_DIM", vlpr_sim::features::GEO_DIM)?;
    m.add("MAP_DIM", vlpr_sim::features::MAP_DIM)?;
    m.add("LAYOUT_VERSION", vlpr_sim::layout::ROUTE.version())?;
    m.add("OBS_NAMES", vlpr_sim::layout::ROUTE.names())?;
    m.add(
        "CLASSIFIER_LAYOUT_VERSION",
        vlpr_sim::layout::CLASSIFIER.version(),
    )?;
    m.add("CLASSIFIER_NAMES", vlpr_sim::layout::CLASSIFIER.names())?;
    m.add("LAYOUTS", layouts(m.py())?)?;
    m.add("LOCAL_ENV_DIM", vlpr_sim::features::LOCAL_ENV_DIM)?;
    m.add("LOCAL_OBS_DIM", vlpr_sim::features::LOCAL_OBS_DIM)?;
    m.add("LOCAL_LAYOUT_VERSION", vlpr_sim::layout::LOCAL.version())?;
    m.add("LOCAL_OBS_NAMES", vlpr_sim::layout::LOCAL.names())?;
    m.add(
        "OBS_MODES",
        vlpr_sim::features::ObsMode::ALL
            .iter()
            .map(|k| k.as_str())
            .collect::<Vec<_>>(),
    )?;
    m.add("DEFAULT_REWARD_TOML", vlpr_reward::DEFAULT_TOML)?;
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
