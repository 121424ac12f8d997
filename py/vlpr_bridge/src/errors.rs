//! The exception hierarchy and the one place where Rust errors become Python exceptions.
//!
//! `VlprError` is the base; callers branch on `InvalidConfig` (a config file or value),
//! `InvalidAnatomy` (an anatomy that fails validation or cannot be loaded), `InvalidInput` (a bad
//! argument: a non-finite action, probabilities that are not a distribution, a wrong shape),
//! `StateError` (stepped before reset, or after the episode ended) and `SimulationError` (the
//! solver diverged, an internal error). Every exception carries the attributes `field` (the config
//! field or argument), `row` (the batch row) and `env_index` (the env of a batch), each None where
//! it does not apply. A Rust panic inside a call is caught and raised as `SimulationError`, never
//! as `PanicException`: every `#[pymethods]` entry point runs its Rust work in [`guard`] or
//! [`detached`].

use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use vlpr_reward::{EpisodeError, RewardError};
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
    StateError,
    VlprError,
    "An operation is not valid in the env's state (stepped before reset or after its episode ended)."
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
    /// From the episode runner of vlpr-reward (with the env index for a batch).
    Episode(EpisodeError),
    /// A bad argument detected in the bridge.
    Input(String),
    /// An array of the wrong shape: its name, the expected and the given shape.
    Shape {
        /// Argument name.
        array: &'static str,
        /// Expected shape, as text (`[8, 2]`).
        expected: String,
        /// Given shape.
        got: Vec<usize>,
    },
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
impl From<EpisodeError> for BridgeError {
    fn from(e: EpisodeError) -> Self {
        Self::Episode(e)
    }
}

/// Exception class, message and the structured attributes (`field`, `row`, `env_index`).
struct Mapped {
    class: fn(String) -> PyErr,
    message: String,
    field: Option<String>,
    row: Option<usize>,
    env_index: Option<usize>,
}

fn mapped(class: fn(String) -> PyErr, message: String) -> Mapped {
    Mapped {
        class,
        message,
        field: None,
        row: None,
        env_index: None,
    }
}

fn invalid_config(m: String) -> PyErr {
    InvalidConfig::new_err(m)
}
fn invalid_anatomy(m: String) -> PyErr {
    InvalidAnatomy::new_err(m)
}
fn invalid_input(m: String) -> PyErr {
    InvalidInput::new_err(m)
}
fn simulation_error(m: String) -> PyErr {
    SimulationError::new_err(m)
}
fn state_error(m: String) -> PyErr {
    StateError::new_err(m)
}

fn map_sim(e: &SimError) -> Mapped {
    let class = match e {
        SimError::InvalidConfig(m) if m.contains("before reset") => state_error,
        SimError::InvalidConfig(_) | SimError::ConfigParse { .. } | SimError::Io { .. } => {
            invalid_config
        }
        SimError::Anatomy(_) => invalid_anatomy,
        SimError::InvalidAction(m) if m.contains("after the episode ended") => state_error,
        SimError::InvalidAction(_) => invalid_input,
        SimError::Diverged(_) | SimError::Render(_) => simulation_error,
    };
    mapped(class, e.to_string())
}

fn map_render(e: &RenderError) -> Mapped {
    match e {
        RenderError::InvalidConfig { field, .. } => Mapped {
            field: Some((*field).to_owned()),
            ..mapped(invalid_config, e.to_string())
        },
        RenderError::InvalidAnatomy(_) => mapped(invalid_anatomy, e.to_string()),
        _ => mapped(simulation_error, e.to_string()),
    }
}

fn map_reward(e: &RewardError) -> Mapped {
    let m = e.to_string();
    match e {
        RewardError::UnknownKey { key, .. } => Mapped {
            field: Some(key.clone()),
            ..mapped(invalid_config, m)
        },
        RewardError::Parse { .. } | RewardError::Io { .. } => mapped(invalid_config, m),
        RewardError::NegativeLambda { field, .. } | RewardError::Negative { field, .. } => Mapped {
            field: Some(field.clone()),
            ..mapped(invalid_config, m)
        },
        RewardError::NonFinite { field, .. } | RewardError::OutOfRange { field, .. } => Mapped {
            field: Some(field.clone()),
            ..mapped(invalid_input, m)
        },
        RewardError::NotADistribution { row, .. } => Mapped {
            row: Some(*row),
            ..mapped(invalid_input, m)
        },
        RewardError::LengthMismatch { name, .. } => Mapped {
            field: Some((*name).to_owned()),
            ..mapped(invalid_input, m)
        },
        RewardError::UnknownPhase(_) => mapped(invalid_input, m),
    }
}

fn map_episode(e: &EpisodeError) -> Mapped {
    match e {
        EpisodeError::Sim(s) => map_sim(s),
        EpisodeError::Reward(r) => map_reward(r),
        EpisodeError::Render(r) => map_render(r),
        EpisodeError::MissingProbabilities => Mapped {
            field: Some("probs".into()),
            ..mapped(invalid_input, e.to_string())
        },
        EpisodeError::UnknownContext(_) => Mapped {
            field: Some("context".into()),
            ..mapped(invalid_config, e.to_string())
        },
        EpisodeError::NeedsReset => mapped(state_error, e.to_string()),
        EpisodeError::Shape { what, .. } => Mapped {
            field: Some((*what).to_owned()),
            ..mapped(invalid_input, e.to_string())
        },
        EpisodeError::InEnv { env_index, source } => {
            let inner = map_episode(source);
            Mapped {
                env_index: Some(*env_index),
                message: format!("env {env_index}: {}", inner.message),
                ..inner
            }
        }
    }
}

fn map(e: BridgeError) -> Mapped {
    match e {
        BridgeError::Sim(e) => map_sim(&e),
        BridgeError::Anatomy(e) => mapped(invalid_anatomy, e.to_string()),
        BridgeError::Render(e) => map_render(&e),
        BridgeError::Reward(e) => map_reward(&e),
        BridgeError::Episode(e) => map_episode(&e),
        BridgeError::Input(m) => mapped(invalid_input, m),
        BridgeError::Shape {
            array,
            expected,
            got,
        } => Mapped {
            field: Some(array.to_owned()),
            ..mapped(
                invalid_input,
                format!("{array} must have shape {expected}, got {got:?}"),
            )
        },
        BridgeError::Config(m) => mapped(invalid_config, m),
        BridgeError::Panic(m) => mapped(
            simulation_error,
            format!("internal error (caught panic): {m}"),
        ),
    }
}

impl From<BridgeError> for PyErr {
    fn from(e: BridgeError) -> Self {
        let m = map(e);
        let err = (m.class)(m.message);
        Python::attach(|py| {
            let v = err.value(py);
            // Attribute assignment on a fresh exception instance cannot fail but for memory.
            let _ = v.setattr("field", m.field);
            let _ = v.setattr("row", m.row);
            let _ = v.setattr("env_index", m.env_index);
        });
        err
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
    m.add("StateError", py.get_type::<StateError>())?;
    Ok(())
}
