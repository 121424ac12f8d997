//! The exception hierarchy and the one place where Rust errors become Python exceptions.
//!
//! `VlprError` is the base; callers branch on `InvalidConfig` (a config file or value),
//! `InvalidAnatomy` (an anatomy that fails validation or cannot be loaded), `InvalidInput` (a bad
//! argument: a non-finite action, probabilities that are not a distribution, a wrong shape) and
//! `SimulationError` (the solver diverged, an internal error). A Rust panic inside a call is caught
//! and raised as `SimulationError`, never as `PanicException`.

use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use vlpr_reward::RewardError;
use vlpr_sim::SimError;
use vlpr_sim::anatomy::AnatomyError;
use vlpr_sim::render::RenderError;

pyo3::create_exception!(
    vlpr_bridge,
    VlprError,
    PyException,
    "Base class of every error raised by vlpr_bridge."
);
pyo3::create_exception!(
    vlpr_bridge,
    InvalidConfig,
    VlprError,
    "A configuration file or value is invalid."
);
pyo3::create_exception!(
    vlpr_bridge,
    InvalidAnatomy,
    VlprError,
    "An anatomy failed validation or could not be loaded."
);
pyo3::create_exception!(
    vlpr_bridge,
    InvalidInput,
    VlprError,
    "An argument is invalid (shape, range, non-finite value)."
);
pyo3::create_exception!(
    vlpr_bridge,
    SimulationError,
    VlprError,
    "The simulation failed (diverged, internal error)."
);

/// Every error the bridge can meet, converted to a Python exception in [`From`] below.
#[derive(Debug)]
pub enum BridgeError {
    /// From vlpr-sim.
    Sim(SimError),
    /// From anatomy loading or validation.
    Anatomy(AnatomyError),
    /// From the renderer.
    Render(RenderError),
    /// From vlpr-reward.
    Reward(RewardError),
    /// A bad argument detected in the bridge.
    Input(String),
    /// A bad configuration detected in the bridge.
    Config(String),
    /// A caught panic.
    Panic(String),
}

impl From<SimError> for BridgeError {
    fn from(e: SimError) -> Self {
        Self::Sim(e)
    }
}
impl From<AnatomyError> for BridgeError {
    fn from(e: AnatomyError) -> Self {
        Self::Anatomy(e)
    }
}
impl From<RenderError> for BridgeError {
    fn from(e: RenderError) -> Self {
        Self::Render(e)
    }
}
impl From<RewardError> for BridgeError {
    fn from(e: RewardError) -> Self {
        Self::Reward(e)
    }
}

impl From<BridgeError> for PyErr {
    fn from(e: BridgeError) -> Self {
        match e {
            BridgeError::Sim(e) => match &e {
                SimError::InvalidConfig(_) | SimError::ConfigParse { .. } | SimError::Io { .. } => {
                    InvalidConfig::new_err(e.to_string())
                }
                SimError::Anatomy(_) => InvalidAnatomy::new_err(e.to_string()),
                SimError::InvalidAction(_) => InvalidInput::new_err(e.to_string()),
                SimError::Diverged(_) | SimError::Render(_) => {
                    SimulationError::new_err(e.to_string())
                }
            },
            BridgeError::Anatomy(e) => InvalidAnatomy::new_err(e.to_string()),
            BridgeError::Render(e) => match &e {
                RenderError::InvalidConfig { .. } => InvalidConfig::new_err(e.to_string()),
                RenderError::InvalidAnatomy(_) => InvalidAnatomy::new_err(e.to_string()),
                _ => SimulationError::new_err(e.to_string()),
            },
            BridgeError::Reward(e) => match &e {
                RewardError::UnknownKey { .. }
                | RewardError::Parse { .. }
                | RewardError::Io { .. }
                | RewardError::NegativeLambda { .. }
                | RewardError::Negative { .. } => InvalidConfig::new_err(e.to_string()),
                RewardError::NonFinite { .. }
                | RewardError::OutOfRange { .. }
                | RewardError::NotADistribution { .. }
                | RewardError::LengthMismatch { .. }
                | RewardError::UnknownPhase(_) => InvalidInput::new_err(e.to_string()),
            },
            BridgeError::Input(m) => InvalidInput::new_err(m),
            BridgeError::Config(m) => InvalidConfig::new_err(m),
            BridgeError::Panic(m) => {
                SimulationError::new_err(format!("internal error (caught panic): {m}"))
            }
        }
    }
}

/// Result of bridge operations.
pub type BResult<T> = Result<T, BridgeError>;

/// Runs `f`, turning a panic into [`BridgeError::Panic`].
pub fn guard<T>(f: impl FnOnce() -> BResult<T>) -> BResult<T> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(p) => {
            let msg = p
                .downcast_ref::<&str>()
                .map(|s| (*s).to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(BridgeError::Panic(msg))
        }
    }
}

/// Runs `f` with the GIL released and panics caught.
pub fn detached<T: Send>(py: Python<'_>, f: impl FnOnce() -> BResult<T> + Send) -> PyResult<T> {
    py.detach(|| guard(f)).map_err(PyErr::from)
}

/// Registers the exception classes on the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("VlprError", py.get_type::<VlprError>())?;
    m.add("InvalidConfig", py.get_type::<InvalidConfig>())?;
    m.add("InvalidAnatomy", py.get_type::<InvalidAnatomy>())?;
    m.add("InvalidInput", py.get_type::<InvalidInput>())?;
    m.add("SimulationError", py.get_type::<SimulationError>())?;
    Ok(())
}
