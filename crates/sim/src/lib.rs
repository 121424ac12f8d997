//! vlpr-sim: a fast quasi-static guidewire simulator for endovascular navigation.
//!
//! ```
//! use vlpr_sim::{anatomy::{generate, AnatomyKind}, Env, Scenario, SimConfig, TargetChoice};
//! let anatomy = generate(AnatomyKind::Coronary, None);
//! let mut env = Env::new(SimConfig::default(), Scenario::fixed(anatomy, TargetChoice::Index(0)))?;
//! env.reset(7)?;
//! let info = env.step([1.0, 0.0])?;
//! assert!(info.inserted_mm > 8.0);
//! # Ok::<(), vlpr_sim::SimError>(())
//! ```
#![warn(missing_docs)]
// No panicking index on library paths (issue 10): tests, benches and examples may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]

pub mod anatomy;
pub mod batch;
pub mod config;
pub mod env;
pub mod episode_types;
mod error;
pub mod expert;
pub mod features;
pub mod layout;
pub mod lumen;
pub mod render;
pub mod rng;
pub mod wire;

pub use batch::BatchEnv;
pub use config::{EpisodeConfig, SimConfig};
pub use env::{Env, Scenario, Snapshot, TargetChoice, World, randomized_anatomy_of};
pub use episode_types::{EndReason, StepInfo};
pub use error::SimError;
pub use wire::{ModelKind, WireConfig, WireModel, WirePreset};
