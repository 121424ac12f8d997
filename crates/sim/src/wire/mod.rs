//! Guidewire models behind one trait: the default quasi-static Cosserat rod ([`CosseratWire`]) and a
//! rapier rigid-capsule chain ([`RapierWire`]) kept as a measured baseline.

mod band;
mod config;
mod cosserat;
mod rapier_chain;

pub use config::{SolverConfig, WireConfig, WirePreset};
pub use cosserat::CosseratWire;
pub use rapier_chain::RapierWire;

use crate::SimError;
use crate::lumen::Lumen;
use nalgebra::Vector3;

/// When set, the Cosserat solver prints every Newton iteration to stderr (a debugging aid).
pub static DIAGNOSTICS: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Newton iterations done by every Cosserat wire in this process (a cost counter for benchmarks).
pub static ITERATIONS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Which wire model an environment uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// Quasi-static Cosserat (Kirchhoff-limit) rod with a banded direct solve: the default.
    #[default]
    Cosserat,
    /// Rapier chain of capsules with impulse joints: the baseline.
    Rapier,
}

impl std::str::FromStr for ModelKind {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "cosserat" => Ok(Self::Cosserat),
            "rapier" => Ok(Self::Rapier),
            other => Err(SimError::InvalidConfig(format!(
                "unknown wire model {other:?} (expected \"cosserat\" or \"rapier\")"
            ))),
        }
    }
}

/// A simulated guidewire: only the inserted length exists; the proximal end is clamped in the
/// introducer sheath at the insertion point and driven by translation and rotation.
pub trait WireModel: Send + Sync {
    /// Places a straight wire of `inserted_mm` along the insertion axis, proximal rotation `rotation_rad`.
    fn reset(
        &mut self,
        lumen: &Lumen,
        insertion_mm: Vector3<f64>,
        insertion_dir: Vector3<f64>,
        inserted_mm: f64,
        rotation_rad: f64,
    ) -> Result<(), SimError>;
    /// Advances by `d_insert_mm` and rotates by `d_rotate_rad` at the proximal end, then settles.
    fn actuate(
        &mut self,
        lumen: &Lumen,
        d_insert_mm: f64,
        d_rotate_rad: f64,
    ) -> Result<(), SimError>;
    /// Node positions, tip first (index 0), the clamped insertion point last.
    fn nodes_mm(&self) -> &[Vector3<f64>];
    /// Wall contact force on each node (same order as [`Self::nodes_mm`]), N.
    fn contact_forces_n(&self) -> &[f64];
    /// The largest wall force per `segment_mm` of wire, N: the safety limit's measure. On a uniform
    /// rod it is the largest nodal force; a graded rod's long proximal nodes carry the force of
    /// more wire, and count per distal segment's length.
    fn max_contact_force_n(&self) -> f64 {
        self.contact_forces_n().iter().copied().fold(0.0, f64::max)
    }
    /// Tube segment hosting each node (same order).
    fn hosts(&self) -> &[u32];
    /// The tip node (`None` only for a wire that has no nodes, i.e. was never reset).
    fn tip_mm(&self) -> Option<Vector3<f64>> {
        self.nodes_mm().first().copied()
    }
    /// The tube segment hosting the tip (0 for a wire without nodes).
    fn tip_host(&self) -> u32 {
        self.hosts().first().copied().unwrap_or(0)
    }
    /// Unit direction toward which the pre-shaped tip bends, perpendicular to the tip direction.
    fn bend_dir(&self) -> Vector3<f64>;
    /// Inserted length, mm.
    fn inserted_mm(&self) -> f64;
    /// Accumulated proximal rotation, rad.
    fn rotation_rad(&self) -> f64;
    /// Wire radius, mm.
    fn radius_mm(&self) -> f64;
    /// Physics steps (load increments or rigid-body steps) per actuation.
    fn physics_steps_per_actuation(&self) -> u32;
    /// Deep copy (snapshots, batch envs).
    fn box_clone(&self) -> Box<dyn WireModel>;
    /// Applies an external force at the tip for validation (cantilever); zero by default.
    fn set_tip_load_n(&mut self, _force_n: Vector3<f64>) {}
    /// Re-solves equilibrium without actuating (for settling in tests and after a load change).
    fn settle(&mut self, lumen: &Lumen) -> Result<(), SimError> {
        self.actuate(lumen, 0.0, 0.0)
    }
}

impl Clone for Box<dyn WireModel> {
    fn clone(&self) -> Self {
        self.box_clone()
    }
}

/// Builds a wire model.
pub fn build(
    kind: ModelKind,
    wire: &WireConfig,
    solver: &SolverConfig,
) -> Result<Box<dyn WireModel>, SimError> {
    wire.validate()?;
    solver.validate()?;
    Ok(match kind {
        ModelKind::Cosserat => Box::new(CosseratWire::new(wire.clone(), solver.clone())),
        ModelKind::Rapier => Box::new(RapierWire::new(wire.clone(), solver.clone())),
    })
}
