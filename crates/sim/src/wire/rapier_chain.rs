//! Rapier rigid-chain baseline (being written).
use super::config::{SolverConfig, WireConfig};
use super::WireModel;
use crate::lumen::Lumen;
use crate::SimError;
use nalgebra::Vector3;

/// Rapier chain of capsules (baseline).
#[derive(Clone)]
pub struct RapierWire {
    cfg: WireConfig,
    _solver: SolverConfig,
    nodes: Vec<Vector3<f64>>,
    forces: Vec<f64>,
    hosts: Vec<u32>,
}

impl RapierWire {
    /// New chain.
    pub fn new(cfg: WireConfig, solver: SolverConfig) -> Self {
        Self { cfg, _solver: solver, nodes: Vec::new(), forces: Vec::new(), hosts: Vec::new() }
    }
}

impl WireModel for RapierWire {
    fn reset(&mut self, _l: &Lumen, _p: Vector3<f64>, _d: Vector3<f64>, _i: f64, _r: f64) -> Result<(), SimError> {
        Err(SimError::InvalidConfig("rapier backend not available in this build".into()))
    }
    fn actuate(&mut self, _l: &Lumen, _a: f64, _b: f64) -> Result<(), SimError> {
        Err(SimError::InvalidConfig("rapier backend not available in this build".into()))
    }
    fn nodes_mm(&self) -> &[Vector3<f64>] { &self.nodes }
    fn contact_forces_n(&self) -> &[f64] { &self.forces }
    fn hosts(&self) -> &[u32] { &self.hosts }
    fn bend_dir(&self) -> Vector3<f64> { Vector3::y() }
    fn inserted_mm(&self) -> f64 { 0.0 }
    fn rotation_rad(&self) -> f64 { 0.0 }
    fn radius_mm(&self) -> f64 { self.cfg.radius_mm }
    fn physics_steps_per_actuation(&self) -> u32 { 1 }
    fn box_clone(&self) -> Box<dyn WireModel> { Box::new(self.clone()) }
}
