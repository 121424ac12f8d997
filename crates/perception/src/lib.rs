//! vlpr-perception: the guidewire's tip and shape from frames, for the deployed loop.
//!
//! Frame (gray `u8`, any size; RGB camera frames first go through [`XrayPreprocess`]) →
//! [`Pipeline`] (line-response segmentation, sub-pixel tip, direction, confidence, tracking in a
//! region around the last tip with full-frame re-detection when the track is lost) → [`Detection`] →
//! [`Registration`] (the vessel map projected with the renderer's [`CameraModel`], topology-tracked
//! along the tree) → [`Lifted`], whose `tip` is the `vlpr_sim::features::TipState` that
//! `features_at` turns into the policy's observation, the layout it was trained on.
//!
//! Pixel coordinates: `x` right, `y` down, pixel `(i, j)` covers `[i, i+1) x [j, j+1)` (centre at
//! `i + 0.5`), as the renderer's ground truth. World: mm, the anatomy's frame.
//!
//! What the image cannot give is taken from the robot ([`RobotState`]): the inserted length and the
//! last action are the robot's; the bend direction is the imaged turn of the distal wire when it is
//! visible, else the last one carried round by the robot's rotation (see [`register`]).
//!
//! ```
//! use vlpr_perception::{CameraModel, GrayFrame, Pipeline, PerceptionConfig, Registration,
//!     RegistrationConfig, RobotState};
//! use vlpr_sim::anatomy::{generate, AnatomyKind};
//! use vlpr_sim::render::{Frame, RenderConfig, Renderer};
//! use vlpr_sim::{Env, Scenario, SimConfig, TargetChoice};
//!
//! let anatomy = generate(AnatomyKind::Coronary, None);
//! let renderer = Renderer::new(&anatomy, &RenderConfig::default())?;
//! let mut env = Env::new(SimConfig::default(), Scenario::fixed(anatomy.clone(), TargetChoice::Index(0)))?;
//! env.reset(3)?;
//! for _ in 0..5 { env.step([1.0, 0.0])?; }
//! let wire = env.wire().expect("after reset");
//! let mut frame = Frame::new();
//! renderer.frame(wire.nodes_mm(), wire.radius_mm(), 0, &mut frame)?;
//!
//! let mut reg = Registration::new(&anatomy, CameraModel::from_renderer(&renderer)?, 0,
//!     RegistrationConfig::default())?;
//! let mut pipeline = Pipeline::new(PerceptionConfig::default())?;
//! pipeline.set_prior(reg.vessel_prior())?;
//! let det = pipeline.process(&GrayFrame::new(frame.size_px, frame.size_px, &frame.pixels)?)?;
//! let tip = det.tip.expect("the wire is in view");
//! let err_px = ((tip.tip_px[0] - frame.tip_px[0]).powi(2) + (tip.tip_px[1] - frame.tip_px[1]).powi(2)).sqrt();
//! assert!(err_px < 3.0, "{err_px}");
//! let robot = RobotState { inserted_mm: wire.inserted_mm(), rotation_deg: 0.0, last_action: [1.0, 0.0] };
//! let lifted = reg.lift(det, &robot)?;
//! let obs = reg.observation(&lifted, vlpr_sim::features::ObsMode::Local);
//! assert_eq!(obs.to_flat().len(), vlpr_sim::features::LOCAL_OBS_DIM);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]
// No panicking index on library paths (issue 10): tests, benches and examples may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]

pub mod detect;
mod error;
pub mod frame;
pub mod register;
pub mod verify;

pub use detect::{Detection, DetectionMode, PerceptionConfig, Pipeline, TipPx, VesselPrior};
pub use error::PerceptionError;
pub use frame::{GrayFrame, XrayPreprocess};
pub use register::{CameraModel, Lifted, Registration, RegistrationConfig, RobotState};
