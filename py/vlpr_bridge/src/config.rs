//! Configuration objects: `SimConfig`, `RewardConfig`, `RenderConfig` (TOML/JSON in, typed errors out).

use pyo3::prelude::*;

use crate::errors::BridgeError;

/// Simulator configuration (`crates/sim/sim.toml`); `SimConfig()` is the shipped default.
#[pyclass(module = "vlpr_bridge._native", name = "SimConfig", frozen)]
#[derive(Clone, Default)]
pub struct PySimConfig {
    pub inner: vlpr_sim::SimConfig,
}

#[pymethods]
impl PySimConfig {
    #[new]
    fn new() -> Self {
        Self::default()
    }

    /// Parses TOML text; unknown keys and bad values raise `InvalidConfig`.
    #[staticmethod]
    fn from_toml(text: &str) -> PyResult<Self> {
        Ok(Self {
            inner: vlpr_sim::SimConfig::from_toml_str(text).map_err(BridgeError::from)?,
        })
    }

    /// Loads a TOML file.
    #[staticmethod]
    fn from_file(path: std::path::PathBuf) -> PyResult<Self> {
        Ok(Self {
            inner: vlpr_sim::SimConfig::from_file(path).map_err(BridgeError::from)?,
        })
    }

    /// The configuration as JSON text.
    fn to_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.inner).map_err(|e| BridgeError::Config(e.to_string()).into())
    }

    /// Step limit of an episode.
    #[getter]
    fn max_steps(&self) -> u32 {
        self.inner.episode.max_steps
    }

    /// Translation at |a0| = 1, mm per step.
    #[getter]
    fn max_translate_mm(&self) -> f64 {
        self.inner.episode.max_translate_mm
    }

    /// Rotation at |a1| = 1, degrees per step.
    #[getter]
    fn max_rotate_deg(&self) -> f64 {
        self.inner.episode.max_rotate_deg
    }

    /// Policy observation mode: `"route"` or `"local"`.
    #[getter]
    fn observation(&self) -> &'static str {
        self.inner.observation.as_str()
    }

    /// A copy with the observation mode `mode` (`"route"` or `"local"`).
    fn with_observation(&self, mode: &str) -> PyResult<Self> {
        let m: vlpr_sim::features::ObsMode = mode
            .parse()
            .map_err(|e: vlpr_sim::features::UnknownObsMode| BridgeError::Config(e.to_string()))?;
        let mut inner = self.inner.clone();
        inner.observation = m;
        Ok(Self { inner })
    }

    fn __repr__(&self) -> String {
        format!(
            "SimConfig(max_steps={}, max_translate_mm={}, max_rotate_deg={}, observation={:?})",
            self.max_steps(),
            self.max_translate_mm(),
            self.max_rotate_deg(),
            self.observation()
        )
    }
}

/// Reward configuration (`crates/reward/reward.toml`); `RewardConfig()` is the shipped default.
#[pyclass(module = "vlpr_bridge._native", name = "RewardConfig", frozen)]
#[derive(Clone, Default)]
pub struct PyRewardConfig {
    pub inner: vlpr_reward::RewardConfig,
}

#[pymethods]
impl PyRewardConfig {
    #[new]
    fn new() -> Self {
        Self::default()
    }

    /// Parses TOML text (sections may be omitted); errors raise `InvalidConfig`.
    #[staticmethod]
    fn from_toml(text: &str) -> PyResult<Self> {
        Ok(Self {
            inner: vlpr_reward::RewardConfig::from_toml_str(text).map_err(BridgeError::from)?,
        })
    }

    /// Loads a TOML file.
    #[staticmethod]
    fn from_file(path: std::path::PathBuf) -> PyResult<Self> {
        Ok(Self {
            inner: vlpr_reward::RewardConfig::from_file(path).map_err(BridgeError::from)?,
        })
    }

    /// Terminal bonus on success.
    #[getter]
    fn success_bonus(&self) -> f64 {
        self.inner.terminal.success_bonus
    }

    /// Terminal penalty on an unsafe end (subtracted).
    #[getter]
    fn failure_penalty(&self) -> f64 {
        self.inner.terminal.failure_penalty
    }

    fn __repr__(&self) -> String {
        format!("RewardConfig(risk={:?})", self.inner.risk)
    }
}

/// Renderer configuration; `RenderConfig()` is the default, `RenderConfig.from_json` overrides fields.
#[pyclass(module = "vlpr_bridge._native", name = "RenderConfig", frozen)]
#[derive(Clone, Default)]
pub struct PyRenderConfig {
    pub inner: vlpr_sim::render::RenderConfig,
}

#[pymethods]
impl PyRenderConfig {
    #[new]
    fn new() -> Self {
        Self::default()
    }

    /// Parses a JSON object of fields (others keep their defaults); errors raise `InvalidConfig`.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        let inner: vlpr_sim::render::RenderConfig = serde_json::from_str(text)
            .map_err(|e| BridgeError::Config(format!("render config: {e}")))?;
        inner.validate().map_err(BridgeError::from)?;
        Ok(Self { inner })
    }

    /// Loads a TOML file (any subset of the fields, unknown keys rejected); errors raise
    /// `InvalidConfig` naming the file and the key.
    #[staticmethod]
    fn from_file(path: &str) -> PyResult<Self> {
        let inner = vlpr_sim::render::RenderConfig::from_file(path)
            .map_err(|e| BridgeError::Config(e.to_string()))?;
        Ok(Self { inner })
    }

    /// Side of the full frame, px.
    #[getter]
    fn image_size_px(&self) -> usize {
        self.inner.image_size_px
    }

    /// Side of the tip crop, px.
    #[getter]
    fn crop_size_px(&self) -> usize {
        self.inner.crop_size_px
    }
}
