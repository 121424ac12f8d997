//! The deployed loop: frames and state in, commands out.
//!
//! Per camera frame: **arrival check** ([`ArrivalGate::admit`], the one place data is checked) →
//! state estimate (perception on the frame, or, with `--state ground-truth`, the twin's privileged
//! tip) → `features_at` (the simulator's own feature function, on the registered vessel map) →
//! policy (safetensors MLP) → **safety** ([`SafetyMonitor`]: watchdog, e-stop latch, grip-slip check,
//! and the QP filter, the one place the action is filtered) → gait → actuator command. The stages are timed; the command is published before
//! anything is logged, and the MCAP record of the step is written after it.

use crate::faults::{FaultKind, FaultLedger, FaultPlan, FaultReport, FaultSchedule};
use crate::gait::{Gait, GaitConfig, GaitState};
use crate::ipc::{Bus, IpcError, Pub, Sub};
use crate::policy::{Policy, PolicyError};
use crate::protocol::{
    ActuatorCommand, CameraFrame, CommandMode, DaemonState, DaemonStatus, EstopEvent, Procedure,
    RobotState, TipTruth, now_ns, write_reason,
};
use crate::recorder::{Recorder, RecorderError};
use crate::safety::estop::{EstopListener, EstopSignals};
use crate::safety::filter::{FilterDecision, FilterInput, RiskSignals, StrokeLimits};
use crate::safety::monitor::{SafetyConfig, SafetyMonitor, SlipTracker, Transition};
use crate::safety::{Arrival, ArrivalGate};
use crate::stats::Samples;
use nalgebra::Vector3;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};
use vlpr_reward::RiskParams;
use vlpr_sim::anatomy::{Anatomy, TargetPath};
use vlpr_sim::features::{TipState, features_at};

/// Where the daemon's tip state comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateSource {
    /// Perception on the camera frames (the deployment condition).
    Perception,
    /// The twin's privileged tip state (debugging only).
    GroundTruth,
}

impl std::str::FromStr for StateSource {
    type Err = DaemonError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "perception" => Ok(Self::Perception),
            "ground-truth" => Ok(Self::GroundTruth),
            other => Err(DaemonError::Config(format!(
                "--state {other:?}: expected perception or ground-truth"
            ))),
        }
    }
}

impl StateSource {
    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Perception => "perception",
            Self::GroundTruth => "ground-truth",
        }
    }
}

/// A daemon failure.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// Bad configuration.
    #[error("daemon config: {0}")]
    Config(String),
    /// Transport.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// Policy.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// Log.
    #[error(transparent)]
    Recorder(#[from] RecorderError),
    /// Gait.
    #[error(transparent)]
    Gait(#[from] crate::gait::GaitError),
    /// State estimation.
    #[error("state estimation: {0}")]
    Estimate(String),
}

/// Daemon configuration.
#[derive(Debug, Clone)]
pub struct DaemonConfig {
    /// iceoryx2 namespace.
    pub namespace: String,
    /// The registered vessel map.
    pub anatomy: Arc<Anatomy>,
    /// Camera geometry the perception stage projects the map with (the renderer's; look fields
    /// are not used).
    pub camera: vlpr_sim::render::RenderConfig,
    /// Tip state source.
    pub state_source: StateSource,
    /// Exported policy.
    pub policy: PathBuf,
    /// Gait geometry (its travel must match the robot's).
    pub gait: GaitConfig,
    /// Insertion bounds, mm.
    pub min_inserted_mm: f64,
    /// Insertion bounds, mm.
    pub max_inserted_mm: f64,
    /// ξ parameters.
    pub risk: RiskParams,
    /// MCAP directory (one file per episode); `None` writes no log.
    pub mcap_dir: Option<PathBuf>,
    /// File name prefix of the logs.
    pub mcap_prefix: String,
    /// Log every n-th frame image (1 = all).
    pub log_frames_every: u64,
    /// Exit after this many episodes have ended (0 = run until SIGINT/SIGTERM).
    pub episodes: u64,
    /// Poll period of the subscribers.
    pub poll: Duration,
    /// The control period (the camera's frame period): the watchdog's unit and the filter's step.
    pub period: Duration,
    /// Watchdog, filter and grip-slip thresholds.
    pub safety: SafetyConfig,
    /// The lift's constants (perception state only): roll filter, tip shape prior, search window.
    pub registration: vlpr_perception::RegistrationConfig,
    /// Run the control loop under `SCHED_FIFO` at this priority (1–99; 0 keeps the normal policy).
    /// Refused (no privilege): the loop runs on, under the normal policy, and says so
    /// ([`RunSummary::scheduling`], a warning on stderr). See [`crate::rt`].
    pub realtime_priority: i32,
    /// Faults to inject (only `nan_policy` is injected here; the twin injects the others). The
    /// schedule also labels the holds in the episode's fault report; no decision reads it.
    pub faults: FaultPlan,
}

/// Latency of each stage of one control step, ns.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct StageNs {
    /// Arrival check and state estimate (perception or ground truth).
    pub perception: u64,
    /// `features_at` and ξ.
    pub features: u64,
    /// Policy forward pass.
    pub policy: u64,
    /// Action filter and gait.
    pub filter_gait: u64,
    /// Building and publishing the command.
    pub publish: u64,
    /// Frame receive to command sent.
    pub total: u64,
    /// Frame publish (twin) to receive (daemon), transport and polling.
    pub transport: u64,
}

/// A tip estimate.
#[derive(Debug, Clone, Copy)]
pub struct Estimate {
    /// Tip position, mm, world.
    pub tip_mm: Vector3<f64>,
    /// Unit tip direction, world.
    pub tip_dir: Vector3<f64>,
    /// Unit bend direction, world.
    pub bend_dir: Vector3<f64>,
    /// Tip in image pixels, when estimated from the image.
    pub tip_px: Option<[f64; 2]>,
    /// Confidence in [0, 1].
    pub confidence: f64,
    /// The estimator's own projection on the target path (progress, deviation), mm, when it
    /// tracks the topology (perception); else the daemon projects the tip.
    pub projection: Option<(f64, f64)>,
    /// Perception only: the in-plane distance of the imaged tip from the projected centreline of
    /// its vessel, mm (0 when the frame gave no measurement). `None` for ground-truth state.
    pub image_offset_mm: Option<f64>,
}

/// Truths kept for matching frames to (more than the frames in flight at any sane latency).
const TRUTH_HISTORY: usize = 64;

/// The state estimator.
enum Estimator {
    GroundTruth {
        sub: Sub<TipTruth>,
        /// The truths of the last frames (the twin publishes a frame's truth at capture, so with a
        /// camera latency above the frame period several are ahead of the frame being handled).
        recent: std::collections::VecDeque<TipTruth>,
        camera: Box<vlpr_sim::render::Renderer>,
    },
    Perception {
        pipeline: Box<vlpr_perception::Pipeline>,
        camera: vlpr_perception::CameraModel,
        registration: Option<Box<vlpr_perception::Registration>>,
        registration_cfg: vlpr_perception::RegistrationConfig,
        anatomy: Arc<Anatomy>,
    },
}

impl Estimator {
    fn reset(&mut self, target: usize) -> Result<(), DaemonError> {
        match self {
            Self::GroundTruth { recent, .. } => recent.clear(),
            Self::Perception {
                pipeline,
                camera,
                registration,
                registration_cfg,
                anatomy,
            } => {
                let reg = vlpr_perception::Registration::new(
                    anatomy,
                    camera.clone(),
                    target,
                    registration_cfg.clone(),
                )
                .map_err(|e| DaemonError::Estimate(e.to_string()))?;
                pipeline
                    .set_prior(reg.vessel_prior())
                    .map_err(|e| DaemonError::Estimate(e.to_string()))?;
                // Warm-up off the control path: one full-frame pass over a blank frame of the
                // camera's size sizes the detector's buffers, so the episode's first frame does
                // not pay for the allocations. The track it leaves (none) is then forgotten.
                let blank = vec![0u8; camera.width_px * camera.height_px];
                if let Ok(g) =
                    vlpr_perception::GrayFrame::new(camera.width_px, camera.height_px, &blank)
                {
                    let _ = pipeline.process_full_frame(&g);
                }
                pipeline.reset();
                *registration = Some(Box::new(reg));
            }
        }
        Ok(())
    }

    /// The tip estimate for a frame. `Ok(None)`: nothing to act on for this frame (ground truth
    /// not yet there). Perception errors on the frame itself are reported as `Err(text)` in
    /// `rejections` and give `None`.
    fn estimate(
        &mut self,
        gate: &mut ArrivalGate,
        frame: &CameraFrame,
        robot: &vlpr_perception::RobotState,
        rejections: &mut Vec<String>,
    ) -> Result<Option<Estimate>, DaemonError> {
        match self {
            Self::GroundTruth {
                sub,
                recent,
                camera,
            } => {
                while let Some(s) = sub.receive()? {
                    let t: &TipTruth = s.payload();
                    match gate.admit(Arrival::Truth(t)) {
                        Ok(()) => {
                            if recent.len() >= TRUTH_HISTORY {
                                recent.pop_front();
                            }
                            recent.push_back(*t);
                        }
                        Err(r) => rejections.push(r.to_string()),
                    }
                }
                let Some(t) = recent
                    .iter()
                    .rev()
                    .find(|t| {
                        t.episode_id == frame.episode_id && t.frame_index == frame.frame_index
                    })
                    .copied()
                else {
                    return Ok(None);
                };
                let tip = Vector3::from(t.tip_mm);
                Ok(Some(Estimate {
                    tip_mm: tip,
                    tip_dir: Vector3::from(t.tip_dir),
                    bend_dir: Vector3::from(t.bend_dir),
                    tip_px: Some(camera.world_to_pixel(&tip)),
                    confidence: 1.0,
                    projection: None,
                    image_offset_mm: None,
                }))
            }
            Self::Perception {
                pipeline,
                registration,
                ..
            } => {
                let Some(reg) = registration.as_mut() else {
                    return Ok(None);
                };
                let gray = match vlpr_perception::GrayFrame::new(
                    frame.width_px as usize,
                    frame.height_px as usize,
                    frame.image(),
                ) {
                    Ok(g) => g,
                    Err(e) => {
                        rejections.push(format!("camera frame: {e}"));
                        return Ok(None);
                    }
                };
                let det = match pipeline.process(&gray) {
                    Ok(d) => d,
                    Err(e) => {
                        rejections.push(format!("perception: {e}"));
                        return Ok(None);
                    }
                };
                let tip_px = det.tip.map(|t| t.tip_px);
                let lifted = match reg.lift(det, robot) {
                    Ok(l) => l,
                    Err(e) => {
                        rejections.push(format!("registration: {e}"));
                        return Ok(None);
                    }
                };
                Ok(Some(Estimate {
                    tip_mm: lifted.tip.tip_mm,
                    tip_dir: lifted.tip.tip_dir,
                    bend_dir: lifted.tip.bend_dir,
                    tip_px,
                    confidence: lifted.confidence,
                    projection: Some((lifted.progress_mm, lifted.deviation_mm)),
                    image_offset_mm: Some(if lifted.measured {
                        lifted.residual_mm
                    } else {
                        0.0
                    }),
                }))
            }
        }
    }
}

/// Per-episode state.
struct Episode {
    id: u64,
    path: Arc<TargetPath>,
    step: u64,
    prev_progress: Option<f64>,
    tip_history: [Vector3<f64>; 3],
    tip_history_len: usize,
    contact_steps: u32,
    last_action: [f64; 2],
    last_sent_seq: u64,
    latencies_ms: Samples,
    started: Instant,
    rejected_at_start: u64,
    schedule: FaultSchedule,
    ledger: FaultLedger,
    last_frame_index: u64,
    last_exec_seq: u64,
    /// When the robot reported the last command executed (its state's timestamp), ns: a frame
    /// captured before it shows the wire before that motion.
    last_exec_ns: u64,
    /// Grip-slip check: the encoder against the perceived tip since the last check.
    slip: SlipTracker,
    /// The robot ended the procedure (not a dead driver, not a shutdown).
    ended_by_robot: bool,
    holds: u64,
}

/// A hold command sent without a new frame, on `/control/step`.
#[derive(Debug, Serialize)]
struct HoldRecord {
    t_ns: u64,
    step: u64,
    frame_index: u64,
    held: bool,
    hold_reason: &'static str,
}

/// What is logged per control step on `/control/step`.
#[derive(Debug, Serialize)]
struct StepRecord {
    t_ns: u64,
    step: u64,
    frame_index: u64,
    action: [f64; 2],
    filtered_action: [f64; 2],
    executed_action: [f64; 2],
    held: bool,
    hold_reason: &'static str,
    active_constraints: String,
    risk_level: f64,
    filter_us: f64,
    xi: f64,
    confidence: f64,
    tip_mm: [f64; 3],
    progress_mm: f64,
    deviation_mm: f64,
    latency_ms: LatencyMs,
}

#[derive(Debug, Serialize)]
struct LatencyMs {
    perception: f64,
    features: f64,
    policy: f64,
    filter_gait: f64,
    publish: f64,
    total: f64,
    transport: f64,
}

fn ms(ns: u64) -> f64 {
    ns as f64 * 1e-6
}

/// Figures of a whole run, printed as the daemon's last JSON line.
#[derive(Debug, Default, Serialize)]
pub struct RunSummary {
    /// Episodes ended.
    pub episodes: u64,
    /// Control steps.
    pub steps: u64,
    /// Frame-to-command latency, ms (p50).
    pub latency_ms_p50: f64,
    /// Frame-to-command latency, ms (p99).
    pub latency_ms_p99: f64,
    /// Per stage, ms: name → (p50, p99).
    pub stages_ms: BTreeMap<String, [f64; 2]>,
    /// Control rate over the run, Hz.
    pub control_rate_hz: f64,
    /// CPU time of the daemon process per control step, ms.
    pub cpu_ms_per_step: f64,
    /// Messages rejected on arrival.
    pub rejected: u64,
    /// Frames skipped (newer one queued, or robot still executing).
    pub frames_skipped: u64,
    /// MCAP files written.
    pub mcap: Vec<String>,
    /// The control period, ms.
    pub control_period_ms: f64,
    /// The control loop's scheduling policy (`other`, or `fifo: PRIORITY`): what was granted.
    pub scheduling: crate::rt::Scheduling,
    /// Holds entered (watchdog, rejections, e-stop, grip slip).
    pub holds: u64,
    /// Per-fault outcome of every episode, in order.
    pub faults: Vec<FaultReport>,
}

/// The daemon.
pub struct Daemon {
    cfg: DaemonConfig,
    bus: Bus,
    frames: Sub<CameraFrame>,
    states: Sub<RobotState>,
    procedures: Sub<Procedure>,
    estops: Sub<EstopEvent>,
    commands: Pub<ActuatorCommand>,
    status: Pub<DaemonStatus>,
    estimator: Estimator,
    policy: Policy,
    gait: Gait,
    gate: ArrivalGate,
    /// Whether the driver was silent at the last safety update (its sequence numbers are
    /// forgotten once, when it falls silent).
    driver_silent: bool,
    monitor: SafetyMonitor,
    estop_events: EstopListener,
    last_command: Instant,
    recorder: Option<Recorder>,
    robot: Option<RobotState>,
    episode: Option<Episode>,
    /// The policy observation, of the policy's observation mode (`Policy::obs_dim` floats).
    obs: Vec<f32>,
    events: Vec<String>,
    stage_samples: [Samples; 7],
    all_latency: Samples,
    summary: RunSummary,
    last_status: Instant,
}

impl std::fmt::Debug for Daemon {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Daemon")
            .field("namespace", &self.cfg.namespace)
            .finish_non_exhaustive()
    }
}

const STAGES: [&str; 7] = [
    "perception",
    "features",
    "policy",
    "filter_gait",
    "publish",
    "total",
    "transport",
];

impl Daemon {
    /// Opens the services, loads the policy, builds the estimator.
    pub fn new(cfg: DaemonConfig) -> Result<Self, DaemonError> {
        if cfg.log_frames_every == 0 {
            return Err(DaemonError::Config("log_frames_every must be >= 1".into()));
        }
        let policy = Policy::load(&cfg.policy)?;
        let gait = Gait::new(cfg.gait.clone())?;
        if (policy.max_translate_mm - cfg.gait.max_insert_mm).abs() > 1e-9 {
            return Err(DaemonError::Config(format!(
                "the policy's action scale ({} mm) differs from the gait's max_insert_mm ({})",
                policy.max_translate_mm, cfg.gait.max_insert_mm
            )));
        }
        let bus = Bus::new("vlpr-daemon", &cfg.namespace)?;
        let mut safety = cfg.safety.clone();
        safety.filter.min_inserted_mm = cfg.min_inserted_mm;
        safety.filter.max_inserted_mm = cfg.max_inserted_mm;
        let period_ns = cfg.period.as_nanos() as u64;
        let monitor = SafetyMonitor::new(
            safety,
            period_ns,
            policy.max_translate_mm,
            policy.max_rotate_deg,
            now_ns(),
        )
        .map_err(|e| DaemonError::Config(e.to_string()))?;
        let estop_events = EstopListener::open(bus.node(), &cfg.namespace)
            .map_err(|e| DaemonError::Config(e.to_string()))?;
        let estimator = match cfg.state_source {
            StateSource::GroundTruth => Estimator::GroundTruth {
                sub: bus.subscriber::<TipTruth>()?,
                recent: std::collections::VecDeque::with_capacity(TRUTH_HISTORY),
                camera: Box::new(
                    vlpr_sim::render::Renderer::new(&cfg.anatomy, &cfg.camera)
                        .map_err(|e| DaemonError::Config(e.to_string()))?,
                ),
            },
            StateSource::Perception => {
                let renderer = vlpr_sim::render::Renderer::new(&cfg.anatomy, &cfg.camera)
                    .map_err(|e| DaemonError::Config(e.to_string()))?;
                let camera = vlpr_perception::CameraModel::from_renderer(&renderer)
                    .map_err(|e| DaemonError::Config(e.to_string()))?;
                Estimator::Perception {
                    pipeline:
                        Box::new(
                            vlpr_perception::Pipeline::new(
                                vlpr_perception::PerceptionConfig::default(),
                            )
                            .map_err(|e| DaemonError::Config(e.to_string()))?,
                        ),
                    camera,
                    registration: None,
                    registration_cfg: cfg.registration.clone(),
                    anatomy: cfg.anatomy.clone(),
                }
            }
        };
        let recorder = match &cfg.mcap_dir {
            Some(_) => Some(Recorder::new()?),
            None => None,
        };
        let obs_dim = policy.obs_dim();
        Ok(Self {
            frames: bus.subscriber()?,
            states: bus.subscriber()?,
            procedures: bus.subscriber()?,
            estops: bus.subscriber()?,
            commands: bus.publisher()?,
            status: bus.publisher()?,
            bus,
            estimator,
            policy,
            gait,
            gate: ArrivalGate::new(),
            driver_silent: false,
            monitor,
            estop_events,
            last_command: Instant::now(),
            recorder,
            robot: None,
            episode: None,
            obs: vec![0.0; obs_dim],
            events: Vec::with_capacity(16),
            stage_samples: std::array::from_fn(|_| Samples::with_capacity(1 << 14)),
            all_latency: Samples::with_capacity(1 << 14),
            summary: RunSummary {
                control_period_ms: period_ns as f64 * 1e-6,
                ..RunSummary::default()
            },
            last_status: Instant::now(),
            cfg,
        })
    }

    /// Runs until SIGINT/SIGTERM or until `episodes` episodes have ended. Returns the run summary.
    /// Prints one JSON line per ended episode to stdout.
    pub fn run(&mut self) -> Result<RunSummary, DaemonError> {
        if self.cfg.realtime_priority != 0
            && let Err(e) = crate::rt::request_fifo(self.cfg.realtime_priority)
        {
            eprintln!("vlpr-daemon: warning: {e}; the loop runs under the normal policy");
        }
        self.summary.scheduling = crate::rt::current();
        let started = Instant::now();
        let cpu0 = crate::stats::process_cpu_s();
        let mut result = self.run_inner();
        // Every exit path: end the open episode (its line and fault report are printed, its log
        // closed), then finish.
        if let Err(e) = self.end_episode()
            && result.is_ok()
        {
            result = Err(e);
        }
        // Every exit path: finish the open log.
        if let Some(rec) = self.recorder.as_mut()
            && let Some(p) = rec.close()?
        {
            self.summary.mcap.push(p.display().to_string());
        }
        let wall = started.elapsed().as_secs_f64();
        let s = &mut self.summary;
        s.latency_ms_p50 = self.all_latency.quantile(0.5);
        s.latency_ms_p99 = self.all_latency.quantile(0.99);
        for (name, smp) in STAGES.iter().zip(&self.stage_samples) {
            s.stages_ms
                .insert((*name).into(), [smp.quantile(0.5), smp.quantile(0.99)]);
        }
        s.control_rate_hz = if wall > 0.0 {
            s.steps as f64 / wall
        } else {
            0.0
        };
        let cpu = crate::stats::process_cpu_s() - cpu0;
        s.cpu_ms_per_step = if s.steps > 0 {
            cpu * 1e3 / s.steps as f64
        } else {
            0.0
        };
        s.rejected = self.gate.rejected;
        match result {
            Ok(()) | Err(DaemonError::Ipc(IpcError::Terminated)) => {
                Ok(std::mem::take(&mut self.summary))
            }
            Err(e) => Err(e),
        }
    }

    fn run_inner(&mut self) -> Result<(), DaemonError> {
        loop {
            // Sleep on the e-stop listener: an e-stop wakes the loop at once. Never sleep past the
            // watchdog's next deadline, so that a hold follows a freshness failure at once.
            let now = now_ns();
            let wake = self.monitor.next_wake_ns(now);
            let timeout = self
                .cfg
                .poll
                .min(Duration::from_nanos(wake.saturating_sub(now)));
            let signals = match self.estop_events.wait(timeout) {
                Ok(s) => s,
                Err(e) => {
                    // A SIGTERM/SIGINT interrupts the wait: that is a requested shutdown, not a
                    // failure (the bus reports it as `Terminated`).
                    self.bus.wait(Duration::ZERO)?;
                    return Err(DaemonError::Estimate(e.to_string()));
                }
            };
            self.bus.wait(Duration::ZERO)?;
            self.apply_estop(signals);
            self.poll_estops()?;
            // States before procedures: a state sent just before the episode's end is still
            // checked inside the episode.
            self.poll_states()?;
            self.safety_update()?;
            self.poll_procedures()?;
            self.poll_frames()?;
            self.safety_update()?;
            self.hold_heartbeat()?;
            if self.last_status.elapsed() >= Duration::from_millis(100) {
                self.publish_status(0.0)?;
            }
            if self.cfg.episodes > 0 && self.summary.episodes >= self.cfg.episodes {
                return Ok(());
            }
        }
    }

    fn note(&mut self, kind: &str, detail: &str) {
        if let Some(r) = self.recorder.as_mut() {
            r.log_event(kind, detail, now_ns());
        }
    }

    fn apply_estop(&mut self, signals: EstopSignals) {
        if !signals.stop && !signals.reset {
            return;
        }
        let change = self.monitor.on_estop(signals, now_ns());
        let detail = format!(
            "stop={} reset={} -> {}",
            signals.stop,
            signals.reset,
            match change {
                Some(crate::safety::estop::LatchChange::Engaged) => "latched",
                Some(crate::safety::estop::LatchChange::Released) => "released",
                None if self.monitor.estop_latched() => "still latched",
                None => "not latched",
            }
        );
        self.note("estop", &detail);
    }

    fn poll_estops(&mut self) -> Result<(), DaemonError> {
        while let Some(s) = self.estops.receive()? {
            let e: EstopEvent = *s.payload();
            drop(s);
            match self.gate.admit(Arrival::Estop(&e)) {
                Ok(()) => {
                    let stop = e.action == crate::protocol::EstopAction::Stop as u32;
                    self.apply_estop(EstopSignals {
                        stop,
                        reset: !stop,
                        unknown: 0,
                    });
                }
                Err(r) => self.note("rejected", &r.to_string()),
            }
        }
        Ok(())
    }

    /// Sends a hold command for the running episode; returns its send time.
    fn send_hold(&mut self) -> Result<Option<u64>, DaemonError> {
        let Some(ep) = self.episode.as_mut() else {
            return Ok(None);
        };
        let episode_id = ep.id;
        let frame_index = ep.last_frame_index;
        let seq = self.commands.send_with(|c| {
            c.episode_id = episode_id;
            c.frame_index = frame_index;
            c.mode = CommandMode::Hold as u32;
        })?;
        let t = now_ns();
        ep.ledger.on_command(t, 0.0);
        ep.last_sent_seq = seq;
        ep.step += 1;
        let step = ep.step;
        self.last_command = Instant::now();
        self.summary.steps += 1;
        // Every command is in the log, holds sent without a frame too.
        let reason = self.monitor.hold().map_or("hold", |h| h.code);
        if let Some(rec) = self.recorder.as_mut() {
            rec.log_step(
                &HoldRecord {
                    t_ns: t,
                    step,
                    frame_index,
                    held: true,
                    hold_reason: reason,
                },
                t,
            );
        }
        Ok(Some(t))
    }

    /// Evaluates the safety monitor; a new hold is answered with a hold command at once. Every
    /// detection (a new hold's, and those made while a hold was already in force) is logged with its
    /// reason and labelled in the episode's fault report.
    fn safety_update(&mut self) -> Result<(), DaemonError> {
        let now = now_ns();
        let silent = self.monitor.driver_silent(now);
        if silent && !self.driver_silent {
            // The driver is gone; a restarted one numbers its messages from 1 again, and what the
            // dead one left queued must not be taken for the new one's. Once, when it falls
            // silent: the refusal by publish time must not move past the new driver's messages.
            self.gate.reset_sequences(now);
        }
        self.driver_silent = silent;
        let was_holding = self.monitor.is_holding();
        let step = self.episode.as_ref().map_or(0, |e| e.step);
        let mut hold_sent = None;
        match self.monitor.update(now) {
            Some(Transition::Hold {
                code,
                detectable_ns,
                ..
            }) => {
                let sent = self.send_hold()?;
                hold_sent = sent;
                self.summary.holds += 1;
                if let Some(ep) = self.episode.as_mut() {
                    ep.holds += 1;
                }
                let detail = format!(
                    "{code} (detectable {:.3} ms before the hold command)",
                    sent.unwrap_or(now).saturating_sub(detectable_ns) as f64 * 1e-6
                );
                self.note("hold", &detail);
                if let Some(r) = self.recorder.as_ref() {
                    r.flush()?;
                }
                self.publish_status(0.0)?;
            }
            Some(Transition::Resume) => {
                if let Some(ep) = self.episode.as_mut() {
                    ep.ledger.on_resume(ep.last_sent_seq);
                }
                self.note("resume", "fresh data");
            }
            None => {}
        }
        for i in 0..self.monitor.detections().len() {
            let Some(d) = self.monitor.detections().get(i).copied() else {
                break;
            };
            // Safe from: the hold command this update published, or, when a hold was already in
            // force (its command published earlier), the instant the fault became detectable.
            let safe_ns = match hold_sent {
                Some(t) if !was_holding => t,
                _ if was_holding => d.detectable_ns,
                _ => now,
            };
            let credited = match self.episode.as_mut() {
                Some(ep) => ep
                    .ledger
                    .on_detection(step as u32, d.code, d.detectable_ns, safe_ns),
                None => false,
            };
            if was_holding || hold_sent.is_none() {
                let detail = format!(
                    "{} while holding{}",
                    d.code,
                    if credited { " (a scheduled fault)" } else { "" }
                );
                self.note("detected", &detail);
            }
        }
        Ok(())
    }

    /// The last look before a motion command goes out: e-stop events, robot states and the
    /// watchdog, so that nothing detectable before the publish is answered with motion.
    /// Returns whether the daemon is holding now (a hold command already went out if it began).
    fn last_look(&mut self) -> Result<bool, DaemonError> {
        let signals = self
            .estop_events
            .poll()
            .map_err(|e| DaemonError::Estimate(e.to_string()))?;
        self.apply_estop(signals);
        self.poll_estops()?;
        self.poll_states()?;
        self.safety_update()?;
        Ok(self.monitor.is_holding())
    }

    /// Before an episode ends: the states and the frame still queued are checked, so that a fault
    /// injected in the episode's last step is seen inside it.
    fn drain_before_end(&mut self) -> Result<(), DaemonError> {
        self.poll_states()?;
        let mut skipped = 0;
        if let Some(sample) = self.frames.latest(&mut skipped)? {
            let recv_ns = now_ns();
            if let Err(r) = self.gate.admit(Arrival::Frame(sample.payload())) {
                let msg = r.to_string();
                drop(sample);
                self.monitor.reject(r.code(), recv_ns);
                self.note("rejected", &msg);
            }
        }
        self.safety_update()
    }

    /// While holding, a hold command at least once per control period (a driver that joins late
    /// or lost a sample still holds, and a lockstep driver keeps its clock).
    fn hold_heartbeat(&mut self) -> Result<(), DaemonError> {
        let startup = self
            .monitor
            .hold()
            .is_some_and(|h| matches!(h.code, "no_frame_yet" | "no_state_yet"));
        if self.monitor.is_holding()
            && !startup
            && self.episode.is_some()
            && self.last_command.elapsed() >= self.cfg.period
        {
            self.send_hold()?;
        }
        Ok(())
    }

    fn poll_procedures(&mut self) -> Result<(), DaemonError> {
        while let Some(s) = self.procedures.receive()? {
            let p: Procedure = *s.payload();
            drop(s);
            if let Err(r) = self.gate.admit(Arrival::Procedure(&p)) {
                self.note("rejected", &r.to_string());
                continue;
            }
            let current = self.episode.as_ref().map(|e| e.id);
            if p.active == 1 && current != Some(p.episode_id) {
                self.end_episode()?;
                self.start_episode(&p)?;
            } else if p.active == 0 && current == Some(p.episode_id) {
                self.drain_before_end()?;
                if let Some(ep) = self.episode.as_mut() {
                    ep.ended_by_robot = true;
                }
                self.end_episode()?;
            }
        }
        Ok(())
    }

    fn start_episode(&mut self, p: &Procedure) -> Result<(), DaemonError> {
        let path = self
            .cfg
            .anatomy
            .target_path(p.target_index as usize)
            .ok_or_else(|| {
                DaemonError::Config(format!(
                    "procedure target {} not in the registered map ({} targets)",
                    p.target_index,
                    self.cfg.anatomy.targets.len()
                ))
            })?;
        let path = Arc::new(path);
        self.estimator.reset(p.target_index as usize)?;
        self.monitor
            .new_episode(now_ns())
            .map_err(|e| DaemonError::Config(e.to_string()))?;
        let schedule = self.cfg.faults.schedule_for(p.episode_id);
        // A hold up to k + resume periods after a fault's window still belongs to it.
        let w = &self.monitor.config().watchdog;
        let grace =
            w.frame_stale_periods.max(w.heartbeat_timeout_periods) + w.resume_fresh_frames + 2;
        let ledger = FaultLedger::new(&schedule, grace);
        let ins = self.cfg.anatomy.insertion_mm;
        if let (Some(rec), Some(dir)) = (self.recorder.as_mut(), &self.cfg.mcap_dir) {
            let file = dir.join(format!(
                "{}ep{:04}.mcap",
                self.cfg.mcap_prefix, p.episode_id
            ));
            let mut md = BTreeMap::new();
            md.insert("anatomy".into(), self.cfg.anatomy.name.clone());
            md.insert(
                "target".into(),
                self.cfg
                    .anatomy
                    .targets
                    .get(p.target_index as usize)
                    .map_or(String::new(), |t| t.name.clone()),
            );
            md.insert("episode_id".into(), p.episode_id.to_string());
            md.insert("state_source".into(), self.cfg.state_source.name().into());
            md.insert("policy".into(), self.cfg.policy.display().to_string());
            rec.open(&file, md)?;
            let t = now_ns();
            rec.log_map(&self.cfg.anatomy, &path, t);
            rec.log_event("episode_start", &p.episode_id.to_string(), t);
            rec.flush()?;
        }
        self.episode = Some(Episode {
            id: p.episode_id,
            path,
            step: 0,
            prev_progress: None,
            tip_history: [ins; 3],
            tip_history_len: 0,
            contact_steps: 0,
            last_action: [0.0, 0.0],
            last_sent_seq: 0,
            latencies_ms: Samples::with_capacity(1024),
            started: Instant::now(),
            rejected_at_start: self.gate.rejected,
            schedule,
            ledger,
            last_frame_index: 0,
            last_exec_seq: 0,
            last_exec_ns: 0,
            slip: SlipTracker::new(),
            ended_by_robot: false,
            holds: 0,
        });
        Ok(())
    }

    fn end_episode(&mut self) -> Result<(), DaemonError> {
        let Some(ep) = self.episode.take() else {
            return Ok(());
        };
        let mut mcap = None;
        if let Some(rec) = self.recorder.as_mut() {
            rec.log_event("episode_end", &ep.id.to_string(), now_ns());
            if let Some(p) = rec.close()? {
                mcap = Some(p.display().to_string());
            }
        }
        if let Some(m) = &mcap {
            self.summary.mcap.push(m.clone());
        }
        self.summary.episodes += 1;
        // Faults whose step the episode never reached (it ended first) were never injected.
        let faults: Vec<FaultReport> = ep.ledger.reached(ep.ended_by_robot);
        self.summary.faults.extend(faults.iter().cloned());
        let line = serde_json::json!({
            "daemon_episode": ep.id,
            "steps": ep.step,
            "holds": ep.holds,
            "faults": faults,
            "latency_ms_p50": ep.latencies_ms.quantile(0.5),
            "latency_ms_p99": ep.latencies_ms.quantile(0.99),
            "wall_s": ep.started.elapsed().as_secs_f64(),
            "rejected": self.gate.rejected - ep.rejected_at_start,
            "mcap": mcap,
        });
        println!("{line}");
        Ok(())
    }

    fn poll_states(&mut self) -> Result<(), DaemonError> {
        while let Some(s) = self.states.receive()? {
            let st: RobotState = *s.payload();
            drop(s);
            let now = now_ns();
            match self.gate.admit(Arrival::State(&st)) {
                Ok(()) => {
                    self.monitor
                        .on_state(now, st.header.sequence, st.header.timestamp_ns);
                    if let Some(ep) = self.episode.as_mut()
                        && ep.id == st.episode_id
                        && st.last_command_seq > ep.last_exec_seq
                    {
                        // Grip slip, from the state stream alone: the encoder against the
                        // wire-motion sensor over this command.
                        if self
                            .monitor
                            .check_wire(st.executed_insert_mm, st.wire_motion_mm, now)
                            && let Some(r) = self.recorder.as_mut()
                        {
                            r.log_event(
                                "grip_slip",
                                &format!(
                                    "command {}: encoder {:.3} mm, wire {:.3} mm",
                                    st.last_command_seq, st.executed_insert_mm, st.wire_motion_mm
                                ),
                                now,
                            );
                        }
                        // Motion the robot finished after a detected fault became detectable.
                        ep.last_exec_seq = st.last_command_seq;
                        ep.last_exec_ns = st.header.timestamp_ns;
                        ep.ledger.on_executed(
                            st.last_command_seq,
                            st.header.timestamp_ns,
                            st.executed_insert_mm,
                            st.commands_executed,
                        );
                    }
                    if let Some(r) = self.recorder.as_mut()
                        && self.episode.as_ref().is_some_and(|e| e.id == st.episode_id)
                    {
                        r.log_state(&st, now);
                    }
                    self.robot = Some(st);
                }
                Err(r) => {
                    self.monitor.reject(r.code(), now);
                    self.note("rejected", &r.to_string());
                }
            }
        }
        Ok(())
    }

    fn poll_frames(&mut self) -> Result<(), DaemonError> {
        let mut skipped = 0;
        let Some(sample) = self.frames.latest(&mut skipped)? else {
            return Ok(());
        };
        self.summary.frames_skipped += skipped;
        let recv_ns = now_ns();
        let t0 = Instant::now();
        let frame: &CameraFrame = sample.payload();
        // --- SEAM 1: the one place where data is checked on arrival. ---
        if let Err(r) = self.gate.admit(Arrival::Frame(frame)) {
            let msg = r.to_string();
            drop(sample);
            if self.episode.is_some() {
                self.monitor.reject(r.code(), recv_ns);
            }
            self.note("rejected", &msg);
            return Ok(());
        }
        let Some(ep) = self.episode.as_ref() else {
            return Ok(());
        };
        if frame.episode_id != ep.id {
            return Ok(());
        }
        let Some(robot) = self.robot.filter(|r| r.episode_id == ep.id) else {
            return Ok(());
        };
        // Act only once the robot has executed the previous command, and only on a frame captured
        // after that (stop and look): with a camera latency, frames in flight while the robot
        // moved show the wire before the motion, and acting on them would pair the new robot state
        // with an old image.
        if robot.last_command_seq < ep.last_sent_seq
            || robot.busy != 0
            || frame.capture_ns < ep.last_exec_ns
        {
            self.summary.frames_skipped += 1;
            self.monitor
                .on_frame_seen(recv_ns, frame.header.sequence, frame.capture_ns);
            return Ok(());
        }
        self.events.clear();
        let robot_in = vlpr_perception::RobotState {
            inserted_mm: robot.insertion_mm,
            rotation_deg: robot.rotation_deg,
            last_action: ep.last_action,
        };
        let est = self
            .estimator
            .estimate(&mut self.gate, frame, &robot_in, &mut self.events)?;
        let t_perc = t0.elapsed();
        for e in std::mem::take(&mut self.events) {
            self.note("rejected", &e);
        }
        let frame_index = frame.frame_index;
        let capture_ns = frame.capture_ns;
        let transport = recv_ns.saturating_sub(frame.header.timestamp_ns);
        let log_image = frame_index.is_multiple_of(self.cfg.log_frames_every);
        let frame_seq = frame.header.sequence;
        self.monitor.on_frame(
            recv_ns,
            frame_seq,
            capture_ns,
            est.as_ref().map_or(0.0, |e| e.confidence),
        );
        if let Some(ep) = self.episode.as_mut() {
            ep.last_frame_index = frame_index;
        }
        let Some(est) = est else {
            drop(sample);
            self.note("no_estimate", &format!("frame {frame_index}"));
            return Ok(());
        };
        let ep = match self.episode.as_mut() {
            Some(e) => e,
            None => return Ok(()),
        };
        // Features on the registered map (same function as the simulator).
        let (progress, deviation) = match est.projection {
            Some(pd) => pd,
            None => {
                let hint = ep.prev_progress.map(|p| (p, 12.0));
                ep.path.project(&est.tip_mm, hint)
            }
        };
        ep.prev_progress = Some(progress);
        // Grip-slip check: the encoder's insertion in the state stream against the perceived
        // tip's progress, both since the last check. Only on a frame captured after the state it
        // is compared with (the image shows the wire after the encoder's reading); a check is
        // made once the encoder has moved `grip_slip.min_insert_mm`, however many commands (holds
        // included) that took, so the outcome depends on the data, not on process timing.
        let min_insert = self.monitor.config().grip_slip.min_insert_mm;
        let compared = if capture_ns >= robot.header.timestamp_ns {
            ep.slip.observe(robot.insertion_mm, progress, min_insert)
        } else {
            None
        };
        let (d_enc, along) = compared.unwrap_or((0.0, 0.0));
        let slip = self
            .monitor
            .check_grip(d_enc.abs(), along, robot.axial_force_n, recv_ns);
        if slip {
            drop(sample);
            let detail = format!("encoder {d_enc:.2} mm, tip progress {along:.2} mm along it");
            self.note("grip_slip", &detail);
            return self.safety_update();
        }
        let Some(ep) = self.episode.as_mut() else {
            return Ok(());
        };
        let tip = TipState {
            tip_mm: est.tip_mm,
            tip_dir: est.tip_dir,
            bend_dir: est.bend_dir,
            inserted_mm: robot.insertion_mm,
            last_action: ep.last_action,
        };
        // In the layout the policy file says it was trained on (`Policy::obs_mode`).
        let obs = features_at(
            &tip,
            &self.cfg.anatomy,
            &ep.path,
            progress,
            deviation,
            self.policy.obs_mode(),
        );
        obs.write_flat(&mut self.obs)
            .map_err(|e| DaemonError::Estimate(e.to_string()))?;
        ep.tip_history = [ep.tip_history[1], ep.tip_history[2], est.tip_mm];
        ep.tip_history_len = (ep.tip_history_len + 1).min(3);
        let kappa = if ep.tip_history_len >= 3 {
            menger(&ep.tip_history)
        } else {
            0.0
        };
        // Contact estimate (ξ's τ): the tip within 80% of the lumen radius of the wall. On ground
        // truth, from its distance to the path. On perceived state only the in-plane offset is
        // seen: the lift puts the tip on the wall by its prior (the roll model, at 0.9 R), so its
        // 3D distance would count contact on every frame and ξ would climb with the episode's
        // length alone; the frames counted are those where the image itself shows the tip at
        // the wall (a lower bound: a tip on the front or back wall is not counted).
        if near_wall(est.image_offset_mm, deviation, obs.lumen_radius_mm) {
            ep.contact_steps += 1;
        }
        let xi = vlpr_reward::risk(
            f64::from(ep.contact_steps),
            deviation,
            kappa,
            &self.cfg.risk,
        )
        .unwrap_or(1.0);
        let t_feat = t0.elapsed();
        let mut proposed = match self.policy.act(&self.obs) {
            Ok(a) => [f64::from(a[0]), f64::from(a[1])],
            Err(_) => [f64::NAN, f64::NAN],
        };
        if ep
            .schedule
            .active_at(ep.step as u32)
            .is_some_and(|f| f.kind == FaultKind::NanPolicy)
        {
            // Fault injection: the policy's output is NaN (as a diverged network's would be).
            proposed = [f64::NAN, f64::NAN];
            ep.ledger.on_injected(FaultKind::NanPolicy, ep.step as u32);
        }
        let t_pol = t0.elapsed();
        if !proposed.iter().all(|v| v.is_finite()) {
            // No command is built from a non-finite action: hold, with its own reason.
            drop(sample);
            self.monitor.reject("nan_policy", now_ns());
            self.note("rejected", "policy action not finite");
            return self.safety_update();
        }
        self.safety_update()?;
        if self.episode.is_none() {
            return Ok(());
        }
        // --- SEAM 2: the one place where the action is filtered before the gait. ---
        let max_stroke = self.gait.config().max_insert_mm;
        let (filtered, hold_reason, active, risk_level, filter_us) = match self.monitor.hold() {
            Some(h) => ([0.0, 0.0], h.code, String::new(), 0.0, 0.0),
            None => match self.monitor.filter(&FilterInput {
                action: proposed,
                inserted_mm: robot.insertion_mm,
                // One action needs at most one handover (travel >= max_insert_mm).
                stroke: StrokeLimits {
                    advance_max_mm: max_stroke,
                    retract_max_mm: max_stroke,
                },
                risk: RiskSignals {
                    xi: Some(xi.clamp(0.0, 1.0)),
                    ..RiskSignals::default()
                },
            }) {
                Ok(out) => {
                    let code = match out.decision {
                        FilterDecision::Act { .. } => "",
                        FilterDecision::Hold(c) => match c {
                            crate::safety::filter::HoldCause::Infeasible => "filter_infeasible",
                            crate::safety::filter::HoldCause::SolverFailed => {
                                "filter_solver_failed"
                            }
                            crate::safety::filter::HoldCause::CheckFailed => "filter_check_failed",
                        },
                    };
                    (
                        out.action(),
                        code,
                        out.active.names(),
                        out.risk_level,
                        out.solve_us,
                    )
                }
                Err(e) => {
                    self.events.push(e.to_string());
                    ([0.0, 0.0], "filter_input", String::new(), 0.0, 0.0)
                }
            },
        };
        for e in std::mem::take(&mut self.events) {
            self.note("rejected", &e);
        }
        if self.episode.is_none() {
            return Ok(());
        }
        let held = !hold_reason.is_empty();
        let plan = if held {
            None
        } else {
            self.gait.sync(GaitState {
                carriage_mm: robot.carriage_mm,
                closed: [robot.gripper_closed[0] != 0, robot.gripper_closed[1] != 0],
            })?;
            Some(self.gait.plan(
                filtered[0] * self.policy.max_translate_mm,
                filtered[1] * self.policy.max_rotate_deg,
            )?)
        };
        let t_gait = t0.elapsed();
        if plan.is_some() && self.last_look()? {
            // Something became detectable since the policy ran: the hold went out instead of
            // this motion (a motion command is never published after a detection).
            drop(sample);
            self.note(
                "preempted",
                &format!("frame {frame_index}: motion not sent, holding"),
            );
            return Ok(());
        }
        let Some(ep) = self.episode.as_mut() else {
            return Ok(());
        };
        let episode_id = ep.id;
        let seq = self.commands.send_with(|c| {
            c.episode_id = episode_id;
            c.frame_index = frame_index;
            match &plan {
                Some(p) => {
                    c.mode = CommandMode::Strokes as u32;
                    c.n_strokes = p.len as u32;
                    c.insert_mm = p.insert_mm;
                    c.rotate_deg = p.rotate_deg;
                    for (dst, src) in c.strokes.iter_mut().zip(p.strokes()) {
                        *dst = *src;
                    }
                }
                None => c.mode = CommandMode::Hold as u32,
            }
        })?;
        let t_pub = t0.elapsed();
        ep.ledger
            .on_command(now_ns(), plan.as_ref().map_or(0.0, |p| p.insert_mm));
        ep.last_sent_seq = seq;
        ep.last_action = filtered;
        ep.step += 1;
        self.last_command = Instant::now();
        let stage = StageNs {
            perception: t_perc.as_nanos() as u64,
            features: (t_feat - t_perc).as_nanos() as u64,
            policy: (t_pol - t_feat).as_nanos() as u64,
            filter_gait: (t_gait - t_pol).as_nanos() as u64,
            publish: (t_pub - t_gait).as_nanos() as u64,
            total: t_pub.as_nanos() as u64,
            transport,
        };
        let total_ms = ms(stage.total);
        ep.latencies_ms.push(total_ms);
        self.all_latency.push(total_ms);
        for (s, v) in self.stage_samples.iter_mut().zip([
            stage.perception,
            stage.features,
            stage.policy,
            stage.filter_gait,
            stage.publish,
            stage.total,
            stage.transport,
        ]) {
            s.push(ms(v));
        }
        self.summary.steps += 1;
        // After the command: log the step.
        let step = ep.step;
        if let Some(rec) = self.recorder.as_mut() {
            let t = now_ns();
            if log_image {
                rec.log_frame(frame, t);
            }
            rec.log_tip(
                capture_ns,
                est.tip_px,
                est.confidence,
                Some(&est.tip_mm),
                &self.cfg.anatomy.insertion_mm,
                t,
            );
            let rec_step = StepRecord {
                t_ns: t,
                step,
                frame_index,
                action: proposed,
                filtered_action: filtered,
                executed_action: [
                    robot.executed_insert_mm / self.policy.max_translate_mm,
                    robot.executed_rotate_deg / self.policy.max_rotate_deg,
                ],
                held,
                hold_reason,
                active_constraints: active,
                risk_level,
                filter_us,
                xi,
                confidence: est.confidence,
                tip_mm: est.tip_mm.into(),
                progress_mm: progress,
                deviation_mm: deviation,
                latency_ms: LatencyMs {
                    perception: ms(stage.perception),
                    features: ms(stage.features),
                    policy: ms(stage.policy),
                    filter_gait: ms(stage.filter_gait),
                    publish: ms(stage.publish),
                    total: ms(stage.total),
                    transport: ms(stage.transport),
                },
            };
            rec.log_step(&rec_step, t);
            rec.flush()?;
        }
        drop(sample);
        self.publish_status(est.confidence)?;
        Ok(())
    }

    fn publish_status(&mut self, confidence: f64) -> Result<(), DaemonError> {
        self.last_status = Instant::now();
        let (id, step) = self.episode.as_ref().map_or((0, 0), |e| (e.id, e.step));
        let state = if self.monitor.estop_latched() {
            DaemonState::Estop
        } else if self.episode.is_none() {
            DaemonState::Idle
        } else if self.monitor.is_holding() {
            DaemonState::Hold
        } else {
            DaemonState::Running
        };
        let reason = match state {
            DaemonState::Estop => "estop",
            DaemonState::Hold => self.monitor.hold().map_or("", |h| h.code),
            DaemonState::Idle | DaemonState::Running => "",
        };
        let src = u32::from(self.cfg.state_source == StateSource::GroundTruth);
        let lat = self.all_latency.last().unwrap_or(0.0);
        let rejected = self.gate.rejected;
        self.status.send_with(|s| {
            s.episode_id = id;
            s.step = step;
            s.state = state as u32;
            s.state_source = src;
            s.latency_ms = lat;
            s.confidence = confidence;
            s.rejected = rejected;
            write_reason(&mut s.reason, reason);
        })?;
        Ok(())
    }
}

/// The contact estimate of ξ's τ: the tip within 80% of the lumen radius of the wall, from the
/// imaged in-plane offset on perceived state (`image_offset_mm`), else from the distance to the
/// path (ground truth). See the call site.
fn near_wall(image_offset_mm: Option<f64>, deviation_mm: f64, lumen_radius_mm: f64) -> bool {
    image_offset_mm.unwrap_or(deviation_mm) >= 0.8 * lumen_radius_mm
}

fn menger(h: &[Vector3<f64>; 3]) -> f64 {
    let (a, b, c) = (&h[0], &h[1], &h[2]);
    let ab = (b - a).norm();
    let bc = (c - b).norm();
    let ca = (a - c).norm();
    if ab < 0.05 || bc < 0.05 || ca < 0.05 {
        return 0.0;
    }
    2.0 * (b - a).cross(&(c - a)).norm() / (ab * bc * ca)
}

fn usage() -> String {
    "usage: vlpr-daemon --policy FILE --anatomy coronary|carotid|renal|PATH [--state perception|ground-truth] \
[--namespace NS] [--mcap-dir DIR] [--mcap-prefix P] [--log-frames-every N] [--episodes N] \
[--travel-mm T] [--poll-us U] [--camera render.toml] [--period-ms P] [--camera-latency-ms L] \
[--safety safety.toml] [--registration registration.toml] [--realtime PRIORITY] [--faults FILE.toml|random:SEED[:COUNT]]\n       vlpr-daemon estop [--reset] [--namespace NS]"
        .into()
}

/// Loads an anatomy by kind name or path.
pub fn load_anatomy(spec: &str) -> Result<Anatomy, DaemonError> {
    match spec.parse::<vlpr_sim::anatomy::AnatomyKind>() {
        Ok(kind) => Ok(vlpr_sim::anatomy::generate(kind, None)),
        Err(_) => vlpr_sim::anatomy::load_anatomy(spec)
            .map_err(|e| DaemonError::Config(format!("anatomy {spec:?}: {e}"))),
    }
}

/// The daemon's command line (the `vlpr-daemon` binary). Prints one JSON line per episode and the
/// run summary as the last line.
pub fn cli_main(args: Vec<String>) -> anyhow::Result<()> {
    if args.first().map(String::as_str) == Some("estop") {
        let line = crate::safety::estop::cli(args.get(1..).unwrap_or_default())?;
        println!("{line}");
        return Ok(());
    }
    let mut policy = None;
    let mut period_ms: f64 = 1000.0 / 15.0;
    let mut safety = SafetyConfig::default();
    let mut registration = vlpr_perception::RegistrationConfig::default();
    let mut realtime_priority = 0i32;
    let mut faults = FaultPlan::None;
    let mut anatomy = None;
    let mut state = StateSource::Perception;
    let mut namespace = String::from("default");
    let mut mcap_dir = None;
    let mut mcap_prefix = String::new();
    let mut log_frames_every = 1u64;
    let mut episodes = 0u64;
    let mut gait = GaitConfig::default();
    let mut poll_us = 200u64;
    let mut camera = vlpr_sim::render::RenderConfig::default();
    let mut camera_latency_ms = None;
    let mut it = args.into_iter();
    while let Some(a) = it.next() {
        let mut val = || {
            it.next()
                .ok_or_else(|| anyhow::anyhow!("{a} needs a value\n{}", usage()))
        };
        match a.as_str() {
            "--policy" => policy = Some(PathBuf::from(val()?)),
            "--anatomy" => anatomy = Some(val()?),
            "--state" => state = val()?.parse()?,
            "--namespace" => namespace = val()?,
            "--mcap-dir" => mcap_dir = Some(PathBuf::from(val()?)),
            "--mcap-prefix" => mcap_prefix = val()?,
            "--log-frames-every" => log_frames_every = val()?.parse()?,
            "--episodes" => episodes = val()?.parse()?,
            "--travel-mm" => gait.travel_mm = val()?.parse()?,
            "--poll-us" => poll_us = val()?.parse()?,
            "--period-ms" => period_ms = val()?.parse()?,
            "--safety" => safety = SafetyConfig::from_file(std::path::Path::new(&val()?))?,
            "--realtime" => {
                let v = val()?;
                realtime_priority =
                    v.parse()
                        .ok()
                        .filter(|p| (0..=99).contains(p))
                        .ok_or_else(|| {
                            anyhow::anyhow!(
                                "--realtime wants a priority in [0, 99] (0: off), got {v:?}"
                            )
                        })?;
            }
            "--registration" => {
                registration =
                    vlpr_perception::RegistrationConfig::from_file(std::path::Path::new(&val()?))?
            }
            "--camera-latency-ms" => camera_latency_ms = Some(val()?.parse::<f64>()?),
            "--faults" => faults = FaultPlan::parse(&val()?)?,
            "--camera" => {
                let p = val()?;
                let text = std::fs::read_to_string(&p)?;
                camera = toml::from_str(&text).map_err(|e| anyhow::anyhow!("{p}: {e}"))?;
            }
            "-h" | "--help" => {
                println!("{}", usage());
                return Ok(());
            }
            other => anyhow::bail!("unknown argument {other:?}\n{}", usage()),
        }
    }
    // The camera's nominal latency (a device figure) widens the watchdog's freshness window; it
    // overrides `[watchdog] camera_latency_ms` of --safety, whatever the order of the two.
    if let Some(l) = camera_latency_ms {
        safety.watchdog.camera_latency_ms = l;
    }
    if !(period_ms.is_finite() && period_ms > 0.0 && period_ms <= 60_000.0) {
        anyhow::bail!("--period-ms {period_ms}: expected (0, 60000]");
    }
    let policy = policy.ok_or_else(|| anyhow::anyhow!("--policy is required\n{}", usage()))?;
    let anatomy = anatomy.ok_or_else(|| anyhow::anyhow!("--anatomy is required\n{}", usage()))?;
    let anatomy = Arc::new(load_anatomy(&anatomy)?);
    let sim = vlpr_sim::SimConfig::default();
    let reward = vlpr_reward::RewardConfig::shipped()?;
    let cfg = DaemonConfig {
        namespace,
        anatomy,
        camera,
        state_source: state,
        policy,
        gait,
        min_inserted_mm: sim.episode.min_inserted_mm,
        max_inserted_mm: sim.episode.max_inserted_mm,
        risk: reward.risk,
        mcap_dir,
        mcap_prefix,
        log_frames_every,
        episodes,
        poll: Duration::from_micros(poll_us),
        period: Duration::from_secs_f64(period_ms / 1e3),
        safety,
        registration,
        realtime_priority,
        faults,
    };
    let mut daemon = Daemon::new(cfg)?;
    let summary = daemon.run()?;
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::near_wall;

    /// On perceived state the contact count follows the imaged offset, not the lifted tip's
    /// distance (which the lift's wall prior keeps near 0.9 R); on ground truth the distance.
    #[test]
    fn contact_estimate_reads_the_image_on_perceived_state() {
        // Perceived: a tip the lift placed on the wall (deviation 9 of R 10), imaged near the axis.
        assert!(!near_wall(Some(1.0), 9.0, 10.0));
        // Perceived: the image shows it at the wall.
        assert!(near_wall(Some(8.5), 3.0, 10.0));
        // No measurement on the frame: no contact counted.
        assert!(!near_wall(Some(0.0), 9.0, 10.0));
        // Ground truth: the distance to the path.
        assert!(near_wall(None, 9.0, 10.0));
        assert!(!near_wall(None, 7.0, 10.0));
    }
}
