//! Wire and solver parameters (TOML), with presets for a 0.014" and a 0.035" guidewire.

use crate::SimError;
use serde::{Deserialize, Serialize};

/// Named wire presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum WirePreset {
    /// 0.014" (0.36 mm) coronary/neuro wire.
    #[serde(rename = "0.014")]
    Wire014,
    /// 0.035" (0.89 mm) peripheral/aortic wire.
    #[serde(rename = "0.035")]
    Wire035,
}

impl std::str::FromStr for WirePreset {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "0.014" => Ok(Self::Wire014),
            "0.035" => Ok(Self::Wire035),
            other => Err(SimError::InvalidConfig(format!(
                "unknown wire preset {other:?} (expected \"0.014\" or \"0.035\")"
            ))),
        }
    }
}

/// Mechanical parameters of the wire. Stiffnesses are EI (N·mm²), GJ (N·mm²), EA (N).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WireConfig {
    /// Outer radius, mm.
    pub radius_mm: f64,
    /// Rest length of one rod segment over the distal `fine_length_mm`, mm (the discretisation).
    pub segment_mm: f64,
    /// Distal length discretised at `segment_mm`, mm. Beyond it the segments grow by
    /// `segment_growth` per segment up to `proximal_segment_mm` (Cosserat model only).
    pub fine_length_mm: f64,
    /// Longest segment of the graded proximal shaft, mm; equal to `segment_mm` for a uniform rod.
    pub proximal_segment_mm: f64,
    /// Ratio of consecutive segment lengths in the graded zone (1 to 2).
    pub segment_growth: f64,
    /// An episode grades the rod only when its target path is longer than this, mm: the long
    /// femoral access paths (500–750 mm) need it for speed, and the generators' short paths keep
    /// the uniform rod their results were computed on. 0 grades every episode.
    pub graded_above_path_mm: f64,
    /// Bending stiffness of the shaft, N·mm².
    pub shaft_ei_nmm2: f64,
    /// Bending stiffness of the soft distal tip, N·mm².
    pub tip_ei_nmm2: f64,
    /// Length of the soft tip from the distal end, mm.
    pub tip_soft_length_mm: f64,
    /// Length over which stiffness blends from tip to shaft, mm.
    pub transition_mm: f64,
    /// Total angle of the pre-shaped (angled) tip, degrees.
    pub preshape_angle_deg: f64,
    /// Length of the pre-shaped bend from the distal end, mm.
    pub preshape_length_mm: f64,
    /// Torsional stiffness of the shaft, N·mm².
    pub torsion_gj_nmm2: f64,
    /// Axial stiffness EA, N (the rod is nearly inextensible).
    pub stretch_ea_n: f64,
    /// Coulomb friction coefficient against the wall (coated wire in blood: 0.03–0.1).
    pub friction: f64,
    /// Tangential slip below which friction acts as a stiff spring (regularisation), mm.
    pub friction_stick_mm: f64,
    /// Wall contact penalty stiffness, N/mm.
    pub contact_stiffness_n_per_mm: f64,
    /// The contact force ramps up smoothly from this far inside the wall (C² penalty), mm.
    pub contact_onset_mm: f64,
    /// A wall force above this on any node ends the episode as unsafe, N.
    pub unsafe_force_n: f64,
    /// Viscous regularisation per node (blood drag in the quasi-static limit), N/mm per step.
    pub drag_n_per_mm: f64,
    /// Working length of the wire, mm: nothing can be inserted beyond it.
    pub length_mm: f64,
    /// Lumen radii this preset was validated in, mm (`inspect` warns outside).
    pub validated_radius_mm: [f64; 2],
}

impl WireConfig {
    /// The same wire on a uniform rod (every segment `segment_mm`).
    pub fn uniform(&self) -> Self {
        Self {
            proximal_segment_mm: self.segment_mm,
            ..self.clone()
        }
    }

    /// The rod an episode with a target path of `path_mm` runs on: graded when the path is longer
    /// than `graded_above_path_mm`, else uniform.
    pub fn for_path(&self, path_mm: f64) -> Self {
        if path_mm > self.graded_above_path_mm {
            self.clone()
        } else {
            self.uniform()
        }
    }

    /// The preset's parameters.
    pub fn preset(p: WirePreset) -> Self {
        match p {
            WirePreset::Wire014 => Self {
                radius_mm: 0.178,
                segment_mm: 2.0,
                fine_length_mm: 100.0,
                proximal_segment_mm: 12.0,
                segment_growth: 1.25,
                graded_above_path_mm: 300.0,
                shaft_ei_nmm2: 12.0,
                tip_ei_nmm2: 1.5,
                tip_soft_length_mm: 14.0,
                transition_mm: 10.0,
                preshape_angle_deg: 50.0,
                preshape_length_mm: 6.0,
                torsion_gj_nmm2: 9.0,
                stretch_ea_n: 3000.0,
                friction: 0.05,
                friction_stick_mm: 0.02,
                contact_stiffness_n_per_mm: 20.0,
                contact_onset_mm: 0.01,
                unsafe_force_n: 2.0,
                drag_n_per_mm: 1e-5,
                length_mm: 1900.0,
                validated_radius_mm: [0.7, 2.6],
            },
            WirePreset::Wire035 => Self {
                radius_mm: 0.445,
                segment_mm: 3.0,
                fine_length_mm: 100.0,
                proximal_segment_mm: 20.0,
                segment_growth: 1.25,
                graded_above_path_mm: 300.0,
                shaft_ei_nmm2: 200.0,
                tip_ei_nmm2: 8.0,
                tip_soft_length_mm: 30.0,
                transition_mm: 20.0,
                preshape_angle_deg: 60.0,
                preshape_length_mm: 15.0,
                torsion_gj_nmm2: 300.0,
                stretch_ea_n: 20000.0,
                friction: 0.05,
                friction_stick_mm: 0.05,
                contact_stiffness_n_per_mm: 60.0,
                contact_onset_mm: 0.02,
                unsafe_force_n: 5.0,
                drag_n_per_mm: 1e-4,
                length_mm: 1500.0,
                validated_radius_mm: [1.5, 18.5],
            },
        }
    }

    /// Bending stiffness at material coordinate `sigma_mm` from the tip.
    pub fn ei_at(&self, sigma_mm: f64) -> f64 {
        let t =
            ((sigma_mm - self.tip_soft_length_mm) / self.transition_mm.max(1e-9)).clamp(0.0, 1.0);
        let s = t * t * (3.0 - 2.0 * t);
        self.tip_ei_nmm2 + (self.shaft_ei_nmm2 - self.tip_ei_nmm2) * s
    }

    /// Rest turning angle (rad) of the pre-shape over the material interval [a, b] from the tip.
    pub fn preshape_angle_between(&self, a_mm: f64, b_mm: f64) -> f64 {
        let l = self.preshape_length_mm.max(1e-9);
        let lo = a_mm.clamp(0.0, l);
        let hi = b_mm.clamp(0.0, l);
        self.preshape_angle_deg.to_radians() / l * (hi - lo).max(0.0)
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), SimError> {
        let pos = [
            ("radius_mm", self.radius_mm),
            ("segment_mm", self.segment_mm),
            ("shaft_ei_nmm2", self.shaft_ei_nmm2),
            ("tip_ei_nmm2", self.tip_ei_nmm2),
            ("torsion_gj_nmm2", self.torsion_gj_nmm2),
            ("stretch_ea_n", self.stretch_ea_n),
            (
                "contact_stiffness_n_per_mm",
                self.contact_stiffness_n_per_mm,
            ),
            ("friction_stick_mm", self.friction_stick_mm),
            ("unsafe_force_n", self.unsafe_force_n),
            ("length_mm", self.length_mm),
        ];
        for (name, v) in pos {
            if !v.is_finite() || v <= 0.0 {
                return Err(SimError::InvalidConfig(format!(
                    "wire.{name} must be finite and > 0, got {v}"
                )));
            }
        }
        let nonneg = [
            ("tip_soft_length_mm", self.tip_soft_length_mm),
            ("transition_mm", self.transition_mm),
            ("preshape_angle_deg", self.preshape_angle_deg),
            ("preshape_length_mm", self.preshape_length_mm),
            ("friction", self.friction),
            ("contact_onset_mm", self.contact_onset_mm),
            ("drag_n_per_mm", self.drag_n_per_mm),
        ];
        for (name, v) in nonneg {
            if !v.is_finite() || v < 0.0 {
                return Err(SimError::InvalidConfig(format!(
                    "wire.{name} must be finite and >= 0, got {v}"
                )));
            }
        }
        if !(self.proximal_segment_mm.is_finite()
            && self.proximal_segment_mm >= self.segment_mm
            && self.proximal_segment_mm <= 50.0)
        {
            return Err(SimError::InvalidConfig(format!(
                "wire.proximal_segment_mm must be in [segment_mm = {}, 50] mm, got {}",
                self.segment_mm, self.proximal_segment_mm
            )));
        }
        if !(self.segment_growth.is_finite() && (1.0..=2.0).contains(&self.segment_growth)) {
            return Err(SimError::InvalidConfig(format!(
                "wire.segment_growth must be in [1, 2], got {}",
                self.segment_growth
            )));
        }
        let min_fine = self.preshape_length_mm + 2.0 * self.segment_mm;
        if !(self.fine_length_mm.is_finite() && self.fine_length_mm >= min_fine) {
            return Err(SimError::InvalidConfig(format!(
                "wire.fine_length_mm must be at least the pre-shape plus two segments ({min_fine} mm), got {}",
                self.fine_length_mm
            )));
        }
        if !(self.graded_above_path_mm.is_finite() && self.graded_above_path_mm >= 0.0) {
            return Err(SimError::InvalidConfig(format!(
                "wire.graded_above_path_mm must be finite and >= 0, got {}",
                self.graded_above_path_mm
            )));
        }
        if self.segment_mm > 10.0 {
            return Err(SimError::InvalidConfig(format!(
                "wire.segment_mm = {} is coarser than 10 mm",
                self.segment_mm
            )));
        }
        Ok(())
    }
}

impl Default for WireConfig {
    fn default() -> Self {
        Self::preset(WirePreset::Wire014)
    }
}

/// Solver parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverConfig {
    /// Load increments per actuation (each one a full equilibrium solve).
    pub substeps: u32,
    /// Least Newton iterations per load increment.
    pub newton_iterations: u32,
    /// Most Newton iterations per load increment.
    pub max_newton_iterations: u32,
    /// Converged when the largest node step of an iteration is below this, mm.
    pub tolerance_mm: f64,
    /// Largest displacement of one node in one Newton iteration, mm (a trust region).
    pub max_node_step_mm: f64,
    /// Newton steps whose largest node displacement exceeds this are checked by a backtracking
    /// line search on the potential; smaller ones are taken as they are, mm.
    pub line_search_above_mm: f64,
    /// Rapier baseline only: rigid-body steps per actuation.
    pub rapier_steps: u32,
}

impl Default for SolverConfig {
    fn default() -> Self {
        Self {
            substeps: 3,
            newton_iterations: 2,
            max_newton_iterations: 40,
            tolerance_mm: 0.01,
            max_node_step_mm: 1.5,
            line_search_above_mm: 0.0,
            rapier_steps: 20,
        }
    }
}

impl SolverConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), SimError> {
        if self.substeps == 0 || self.substeps > 1000 {
            return Err(SimError::InvalidConfig(format!(
                "solver.substeps must be in 1..=1000, got {}",
                self.substeps
            )));
        }
        if self.newton_iterations == 0 || self.newton_iterations > 1000 {
            return Err(SimError::InvalidConfig(format!(
                "solver.newton_iterations must be in 1..=1000, got {}",
                self.newton_iterations
            )));
        }
        if self.max_newton_iterations < self.newton_iterations || self.max_newton_iterations > 1000
        {
            return Err(SimError::InvalidConfig(format!(
                "solver.max_newton_iterations must be in newton_iterations..=1000, got {}",
                self.max_newton_iterations
            )));
        }
        if !self.tolerance_mm.is_finite() || self.tolerance_mm <= 0.0 {
            return Err(SimError::InvalidConfig(format!(
                "solver.tolerance_mm must be finite and > 0, got {}",
                self.tolerance_mm
            )));
        }
        if !self.line_search_above_mm.is_finite() || self.line_search_above_mm < 0.0 {
            return Err(SimError::InvalidConfig(format!(
                "solver.line_search_above_mm must be finite and >= 0, got {}",
                self.line_search_above_mm
            )));
        }
        if !self.max_node_step_mm.is_finite() || self.max_node_step_mm <= 0.0 {
            return Err(SimError::InvalidConfig(format!(
                "solver.max_node_step_mm must be finite and > 0, got {}",
                self.max_node_step_mm
            )));
        }
        if self.rapier_steps == 0 || self.rapier_steps > 10000 {
            return Err(SimError::InvalidConfig(format!(
                "solver.rapier_steps must be in 1..=10000, got {}",
                self.rapier_steps
            )));
        }
        Ok(())
    }
}
