//! Simulator configuration: model choice, wire presets, solver and episode parameters, from TOML.

use crate::SimError;
use crate::anatomy::Anatomy;
use crate::features::ObsMode;
use crate::wire::{ModelKind, SolverConfig, WireConfig, WirePreset};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The shipped default configuration (identical to `SimConfig::default()`, tested).
pub const DEFAULT_TOML: &str = include_str!("../sim.toml");

/// Episode parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EpisodeConfig {
    /// Translation at |a0| = 1, mm per step.
    pub max_translate_mm: f64,
    /// Rotation at |a1| = 1, degrees per step.
    pub max_rotate_deg: f64,
    /// Step limit (truncation).
    pub max_steps: u32,
    /// Success: tip within this distance of the target (or within the lumen radius at the target
    /// where that is larger), inside the target branch, mm.
    pub success_radius_mm: f64,
    /// Inserted length at reset, mm.
    pub initial_inserted_mm: f64,
    /// Uniform jitter of the initial inserted length, ± mm.
    pub initial_inserted_jitter_mm: f64,
    /// Draw the initial proximal rotation uniformly in [-π, π).
    pub random_initial_rotation: bool,
    /// The wire cannot be withdrawn below this inserted length, mm.
    pub min_inserted_mm: f64,
    /// The wire cannot be inserted beyond this length, mm.
    pub max_inserted_mm: f64,
    /// A tip this far past the take-off of the next path branch, still in the parent, is on a wrong way, mm.
    pub overshoot_margin_mm: f64,
    /// A wire node whose surface lies beyond the lumen wall by more than this many wire radii ends
    /// the episode as `UnsafePenetration` (the solver keeps every node within 0.1 radii over 10,000
    /// random actions, `crates/sim/tests/episodes.rs`, so this reports a fault, it shapes nothing).
    /// A negative value is a safety margin inside the wall (the episode ends before the surface
    /// reaches it).
    pub unsafe_penetration_radii: f64,
    /// Scale the insertion and step limits with the episode's target path (see
    /// [`EpisodeConfig::limits_for`]); false keeps `max_inserted_mm` and `max_steps` as they are.
    pub scale_limits: bool,
    /// With `scale_limits`: the step budget is at least this many times the steps needed to push
    /// the path length at full speed (`path / max_translate_mm`).
    pub step_budget_factor: f64,
}

/// The insertion and step limits of one episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeLimits {
    /// The wire cannot be inserted beyond this, mm.
    pub max_inserted_mm: f64,
    /// Step limit.
    pub max_steps: u32,
}

impl EpisodeConfig {
    /// The limits for a target path of `path_mm` with a wire `wire_length_mm` long. With
    /// `scale_limits`: the insertion limit is `max(max_inserted_mm, 1.5 × path + 50 mm)`, never more
    /// than the wire's length; the step limit is `max(max_steps, ⌈step_budget_factor × path /
    /// max_translate_mm⌉)`. So the configured values are floors tuned on short generated paths, and a
    /// 600 mm femoral-to-arch path gets room to reach its target.
    pub fn limits_for(&self, path_mm: f64, wire_length_mm: f64) -> EpisodeLimits {
        if !self.scale_limits || !path_mm.is_finite() {
            return EpisodeLimits {
                max_inserted_mm: self.max_inserted_mm,
                max_steps: self.max_steps,
            };
        }
        let ins = self
            .max_inserted_mm
            .max(1.5 * path_mm + 50.0)
            .min(wire_length_mm.max(self.max_inserted_mm.min(wire_length_mm)));
        let steps = (self.step_budget_factor * path_mm / self.max_translate_mm).ceil();
        EpisodeLimits {
            max_inserted_mm: ins.max(self.min_inserted_mm + 1.0),
            max_steps: self.max_steps.max(steps.min(1e6) as u32),
        }
    }
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        Self {
            max_translate_mm: 3.0,
            max_rotate_deg: 30.0,
            max_steps: 300,
            success_radius_mm: 3.0,
            initial_inserted_mm: 8.0,
            initial_inserted_jitter_mm: 2.0,
            random_initial_rotation: true,
            min_inserted_mm: 4.0,
            max_inserted_mm: 500.0,
            overshoot_margin_mm: 4.0,
            unsafe_penetration_radii: 1.0,
            scale_limits: true,
            step_budget_factor: 3.0,
        }
    }
}

/// The simulator's whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Wire model: `"cosserat"` (default) or `"rapier"`.
    pub model: ModelKind,
    /// Force a wire preset; by default each anatomy's own (`wire` field) is used.
    pub wire_preset: Option<WirePreset>,
    /// Parameters of the 0.014" wire.
    pub wire_014: WireConfig,
    /// Parameters of the 0.035" wire.
    pub wire_035: WireConfig,
    /// Solver parameters.
    pub solver: SolverConfig,
    /// Episode parameters.
    pub episode: EpisodeConfig,
    /// Policy observation mode: `"route"` (default here, the layout of the shipped policies) or
    /// `"local"` (the paper's state; the default of the Python envs and of Table I).
    pub observation: ObsMode,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            model: ModelKind::Cosserat,
            wire_preset: None,
            wire_014: WireConfig::preset(WirePreset::Wire014),
            wire_035: WireConfig::preset(WirePreset::Wire035),
            solver: SolverConfig::default(),
            episode: EpisodeConfig::default(),
            observation: ObsMode::Route,
        }
    }
}

impl SimConfig {
    /// Parses TOML; unknown keys and bad values are errors naming the key.
    pub fn from_toml_str(s: &str) -> Result<Self, SimError> {
        let cfg: Self = toml::from_str(s).map_err(|e| SimError::ConfigParse {
            path: "<string>".into(),
            message: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Loads a TOML file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, SimError> {
        let p = path.as_ref();
        let text = std::fs::read_to_string(p).map_err(|source| SimError::Io {
            path: p.display().to_string(),
            source,
        })?;
        let cfg: Self = toml::from_str(&text).map_err(|e| SimError::ConfigParse {
            path: p.display().to_string(),
            message: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every value.
    pub fn validate(&self) -> Result<(), SimError> {
        self.wire_014.validate()?;
        self.wire_035.validate()?;
        self.solver.validate()?;
        let e = &self.episode;
        let checks = [
            ("episode.max_translate_mm", e.max_translate_mm),
            ("episode.max_rotate_deg", e.max_rotate_deg),
            ("episode.success_radius_mm", e.success_radius_mm),
            ("episode.initial_inserted_mm", e.initial_inserted_mm),
            ("episode.min_inserted_mm", e.min_inserted_mm),
            ("episode.max_inserted_mm", e.max_inserted_mm),
        ];
        for (name, v) in checks {
            if !v.is_finite() || v <= 0.0 {
                return Err(SimError::InvalidConfig(format!(
                    "{name} must be finite and > 0, got {v}"
                )));
            }
        }
        if !e.unsafe_penetration_radii.is_finite() {
            return Err(SimError::InvalidConfig(format!(
                "episode.unsafe_penetration_radii must be finite, got {}",
                e.unsafe_penetration_radii
            )));
        }
        for (name, v) in [
            (
                "episode.initial_inserted_jitter_mm",
                e.initial_inserted_jitter_mm,
            ),
            ("episode.overshoot_margin_mm", e.overshoot_margin_mm),
            ("episode.step_budget_factor", e.step_budget_factor),
        ] {
            if !v.is_finite() || v < 0.0 {
                return Err(SimError::InvalidConfig(format!(
                    "{name} must be finite and >= 0, got {v}"
                )));
            }
        }
        if e.max_steps == 0 {
            return Err(SimError::InvalidConfig(
                "episode.max_steps must be > 0".into(),
            ));
        }
        if e.min_inserted_mm >= e.max_inserted_mm {
            return Err(SimError::InvalidConfig(
                "episode.min_inserted_mm must be below episode.max_inserted_mm".into(),
            ));
        }
        Ok(())
    }

    /// The wire preset to use in an anatomy.
    pub fn wire_preset_for(&self, anatomy: &Anatomy) -> Result<WirePreset, SimError> {
        match self.wire_preset {
            Some(p) => Ok(p),
            None => anatomy.wire.parse(),
        }
    }

    /// The classifier's vessel-map cues ([`crate::features::map_cues`]) of a tip heading to `target`
    /// in `anatomy`, with the radius and distal segment of the anatomy's wire preset.
    pub fn map_cues(
        &self,
        tip: &crate::features::TipState,
        anatomy: &Anatomy,
        target: usize,
    ) -> Result<[f32; crate::features::MAP_DIM], SimError> {
        let w = self.wire_config(self.wire_preset_for(anatomy)?);
        Ok(crate::features::map_cues(
            tip,
            anatomy,
            target,
            w.radius_mm,
            w.segment_mm,
        ))
    }

    /// The parameters of a preset.
    pub fn wire_config(&self, p: WirePreset) -> &WireConfig {
        match p {
            WirePreset::Wire014 => &self.wire_014,
            WirePreset::Wire035 => &self.wire_035,
        }
    }
}
