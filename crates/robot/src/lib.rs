//! vlpr-robot: the deployed loop.
//!
//! - [`protocol`]: fixed-size `#[repr(C)]` payloads (camera frame, robot state, actuator command,
//!   daemon status, e-stop, procedure; the twin's privileged tip), each with version, sequence
//!   number and timestamp; specified for other languages in `docs/protocol.md`.
//! - [`ipc`]: the iceoryx2 publish-subscribe services carrying them.
//! - [`gait`]: (Δinsert, Δrotate) → strokes of two grippers on carriages of finite travel.
//! - [`policy`]: the exported safetensors actor evaluated in Rust.
//! - [`safety`]: the arrival check and the action filter, the daemon's two safety seams.
//! - [`daemon`]: the loop of the `vlpr-daemon` binary.
//! - [`twin`]: the simulated robot and camera of the `vlpr-twin` binary.
//! - [`recorder`]: MCAP logs with Foxglove's well-known schemas.
//!
//! ```
//! use vlpr_robot::gait::{Gait, GaitConfig};
//! let mut gait = Gait::new(GaitConfig::default())?;
//! let plan = gait.plan(3.0, 10.0)?; // advance 3 mm, rotate 10 degrees
//! let held: f64 = plan.strokes().iter().map(|s| s.carriage_delta_mm[0]).sum();
//! assert_eq!(held, 3.0);
//! # Ok::<(), vlpr_robot::gait::GaitError>(())
//! ```
#![warn(missing_docs)]
// No panicking index on library paths (issue 10): tests, benches and examples may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]

pub mod daemon;
pub mod faults;
pub mod gait;
pub mod ipc;
pub mod npy;
pub mod policy;
pub mod protocol;
pub mod recorder;
pub mod rt;
pub mod safety;
pub mod stats;
pub mod twin;
