//! vlpr-sim: a fast quasi-static guidewire simulator for endovascular navigation.
#![warn(missing_docs)]

pub mod anatomy;
pub mod episode_types;
pub mod render;

pub use episode_types::{EndReason, StepInfo};
