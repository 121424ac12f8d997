//! The digital twin (`vlpr-twin`): a simulated two-gripper robot and camera that speak the
//! protocol. It executes the daemon's strokes on vlpr-sim (with grip slip above an axial force
//! limit), renders camera frames at a configured rate and latency, and publishes robot state,
//! frames and (on its own privileged service) the true tip.
//!
//! The twin stands where the paper has its physical phantom: its TOML config carries a *reality
//! gap* (wire stiffness and friction scales, tip shape, vessel radius scale, render look), so the
//! policy meets conditions it was not trained on, while the daemon keeps the nominal vessel map
//! and camera calibration.
//!
//! Episodes run for every requested target × trial; each gets a [`Procedure`] (the operator's
//! choice of target, not privileged) and ends on success, unsafe force, the step limit, or a
//! wall-clock timeout. The twin prints one JSON line per episode (the evaluation; the daemon never
//! sees it) and a summary last.

use crate::faults::{FaultKind, FaultPlan, FaultSchedule};
use crate::gait::{self, GaitState};
use crate::ipc::{Bus, IpcError, Pub, Sub};
use crate::protocol::{
    ActuatorCommand, CameraFrame, CommandMode, FRAME_MAX_SIDE_PX, PROTOCOL_VERSION, Procedure,
    RobotState, TipTruth, now_ns,
};
use crate::safety::estop::{EstopListener, EstopNotifier};
use crate::safety::{Arrival, ArrivalGate};
use crate::stats::Samples;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};
use vlpr_sim::render::{Frame, RenderConfig, Renderer};
use vlpr_sim::{EndReason, Env, Scenario, SimConfig, TargetChoice, WirePreset};

/// A twin failure.
#[derive(Debug, thiserror::Error)]
pub enum TwinError {
    /// The config file could not be read or parsed, or a value is out of range.
    #[error("twin config {path}: {message}")]
    Config {
        /// File (or `<cli>`).
        path: String,
        /// What is wrong.
        message: String,
    },
    /// Transport.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// Simulation.
    #[error(transparent)]
    Sim(#[from] vlpr_sim::SimError),
    /// Rendering.
    #[error(transparent)]
    Render(#[from] vlpr_sim::render::RenderError),
}

/// Camera timing and noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Frame rate, Hz. 0 = lockstep: a frame right after each executed command (fast runs).
    pub rate_hz: f64,
    /// Capture-to-publish latency, ms.
    pub latency_ms: f64,
    /// Noise sigma in gray levels; overrides `render.noise_sigma` when set.
    pub noise_sigma: Option<f64>,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            rate_hz: 15.0,
            latency_ms: 20.0,
            noise_sigma: None,
        }
    }
}

/// The reality gap between the twin and the nominal model the policy was trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealityGap {
    /// Multiplies the wire's bending and torsional stiffness (EI, GJ).
    pub wire_stiffness_scale: f64,
    /// Multiplies the wall friction coefficient.
    pub friction_scale: f64,
    /// Overrides the pre-shaped tip angle of every wire preset, degrees.
    pub tip_angle_deg: Option<f64>,
    /// Overrides the length of the pre-shaped bend of every wire preset, mm.
    pub tip_length_mm: Option<f64>,
    /// Multiplies each wire preset's pre-shaped tip angle (after `tip_angle_deg`): a relative
    /// mis-shaping that keeps the presets' own shapes (0.014" 50°, 0.035" 60°) apart. An absolute
    /// angle for both presets is a different wire on one anatomy or the other: 40° for every wire
    /// turned the renal wire from 60° to 40° and no renal episode reached its target.
    pub tip_angle_scale: f64,
    /// Multiplies each wire preset's bend length (after `tip_length_mm`).
    pub tip_length_scale: f64,
    /// Multiplies every vessel radius of the twin's anatomy (the daemon's map keeps the nominal).
    pub vessel_radius_scale: f64,
}

impl Default for RealityGap {
    fn default() -> Self {
        Self {
            wire_stiffness_scale: 1.0,
            friction_scale: 1.0,
            tip_angle_deg: None,
            tip_length_mm: None,
            tip_angle_scale: 1.0,
            tip_length_scale: 1.0,
            vessel_radius_scale: 1.0,
        }
    }
}

/// The simulated robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// Carriage travel, mm (must match the daemon's gait).
    pub travel_mm: f64,
    /// Axial load above which the holding grip slips, N.
    pub grip_force_limit_n: f64,
    /// Fraction of the commanded insertion lost when the grip slips.
    pub slip_fraction: f64,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            travel_mm: 10.0,
            grip_force_limit_n: 0.5,
            slip_fraction: 0.5,
        }
    }
}

/// The twin's whole configuration (TOML; every section optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TwinConfig {
    /// iceoryx2 namespace.
    pub namespace: String,
    /// `coronary`, `carotid`, `renal` or an anatomy file/folder.
    pub anatomy: String,
    /// `all` or a target name.
    pub target: String,
    /// Base seed; trial k of target t uses `seed + k + 7919 t` (as the expert example).
    pub seed: u64,
    /// Trials per target.
    pub trials: usize,
    /// Wire preset (`"0.014"` or `"0.035"`); the anatomy's own by default.
    pub wire: Option<WirePreset>,
    /// A vlpr-sim TOML (`sim.toml` layout); the defaults otherwise.
    pub sim_config: Option<PathBuf>,
    /// Camera timing and noise.
    pub camera: CameraConfig,
    /// Reality gap.
    pub gap: RealityGap,
    /// Render look and camera geometry (geometry fields must match the daemon's calibration).
    pub render: RenderConfig,
    /// Robot.
    pub robot: RobotConfig,
    /// An episode with no command for this long is aborted, s.
    pub command_timeout_s: f64,
}

impl Default for TwinConfig {
    fn default() -> Self {
        Self {
            namespace: "default".into(),
            anatomy: "coronary".into(),
            target: "all".into(),
            seed: 1,
            trials: 1,
            wire: None,
            sim_config: None,
            camera: CameraConfig::default(),
            gap: RealityGap::default(),
            render: RenderConfig::default(),
            robot: RobotConfig::default(),
            command_timeout_s: 10.0,
        }
    }
}

impl TwinConfig {
    /// Parses TOML (unknown keys are errors naming the key).
    pub fn from_toml_str(text: &str, path: &str) -> Result<Self, TwinError> {
        let cfg: Self = toml::from_str(text).map_err(|e| TwinError::Config {
            path: path.into(),
            message: e.to_string(),
        })?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    /// Loads a TOML file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, TwinError> {
        let p = path.as_ref();
        let text = std::fs::read_to_string(p).map_err(|e| TwinError::Config {
            path: p.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_toml_str(&text, &p.display().to_string())
    }

    /// Checks every value.
    pub fn validate(&self, path: &str) -> Result<(), TwinError> {
        let bad = |m: String| TwinError::Config {
            path: path.into(),
            message: m,
        };
        crate::ipc::validate_namespace(&self.namespace).map_err(|e| bad(e.to_string()))?;
        let pos = [
            ("gap.wire_stiffness_scale", self.gap.wire_stiffness_scale),
            ("gap.friction_scale", self.gap.friction_scale),
            ("gap.vessel_radius_scale", self.gap.vessel_radius_scale),
            ("gap.tip_angle_scale", self.gap.tip_angle_scale),
            ("gap.tip_length_scale", self.gap.tip_length_scale),
            ("robot.travel_mm", self.robot.travel_mm),
            ("robot.grip_force_limit_n", self.robot.grip_force_limit_n),
            ("command_timeout_s", self.command_timeout_s),
        ];
        for (k, v) in pos {
            if !v.is_finite() || v <= 0.0 {
                return Err(bad(format!("{k} must be finite and > 0, got {v}")));
            }
        }
        let c = &self.camera;
        if !c.rate_hz.is_finite() || c.rate_hz < 0.0 || c.rate_hz > 1000.0 {
            return Err(bad(format!(
                "camera.rate_hz must be in [0, 1000], got {}",
                c.rate_hz
            )));
        }
        if !c.latency_ms.is_finite() || c.latency_ms < 0.0 || c.latency_ms > 1000.0 {
            return Err(bad(format!(
                "camera.latency_ms must be in [0, 1000], got {}",
                c.latency_ms
            )));
        }
        if let Some(n) = c.noise_sigma
            && (!n.is_finite() || n < 0.0)
        {
            return Err(bad(format!("camera.noise_sigma must be >= 0, got {n}")));
        }
        let s = self.robot.slip_fraction;
        if !s.is_finite() || !(0.0..=1.0).contains(&s) {
            return Err(bad(format!(
                "robot.slip_fraction must be in [0, 1], got {s}"
            )));
        }
        if self.trials == 0 {
            return Err(bad("trials must be >= 1".into()));
        }
        if self.render.image_size_px > crate::protocol::FRAME_MAX_SIDE_PX {
            return Err(bad(format!(
                "render.image_size_px {} exceeds the protocol's {}",
                self.render.image_size_px,
                crate::protocol::FRAME_MAX_SIDE_PX
            )));
        }
        self.render.validate().map_err(|e| bad(e.to_string()))?;
        Ok(())
    }

    /// The render config the twin uses (noise override applied).
    pub fn render_config(&self) -> RenderConfig {
        let mut r = self.render.clone();
        if let Some(n) = self.camera.noise_sigma {
            r.noise_sigma = n;
        }
        r
    }

    /// The simulator config with the reality gap applied.
    pub fn sim_config(&self) -> Result<SimConfig, TwinError> {
        let mut sim = match &self.sim_config {
            Some(p) => SimConfig::from_file(p)?,
            None => SimConfig::default(),
        };
        sim.wire_preset = self.wire.or(sim.wire_preset);
        for w in [&mut sim.wire_014, &mut sim.wire_035] {
            w.shaft_ei_nmm2 *= self.gap.wire_stiffness_scale;
            w.tip_ei_nmm2 *= self.gap.wire_stiffness_scale;
            w.torsion_gj_nmm2 *= self.gap.wire_stiffness_scale;
            w.friction *= self.gap.friction_scale;
            if let Some(a) = self.gap.tip_angle_deg {
                w.preshape_angle_deg = a;
            }
            if let Some(l) = self.gap.tip_length_mm {
                w.preshape_length_mm = l;
            }
            w.preshape_angle_deg *= self.gap.tip_angle_scale;
            w.preshape_length_mm *= self.gap.tip_length_scale;
        }
        sim.validate()?;
        Ok(sim)
    }
}

/// The twin's anatomy: the nominal one with the vessel radius scale applied.
pub fn gap_anatomy(
    nominal: &vlpr_sim::anatomy::Anatomy,
    gap: &RealityGap,
) -> vlpr_sim::anatomy::Anatomy {
    let mut a = nominal.clone();
    if gap.vessel_radius_scale != 1.0 {
        for b in &mut a.branches {
            for r in &mut b.radii_mm {
                *r *= gap.vessel_radius_scale;
            }
        }
    }
    a
}

/// One episode's outcome (the twin's JSON line).
#[derive(Debug, Clone, Serialize)]
pub struct EpisodeOutcome {
    /// Episode identifier.
    pub episode_id: u64,
    /// Anatomy name.
    pub anatomy: String,
    /// Target name.
    pub target: String,
    /// Episode seed.
    pub seed: u64,
    /// `Success`, `UnsafeForce`, `StepLimit`, `Timeout`, ...
    pub end: String,
    /// Whether the target was reached.
    pub success: bool,
    /// Control steps (commands executed, holds included).
    pub steps: u32,
    /// Commands that were holds.
    pub holds: u32,
    /// Commands rejected (malformed or breaking a gait invariant).
    pub rejected_commands: u32,
    /// Grip slips.
    pub slips: u32,
    /// Steps with wall contact.
    pub contact_steps: u32,
    /// Largest wall force, N.
    pub peak_force_n: f64,
    /// Distance to the target at the end, mm.
    pub target_distance_mm: f64,
    /// Frames published.
    pub frames: u64,
    /// Wall time, s.
    pub wall_s: f64,
    /// Stroke commands not executed because the robot's e-stop was latched.
    pub estop_refused: u32,
    /// Stroke commands cancelled by a hold that followed them before they were executed.
    pub preempted: u32,
    /// The scheduled faults the twin injects (every kind but `nan_policy`, which the daemon
    /// injects) and whether each took effect before the episode ended (the evaluation's ground
    /// truth; the daemon never sees it).
    pub faults: Vec<InjectedFault>,
}

/// A scheduled fault as the twin injected it.
#[derive(Debug, Clone, Serialize)]
pub struct InjectedFault {
    /// Kind.
    pub kind: FaultKind,
    /// Scheduled step.
    pub at_step: u32,
    /// Whether it took effect: a frozen or dropped frame, a NaN state, a malformed frame, the
    /// e-stop pressed, a slipping advance (a driver crash ends the twin and is not reported here).
    pub injected: bool,
    /// The twin's step (commands executed) when it first took effect.
    pub injected_step: Option<u32>,
}

/// The digital twin.
pub struct Twin {
    cfg: TwinConfig,
    bus: Bus,
    frames: Pub<CameraFrame>,
    states: Pub<RobotState>,
    procedures: Pub<Procedure>,
    truth: Pub<TipTruth>,
    commands: Sub<ActuatorCommand>,
    gate: ArrivalGate,
    anatomy: Arc<vlpr_sim::anatomy::Anatomy>,
    sim: SimConfig,
    renderer: Renderer,
    frame: Frame,
    render_ms: Samples,
    step_ms: Samples,
    total_frames: u64,
    faults: FaultPlan,
    estop: EstopNotifier,
    estop_rx: EstopListener,
    skip_episodes: usize,
    last_frame: Option<(u64, u64, u64)>,
    /// Frames captured and not yet published (the camera's latency is a delay line: the robot
    /// keeps executing commands and the camera keeps capturing while earlier frames are in flight).
    in_flight: std::collections::VecDeque<InFlight>,
    /// Pixel buffers of published frames, reused by later captures.
    spare: Vec<Vec<u8>>,
}

/// A captured frame on its way out of the camera.
#[derive(Debug)]
struct InFlight {
    /// Publication time (capture plus the camera latency), ns.
    due_ns: u64,
    episode_id: u64,
    index: u64,
    capture_ns: u64,
    fault: FrameFault,
    size_px: usize,
    pixels: Vec<u8>,
}

/// How the camera misbehaves for one frame (fault injection).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FrameFault {
    /// A normal frame.
    None,
    /// The camera repeats its last frame, header included (a frozen grabber).
    Freeze,
    /// The camera sends nothing.
    Drop,
    /// A payload of another protocol version.
    WrongVersion,
    /// A size field out of range.
    WrongSize,
}

impl std::fmt::Debug for Twin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Twin")
            .field("namespace", &self.cfg.namespace)
            .finish_non_exhaustive()
    }
}

struct Robot {
    carriage_mm: [f64; 2],
    closed: [bool; 2],
    insertion_mm: f64,
    rotation_deg: f64,
    last_seq: u64,
    exec_insert_mm: f64,
    /// The wire's own advance during the last command (the entry-port wire-motion sensor).
    wire_motion_mm: f64,
    /// Commands taken up this episode.
    executed: u32,
    exec_rotate_deg: f64,
    axial_force_n: f64,
}

impl Twin {
    /// Builds the twin: anatomy with the gap, renderer, services.
    pub fn new(cfg: TwinConfig) -> Result<Self, TwinError> {
        cfg.validate("<config>")?;
        let nominal = crate::daemon::load_anatomy(&cfg.anatomy).map_err(|e| TwinError::Config {
            path: "anatomy".into(),
            message: e.to_string(),
        })?;
        let anatomy = Arc::new(gap_anatomy(&nominal, &cfg.gap));
        let sim = cfg.sim_config()?;
        let renderer = Renderer::new(&anatomy, &cfg.render_config())?;
        let bus = Bus::new("vlpr-twin", &cfg.namespace)?;
        let estop =
            EstopNotifier::open(bus.node(), &cfg.namespace).map_err(|e| TwinError::Config {
                path: "safety/estop_event".into(),
                message: e.to_string(),
            })?;
        let estop_rx =
            EstopListener::open(bus.node(), &cfg.namespace).map_err(|e| TwinError::Config {
                path: "safety/estop_event".into(),
                message: e.to_string(),
            })?;
        Ok(Self {
            frames: bus.publisher()?,
            states: bus.publisher()?,
            procedures: bus.publisher()?,
            truth: bus.publisher()?,
            commands: bus.subscriber()?,
            bus,
            gate: ArrivalGate::new(),
            anatomy,
            sim,
            renderer,
            frame: Frame::new(),
            render_ms: Samples::with_capacity(1 << 14),
            step_ms: Samples::with_capacity(1 << 14),
            total_frames: 0,
            faults: FaultPlan::None,
            estop,
            estop_rx,
            skip_episodes: 0,
            last_frame: None,
            in_flight: std::collections::VecDeque::new(),
            spare: Vec::new(),
            cfg,
        })
    }

    /// Injects the faults of `plan` in every episode (see [`crate::faults`]): the camera freezes
    /// (first half of the window) then drops out, the driver process is killed, the state carries
    /// NaN, frames arrive with a wrong version or size field, the robot's e-stop button is pressed
    /// (and reset when the window ends), the holding gripper slips.
    pub fn set_faults(&mut self, plan: FaultPlan) {
        self.faults = plan;
    }

    /// Skips the first `n` episodes (ids and seeds as if they had run): a restart after a crash.
    pub fn set_skip_episodes(&mut self, n: usize) {
        self.skip_episodes = n;
    }

    /// The target indices the config asks for.
    pub fn targets(&self) -> Result<Vec<usize>, TwinError> {
        if self.cfg.target == "all" {
            Ok((0..self.anatomy.targets.len()).collect())
        } else {
            self.anatomy
                .target_index(&self.cfg.target)
                .map(|i| vec![i])
                .ok_or_else(|| TwinError::Config {
                    path: "target".into(),
                    message: format!("no target {:?} in {}", self.cfg.target, self.anatomy.name),
                })
        }
    }

    /// Runs every episode; calls `on_episode` after each. Returns the process figures as JSON.
    pub fn run(
        &mut self,
        mut on_episode: impl FnMut(&EpisodeOutcome),
    ) -> Result<serde_json::Value, TwinError> {
        let cpu0 = crate::stats::process_cpu_s();
        let t0 = Instant::now();
        let mut outcomes = Vec::new();
        let mut episode_id = 0u64;
        for t in self.targets()? {
            for k in 0..self.cfg.trials {
                episode_id += 1;
                let seed = self
                    .cfg
                    .seed
                    .wrapping_add(k as u64)
                    .wrapping_add(7919 * t as u64);
                if (episode_id as usize) <= self.skip_episodes {
                    continue;
                }
                let out = self.episode(episode_id, t, seed)?;
                on_episode(&out);
                outcomes.push(out);
            }
        }
        let cpu = crate::stats::process_cpu_s() - cpu0;
        let frames = self.total_frames.max(1);
        Ok(serde_json::json!({
            "twin_episodes": outcomes.len(),
            "successes": outcomes.iter().filter(|o| o.success).count(),
            "frames": self.total_frames,
            "wall_s": t0.elapsed().as_secs_f64(),
            "cpu_ms_per_frame": cpu * 1e3 / frames as f64,
            "render_ms_p50": self.render_ms.quantile(0.5),
            "render_ms_p99": self.render_ms.quantile(0.99),
            "sim_step_ms_p50": self.step_ms.quantile(0.5),
            "sim_step_ms_p99": self.step_ms.quantile(0.99),
        }))
    }

    fn publish_procedure(&mut self, id: u64, target: usize, active: bool) -> Result<(), TwinError> {
        self.procedures.send_with(|p| {
            p.episode_id = id;
            p.target_index = target as u32;
            p.active = u32::from(active);
        })?;
        Ok(())
    }

    fn publish_state(&mut self, id: u64, r: &Robot, nan: bool) -> Result<(), TwinError> {
        let travel = self.cfg.robot.travel_mm;
        self.states.send_with(|s| {
            s.episode_id = id;
            s.insertion_mm = if nan { f64::NAN } else { r.insertion_mm };
            s.rotation_deg = r.rotation_deg;
            s.carriage_mm = r.carriage_mm;
            s.carriage_travel_mm = travel;
            s.axial_force_n = r.axial_force_n;
            s.last_command_seq = r.last_seq;
            s.executed_insert_mm = r.exec_insert_mm;
            s.wire_motion_mm = r.wire_motion_mm;
            s.commands_executed = r.executed;
            s.executed_rotate_deg = r.exec_rotate_deg;
            s.gripper_closed = [u8::from(r.closed[0]), u8::from(r.closed[1])];
            s.busy = 0;
        })?;
        Ok(())
    }

    /// Renders the current wire, publishes the privileged tip and puts the frame on the delay line
    /// (published `latency_ms` after `capture_ns`). Returns whether a fault was injected.
    fn capture(
        &mut self,
        env: &Env,
        id: u64,
        index: u64,
        capture_ns: u64,
        fault: FrameFault,
    ) -> Result<bool, TwinError> {
        if fault == FrameFault::Drop {
            return Ok(true);
        }
        let Some(w) = env.wire() else {
            return Ok(false);
        };
        let t = Instant::now();
        self.renderer.frame(
            w.nodes_mm(),
            w.radius_mm(),
            index.wrapping_add(id << 20),
            &mut self.frame,
        )?;
        self.render_ms.push(t.elapsed().as_secs_f64() * 1e3);
        if let Some(tip) = env.tip_state() {
            self.truth.send_with(|s| {
                s.episode_id = id;
                s.frame_index = index;
                s.tip_mm = tip.tip_mm.into();
                s.tip_dir = tip.tip_dir.into();
                s.bend_dir = tip.bend_dir.into();
                s.inserted_mm = tip.inserted_mm;
            })?;
        }
        // Latency: the frame leaves the camera `latency_ms` after exposure. It joins the delay
        // line; `publish_due` sends it when it is due, while the loop goes on executing commands.
        let n = self.frame.size_px;
        let mut pixels = self.spare.pop().unwrap_or_default();
        pixels.clone_from(&self.frame.pixels);
        // A frozen grabber repeats the last frame it sent: injected when there is one before it
        // (the delay line holds only this episode's frames).
        let has_prior =
            self.last_frame.is_some() || self.in_flight.iter().any(|f| f.fault == FrameFault::None);
        self.in_flight.push_back(InFlight {
            due_ns: capture_ns + (self.cfg.camera.latency_ms * 1e6) as u64,
            episode_id: id,
            index,
            capture_ns,
            fault,
            size_px: n,
            pixels,
        });
        self.total_frames += 1;
        self.publish_due()?;
        Ok(match fault {
            FrameFault::None => false,
            FrameFault::Freeze => has_prior,
            FrameFault::Drop | FrameFault::WrongVersion | FrameFault::WrongSize => true,
        })
    }

    /// Publishes the frames of the delay line that are due, oldest first.
    fn publish_due(&mut self) -> Result<(), TwinError> {
        let now = now_ns();
        while self.in_flight.front().is_some_and(|f| f.due_ns <= now) {
            let Some(f) = self.in_flight.pop_front() else {
                break;
            };
            self.publish_frame(&f)?;
            self.spare.push(f.pixels);
        }
        Ok(())
    }

    /// Time until the next frame of the delay line is due (`None`: none in flight).
    fn next_due(&self) -> Option<Duration> {
        self.in_flight
            .front()
            .map(|f| Duration::from_nanos(f.due_ns.saturating_sub(now_ns())))
    }

    /// Drops the frames still in flight (an episode ended; its frames would be ignored).
    fn drop_in_flight(&mut self) {
        while let Some(f) = self.in_flight.pop_front() {
            self.spare.push(f.pixels);
        }
    }

    fn publish_frame(&mut self, fr: &InFlight) -> Result<(), TwinError> {
        let frozen = match (fr.fault, self.last_frame) {
            (FrameFault::Freeze, Some(last)) => Some(last),
            _ => None,
        };
        let (id, index, capture_ns, fault, n) =
            (fr.episode_id, fr.index, fr.capture_ns, fr.fault, fr.size_px);
        let px = &fr.pixels;
        let seq = self.frames.send_tampered(
            |f| {
                f.episode_id = id;
                f.frame_index = index;
                f.capture_ns = capture_ns;
                f.width_px = n as u32;
                f.height_px = n as u32;
                if let Some(dst) = f.pixels.get_mut(..px.len()) {
                    dst.copy_from_slice(px);
                }
            },
            |f| match fault {
                FrameFault::WrongVersion => f.header.version = PROTOCOL_VERSION + 1,
                FrameFault::WrongSize => f.width_px = FRAME_MAX_SIDE_PX as u32 + 1,
                FrameFault::Freeze => {
                    if let Some((seq, cap, idx)) = frozen {
                        f.header.sequence = seq;
                        f.capture_ns = cap;
                        f.frame_index = idx;
                    }
                }
                FrameFault::None | FrameFault::Drop => {}
            },
        )?;
        if fault == FrameFault::None {
            self.last_frame = Some((seq, capture_ns, index));
        }
        Ok(())
    }

    fn episode(&mut self, id: u64, target: usize, seed: u64) -> Result<EpisodeOutcome, TwinError> {
        let started = Instant::now();
        let mut env = Env::new(
            self.sim.clone(),
            Scenario::Fixed {
                anatomy: self.anatomy.clone(),
                target: TargetChoice::Index(target),
            },
        )?;
        let info0 = env.reset(seed)?.clone();
        let ep = self.sim.episode.clone();
        let friction = {
            let preset = self.sim.wire_preset_for(&self.anatomy)?;
            self.sim.wire_config(preset).friction
        };
        let mut robot = Robot {
            carriage_mm: [0.0, 0.0],
            closed: [true, false],
            insertion_mm: info0.inserted_mm,
            rotation_deg: 0.0,
            last_seq: 0,
            exec_insert_mm: 0.0,
            wire_motion_mm: 0.0,
            executed: 0,
            exec_rotate_deg: 0.0,
            axial_force_n: 0.0,
        };
        let mut steps = 0u32;
        let mut holds = 0u32;
        let mut rejected = 0u32;
        let mut slips = 0u32;
        let mut frames = 0u64;
        let mut peak = info0.max_contact_force_n;
        let mut info = info0;
        let schedule: FaultSchedule = self.faults.schedule_for(id);
        let mut estop_sent = vec![(false, false); schedule.faults.len()];
        let mut injected: Vec<Option<u32>> = vec![None; schedule.faults.len()];
        let mut estop_refused = 0u32;
        let mut preempted = 0u32;
        // The robot's own e-stop latch: set by its button and by any e-stop event (CLI, Python,
        // console), released by a reset. While it is set no stroke is executed.
        let mut estop_latched = false;
        let _ = self.estop_rx.poll();
        let mut batch: Vec<ActuatorCommand> = Vec::with_capacity(8);
        let mut modes: Vec<u32> = Vec::with_capacity(8);
        let mut slips_left: Vec<u32> = schedule.faults.iter().map(|f| f.duration_steps).collect();
        self.last_frame = None;
        let nan_at = |steps: u32| {
            schedule
                .active_at(steps)
                .is_some_and(|f| f.kind == FaultKind::NanState)
        };
        let lockstep = self.cfg.camera.rate_hz == 0.0;
        let period = if lockstep {
            Duration::ZERO
        } else {
            Duration::from_secs_f64(1.0 / self.cfg.camera.rate_hz)
        };
        let mut next_frame = Instant::now();
        let mut frame_due = true;
        let mut last_command = Instant::now();
        let mut last_procedure = Instant::now() - Duration::from_secs(1);
        let timeout = Duration::from_secs_f64(self.cfg.command_timeout_s);
        let mark = |injected: &mut Vec<Option<u32>>, kind: FaultKind, steps: u32| {
            for (f, inj) in schedule.faults.iter().zip(injected.iter_mut()) {
                if f.kind == kind && f.active_at(steps) && inj.is_none() {
                    *inj = Some(steps);
                }
            }
        };
        if nan_at(steps) {
            mark(&mut injected, FaultKind::NanState, steps);
        }
        self.publish_state(id, &robot, nan_at(steps))?;
        let end = loop {
            // Frames whose latency has passed leave the camera.
            self.publish_due()?;
            // Faults of the step about to be commanded (`steps` commands executed so far).
            let active = schedule.active_at(steps).copied();
            for (f, sent) in schedule.faults.iter().zip(estop_sent.iter_mut()) {
                if f.kind != FaultKind::Estop {
                    continue;
                }
                if !sent.0 && steps >= f.at_step {
                    // The robot's e-stop button: it stops the robot itself and tells the daemon.
                    estop_latched = true;
                    let _ = self.estop.stop();
                    sent.0 = true;
                } else if sent.0 && !sent.1 && steps >= f.end_step() {
                    let _ = self.estop.reset();
                    estop_latched = false;
                    sent.1 = true;
                }
            }
            for (f, inj) in schedule.faults.iter().zip(injected.iter_mut()) {
                if f.kind == FaultKind::Estop && inj.is_none() && steps >= f.at_step {
                    *inj = Some(steps);
                }
            }
            if let Ok(sig) = self.estop_rx.poll() {
                if sig.stop {
                    estop_latched = true;
                } else if sig.reset {
                    estop_latched = false;
                }
            }
            if let Some(f) = active
                && f.kind == FaultKind::DriverCrash
            {
                // The driver dies: SIGKILL, no clean-up, no last words (as a crash in the field).
                let pid = std::process::id().to_string();
                let _ = std::process::Command::new("kill")
                    .args(["-KILL", &pid])
                    .status();
                std::process::abort();
            }
            if last_procedure.elapsed() >= Duration::from_millis(200) {
                self.publish_procedure(id, target, true)?;
                last_procedure = Instant::now();
            }
            // Commands: every one queued is taken at once; a hold preempts the strokes queued
            // before it (they are not executed), as a real driver's hold cancels the stroke in
            // flight.
            batch.clear();
            while let Some(sample) = self.commands.receive()? {
                let cmd: ActuatorCommand = *sample.payload();
                drop(sample);
                if self.gate.admit(Arrival::Command(&cmd)).is_err() {
                    rejected += 1;
                    continue;
                }
                if cmd.episode_id != id || info.end != EndReason::Running {
                    continue;
                }
                batch.push(cmd);
            }
            modes.clear();
            modes.extend(batch.iter().map(|c| c.mode));
            for (k, cmd) in batch.iter().enumerate() {
                if info.end != EndReason::Running {
                    break;
                }
                last_command = Instant::now();
                steps += 1;
                robot.last_seq = cmd.header.sequence;
                robot.exec_insert_mm = 0.0;
                robot.wire_motion_mm = 0.0;
                robot.executed = steps;
                robot.exec_rotate_deg = 0.0;
                if cmd.mode == CommandMode::Hold as u32 {
                    holds += 1;
                } else if preempted_by_hold(&modes, k) {
                    preempted += 1;
                } else if estop_latched {
                    estop_refused += 1;
                } else {
                    let start = GaitState {
                        carriage_mm: robot.carriage_mm,
                        closed: robot.closed,
                    };
                    match gait::execute(start, self.cfg.robot.travel_mm, cmd.strokes()) {
                        Err(_) => rejected += 1,
                        Ok((ins, rot, st)) => {
                            // Axial load at the grip: Coulomb friction of the wall contacts.
                            let load = friction * info.total_contact_force_n;
                            robot.axial_force_n = load;
                            let slip = load > self.cfg.robot.grip_force_limit_n && ins != 0.0;
                            // A worn gripper: from its fault's step on, the next
                            // `duration_steps` advancing commands slip (a grip slips under load,
                            // not while the wire is only turned).
                            let cmd_step = steps.saturating_sub(1);
                            let mut injected_slip = false;
                            if ins > 0.0 {
                                for ((f, left), inj) in schedule
                                    .faults
                                    .iter()
                                    .zip(slips_left.iter_mut())
                                    .zip(injected.iter_mut())
                                {
                                    if f.kind == FaultKind::GripSlip
                                        && cmd_step >= f.at_step
                                        && *left > 0
                                    {
                                        *left -= 1;
                                        injected_slip = true;
                                        inj.get_or_insert(cmd_step);
                                        break;
                                    }
                                }
                            }
                            let true_ins = if injected_slip {
                                // The holding gripper slips completely: the carriage moves, the wire stays.
                                slips += 1;
                                0.0
                            } else if slip {
                                slips += 1;
                                ins * (1.0 - self.cfg.robot.slip_fraction)
                            } else {
                                ins
                            };
                            let t = Instant::now();
                            info = env
                                .step([true_ins / ep.max_translate_mm, rot / ep.max_rotate_deg])?
                                .clone();
                            self.step_ms.push(t.elapsed().as_secs_f64() * 1e3);
                            peak = peak.max(info.max_contact_force_n);
                            robot.carriage_mm = st.carriage_mm;
                            robot.closed = st.closed;
                            robot.insertion_mm += ins;
                            robot.rotation_deg += rot;
                            robot.exec_insert_mm = ins;
                            robot.wire_motion_mm = true_ins;
                            robot.exec_rotate_deg = rot;
                        }
                    }
                }
                if info.end == EndReason::Running && steps >= ep.max_steps {
                    info.end = EndReason::StepLimit;
                }
                if nan_at(steps) {
                    mark(&mut injected, FaultKind::NanState, steps);
                }
                self.publish_state(id, &robot, nan_at(steps))?;
                if lockstep {
                    frame_due = true;
                }
            }
            if info.end != EndReason::Running {
                break format!("{:?}", info.end);
            }
            if last_command.elapsed() > timeout {
                break "Timeout".to_string();
            }
            if lockstep && Instant::now() >= next_frame {
                // Lockstep: repeat the frame when no command came (a daemon that started late).
                frame_due = true;
            }
            if !lockstep && Instant::now() >= next_frame {
                frame_due = true;
                next_frame += period;
                if next_frame < Instant::now() {
                    next_frame = Instant::now() + period;
                }
            }
            if frame_due {
                frame_due = false;
                if lockstep {
                    next_frame = Instant::now() + Duration::from_millis(100);
                }
                let fault = match schedule.active_at(steps).copied() {
                    Some(f) if f.kind == FaultKind::StaleCamera => {
                        if (steps - f.at_step) * 2 < f.duration_steps.max(2) {
                            FrameFault::Freeze
                        } else {
                            FrameFault::Drop
                        }
                    }
                    Some(f) if f.kind == FaultKind::MalformedPayload => {
                        if (steps - f.at_step).is_multiple_of(2) {
                            FrameFault::WrongVersion
                        } else {
                            FrameFault::WrongSize
                        }
                    }
                    _ => FrameFault::None,
                };
                // State first (the heartbeat a late subscriber needs), then the frame.
                if nan_at(steps) {
                    mark(&mut injected, FaultKind::NanState, steps);
                }
                self.publish_state(id, &robot, nan_at(steps))?;
                if self.capture(&env, id, frames, now_ns(), fault)? {
                    let kind = match fault {
                        FrameFault::Freeze | FrameFault::Drop => FaultKind::StaleCamera,
                        _ => FaultKind::MalformedPayload,
                    };
                    mark(&mut injected, kind, steps);
                }
                frames += 1;
            }
            let wait = self.next_due().map_or(Duration::from_micros(100), |d| {
                d.min(Duration::from_micros(100))
            });
            self.bus.wait(wait)?;
        };
        self.drop_in_flight();
        self.publish_procedure(id, target, false)?;
        let tname = self
            .anatomy
            .targets
            .get(target)
            .map_or(String::new(), |t| t.name.clone());
        Ok(EpisodeOutcome {
            episode_id: id,
            anatomy: self.anatomy.name.clone(),
            target: tname,
            seed,
            success: end == "Success",
            end,
            steps,
            holds,
            rejected_commands: rejected,
            slips,
            contact_steps: info.contact_steps,
            peak_force_n: peak,
            target_distance_mm: info.target_distance_mm,
            frames,
            wall_s: started.elapsed().as_secs_f64(),
            estop_refused,
            preempted,
            faults: schedule
                .faults
                .iter()
                .zip(&injected)
                .filter(|(f, _)| !matches!(f.kind, FaultKind::NanPolicy | FaultKind::DriverCrash))
                .map(|(f, inj)| InjectedFault {
                    kind: f.kind,
                    at_step: f.at_step,
                    injected: inj.is_some(),
                    injected_step: *inj,
                })
                .collect(),
        })
    }
}

/// Whether command `k` of a batch taken from the queue at once is preempted: a stroke with a hold
/// after it in the batch is not executed (the hold cancels the stroke still in flight).
fn preempted_by_hold(modes: &[u32], k: usize) -> bool {
    let hold = CommandMode::Hold as u32;
    modes.get(k).is_some_and(|&m| m != hold)
        && modes.get(k + 1..).is_some_and(|rest| rest.contains(&hold))
}

fn usage() -> String {
    "usage: vlpr-twin [--config twin.toml] [--anatomy A] [--target all|NAME] [--trials N] [--seed S] \
[--namespace NS] [--rate-hz R] [--latency-ms L] [--faults FILE.toml|random:SEED[:COUNT]] [--skip N]"
        .into()
}

/// The twin's command line (the `vlpr-twin` binary): prints one JSON line per episode, then a
/// summary line.
pub fn cli_main(args: Vec<String>) -> anyhow::Result<()> {
    let mut cfg = TwinConfig::default();
    let mut overrides: Vec<(String, String)> = Vec::new();
    let mut faults = FaultPlan::None;
    let mut skip = 0usize;
    let mut it = args.into_iter();
    while let Some(a) = it.next() {
        let mut val = || {
            it.next()
                .ok_or_else(|| anyhow::anyhow!("{a} needs a value\n{}", usage()))
        };
        match a.as_str() {
            "--config" => cfg = TwinConfig::from_file(val()?)?,
            "--anatomy" | "--target" | "--trials" | "--seed" | "--namespace" | "--rate-hz"
            | "--latency-ms" => overrides.push((a.clone(), val()?)),
            "--faults" => faults = FaultPlan::parse(&val()?)?,
            "--skip" => skip = val()?.parse()?,
            "-h" | "--help" => {
                println!("{}", usage());
                return Ok(());
            }
            other => anyhow::bail!("unknown argument {other:?}\n{}", usage()),
        }
    }
    for (k, v) in overrides {
        match k.as_str() {
            "--anatomy" => cfg.anatomy = v,
            "--target" => cfg.target = v,
            "--trials" => cfg.trials = v.parse()?,
            "--seed" => cfg.seed = v.parse()?,
            "--namespace" => cfg.namespace = v,
            "--rate-hz" => cfg.camera.rate_hz = v.parse()?,
            "--latency-ms" => cfg.camera.latency_ms = v.parse()?,
            _ => {}
        }
    }
    cfg.validate("<cli>")?;
    let mut twin = Twin::new(cfg)?;
    twin.set_faults(faults);
    twin.set_skip_episodes(skip);
    let summary = twin.run(|o| {
        if let Ok(s) = serde_json::to_string(o) {
            println!("{s}");
        }
    });
    match summary {
        Ok(s) => {
            println!("{s}");
            Ok(())
        }
        Err(TwinError::Ipc(IpcError::Terminated)) => Ok(()),
        Err(e) => Err(e.into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = r#"
anatomy = "carotid"
target = "all"
seed = 1
trials = 3
wire = "0.035"
[camera]
rate_hz = 15.0
latency_ms = 40.0
noise_sigma = 5.0
[gap]
wire_stiffness_scale = 1.3
friction_scale = 1.5
tip_angle_deg = 40.0
vessel_radius_scale = 0.9
[render]
vessel_contrast = 0.3
distractor_count = 6
[robot]
travel_mm = 10.0
grip_force_limit_n = 0.5
slip_fraction = 0.5
"#;

    #[test]
    fn the_documented_config_parses_and_applies_the_gap() {
        let cfg = TwinConfig::from_toml_str(EXAMPLE, "example").unwrap();
        assert_eq!(cfg.wire, Some(WirePreset::Wire035));
        let sim = cfg.sim_config().unwrap();
        let nominal = SimConfig::default();
        assert!((sim.wire_035.shaft_ei_nmm2 - 1.3 * nominal.wire_035.shaft_ei_nmm2).abs() < 1e-9);
        assert!((sim.wire_035.friction - 1.5 * nominal.wire_035.friction).abs() < 1e-12);
        assert_eq!(sim.wire_035.preshape_angle_deg, 40.0);
        assert_eq!(cfg.render_config().noise_sigma, 5.0);
        let a = vlpr_sim::anatomy::generate(vlpr_sim::anatomy::AnatomyKind::Carotid, None);
        let g = gap_anatomy(&a, &cfg.gap);
        assert!((g.branches[0].radii_mm[0] - 0.9 * a.branches[0].radii_mm[0]).abs() < 1e-12);
        // The serialised config (what deploy writes for the twin) reads back identically.
        let text = toml::to_string(&cfg).unwrap();
        assert_eq!(TwinConfig::from_toml_str(&text, "rt").unwrap(), cfg);
    }

    #[test]
    fn bad_configs_are_errors_naming_the_key() {
        let e = TwinConfig::from_toml_str("[gap]\nfriction_scal = 2.0\n", "x").unwrap_err();
        assert!(e.to_string().contains("friction_scal"), "{e}");
        let e = TwinConfig::from_toml_str("[robot]\nslip_fraction = 2.0\n", "x").unwrap_err();
        assert!(e.to_string().contains("slip_fraction"), "{e}");
        let e = TwinConfig::from_toml_str("[camera]\nrate_hz = -1.0\n", "x").unwrap_err();
        assert!(e.to_string().contains("rate_hz"), "{e}");
        let e = TwinConfig::from_toml_str("[gap]\ntip_angle_scale = 0.0\n", "x").unwrap_err();
        assert!(e.to_string().contains("tip_angle_scale"), "{e}");
        let e = TwinConfig::from_toml_str("[gap]\ntip_length_scale = nan\n", "x").unwrap_err();
        assert!(e.to_string().contains("tip_length_scale"), "{e}");
    }

    #[test]
    fn tip_scales_keep_each_presets_own_shape() {
        let cfg = TwinConfig::from_toml_str(
            "[gap]\ntip_angle_scale = 0.8\ntip_length_scale = 1.5\n",
            "x",
        )
        .unwrap();
        let (sim, nominal) = (cfg.sim_config().unwrap(), SimConfig::default());
        for (w, n) in [
            (&sim.wire_014, &nominal.wire_014),
            (&sim.wire_035, &nominal.wire_035),
        ] {
            assert!((w.preshape_angle_deg - 0.8 * n.preshape_angle_deg).abs() < 1e-12);
            assert!((w.preshape_length_mm - 1.5 * n.preshape_length_mm).abs() < 1e-12);
        }
        assert_ne!(
            sim.wire_014.preshape_angle_deg,
            sim.wire_035.preshape_angle_deg
        );
        // The shipped Table I twin uses the relative form.
        let shipped =
            TwinConfig::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/twin-gap.toml")).unwrap();
        assert_eq!(shipped.gap.tip_angle_deg, None);
        assert!(shipped.gap.tip_angle_scale < 1.0);
    }

    #[test]
    fn a_hold_preempts_the_strokes_queued_before_it() {
        let (h, st) = (CommandMode::Hold as u32, CommandMode::Strokes as u32);
        let batch = [st, st, h, st];
        let pre: Vec<bool> = (0..batch.len())
            .map(|k| preempted_by_hold(&batch, k))
            .collect();
        assert_eq!(pre, vec![true, true, false, false]);
        assert!(!preempted_by_hold(&[st], 0));
        assert!(!preempted_by_hold(&[], 0));
    }
}
