//! Anatomies: built-in generators and files (vlpr JSON, 3D Slicer folders).

use std::sync::Arc;

use pyo3::prelude::*;
use vlpr_sim::anatomy::{Anatomy, AnatomyKind};

use crate::errors::BridgeError;

/// A vessel tree (immutable).
#[pyclass(module = "vlpr_bridge._native", name = "Anatomy", frozen)]
#[derive(Clone)]
pub struct PyAnatomy {
    pub inner: Arc<Anatomy>,
}

pub fn parse_kind(kind: &str) -> PyResult<AnatomyKind> {
    kind.parse::<AnatomyKind>()
        .map_err(|e| BridgeError::Config(e.to_string()).into())
}

#[pymethods]
impl PyAnatomy {
    /// The reference instance of a built-in kind (`seed=None`) or a randomised one.
    #[staticmethod]
    #[pyo3(signature = (kind, *, seed=None))]
    fn generate(kind: &str, seed: Option<u64>) -> PyResult<Self> {
        let k = parse_kind(kind)?;
        let a = crate::errors::guard(|| Ok(vlpr_sim::anatomy::generate(k, seed)))?;
        Ok(Self { inner: Arc::new(a) })
    }

    /// Parses vlpr-anatomy JSON text.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        let a = crate::errors::guard(|| Ok(Anatomy::from_json_str(text)?))?;
        Ok(Self { inner: Arc::new(a) })
    }

    /// The anatomy as vlpr-anatomy JSON text.
    fn to_json(&self) -> PyResult<String> {
        Ok(crate::errors::guard(|| Ok(self.inner.to_json_string()?))?)
    }

    /// Name.
    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }

    /// Wire preset name (`"0.014"` or `"0.035"`).
    #[getter]
    fn wire(&self) -> String {
        self.inner.wire.clone()
    }

    /// Branch names, in index order.
    #[getter]
    fn branch_names(&self) -> Vec<String> {
        self.inner.branches.iter().map(|b| b.name.clone()).collect()
    }

    /// Target names, in index order.
    #[getter]
    fn target_names(&self) -> Vec<String> {
        self.inner.targets.iter().map(|t| t.name.clone()).collect()
    }

    /// Centreline points of a branch, mm, `[K, 3]` float64.
    fn branch_points_mm(&self, branch: usize) -> PyResult<Vec<[f64; 3]>> {
        let b = self
            .inner
            .branches
            .get(branch)
            .ok_or_else(|| BridgeError::Input(format!("branch index {branch} out of range")))?;
        Ok(b.points_mm.iter().map(|p| [p.x, p.y, p.z]).collect())
    }

    fn __repr__(&self) -> String {
        format!(
            "Anatomy(name={:?}, branches={}, targets={:?})",
            self.inner.name,
            self.inner.branches.len(),
            self.target_names()
        )
    }
}

/// Loads an anatomy: a `.json` file (vlpr-anatomy format) or a 3D Slicer folder (`.mrk.json`
/// curves plus `anatomy.toml`). Raises `InvalidAnatomy` on any problem.
#[pyfunction]
pub fn load_anatomy(py: Python<'_>, path: std::path::PathBuf) -> PyResult<PyAnatomy> {
    let a = crate::errors::detached(py, move || {
        let a = vlpr_sim::anatomy::load_anatomy(&path)?;
        a.validate()?;
        Ok(a)
    })?;
    Ok(PyAnatomy { inner: Arc::new(a) })
}

/// The anatomies that `Scenario::Randomized { kinds }` draws for the episode seeds `seeds` (the
/// same draw as `Env.reset`): (kind names, generator seeds).
#[pyfunction]
pub fn anatomy_draws(
    py: Python<'_>,
    kinds: Vec<String>,
    seeds: Vec<u64>,
) -> PyResult<(Vec<String>, Vec<u64>)> {
    let ks = kinds
        .iter()
        .map(|k| parse_kind(k))
        .collect::<PyResult<Vec<_>>>()?;
    crate::errors::detached(py, move || {
        let mut names = Vec::with_capacity(seeds.len());
        let mut out = Vec::with_capacity(seeds.len());
        for s in seeds {
            let (k, a) = vlpr_sim::randomized_anatomy_of(&ks, s)?;
            names.push(k.as_str().to_owned());
            out.push(a);
        }
        Ok((names, out))
    })
}

/// The episode seeds `vlpr_sim::batch::episode_seed(base, i, k)` of a batch env run: envs
/// `0..num_envs`, episodes `0..episodes` each, env-major, uint64 [num_envs · episodes].
#[pyfunction]
pub fn episode_seeds(base: u64, num_envs: usize, episodes: u64) -> Vec<u64> {
    (0..num_envs)
        .flat_map(|i| (0..episodes).map(move |k| vlpr_sim::batch::episode_seed(base, i, k)))
        .collect()
}
