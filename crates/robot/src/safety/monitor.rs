//! The daemon's safety monitor: the watchdog, the e-stop latch, the grip-slip check and the QP
//! filter behind one object, so that the control loop has one call per event and one decision.
//!
//! The loop feeds it what arrives ([`SafetyMonitor::on_frame`], [`SafetyMonitor::on_state`],
//! [`SafetyMonitor::reject`], e-stop events) and calls [`SafetyMonitor::update`] every iteration,
//! never later than [`SafetyMonitor::next_wake_ns`]; a [`Transition::Hold`] is answered with a hold
//! command in the same iteration. While [`SafetyMonitor::is_holding`], every command is a hold.

use super::estop::{EstopLatch, EstopSignals, LatchChange};
use super::filter::{FilterConfig, FilterError, FilterInput, FilterOutput, SafetyFilter};
use super::watchdog::{
    FrameFreshness, HoldReason, Verdict, Watchdog, WatchdogConfig, WatchdogError,
};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The grip-slip check: the encoder says the grippers advanced the wire, the perceived tip did not
/// follow.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GripSlipConfig {
    /// Check only steps whose executed (encoder) insertion is at least this, mm.
    pub min_insert_mm: f64,
    /// Slip when the tip's progress along the path is below this fraction of the executed insertion.
    pub min_follow_ratio: f64,
    /// Slip when the axial force at the holding gripper reaches this, N (the gripper's rated hold;
    /// 0 disables the force check).
    pub max_axial_force_n: f64,
    /// The wire-motion sensor check ([`SafetyMonitor::check_wire`]) looks only at commands whose
    /// encoder insertion exceeds this, mm (the sensor's resolution).
    pub sensor_tolerance_mm: f64,
}

impl Default for GripSlipConfig {
    fn default() -> Self {
        Self {
            min_insert_mm: 1.0,
            min_follow_ratio: 0.1,
            max_axial_force_n: 0.0,
            sensor_tolerance_mm: 0.02,
        }
    }
}

/// The grip-slip comparison base: the encoder's insertion (robot state) and the perceived tip's
/// progress along the path at the last check. [`SlipTracker::observe`] returns the pair of
/// displacements to compare once the encoder has moved at least `min_insert_mm` since then,
/// whatever commands (strokes, holds) came in between: the outcome depends on the data only, not
/// on how commands and frames interleave in time.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SlipTracker {
    base: Option<(f64, f64)>,
}

impl SlipTracker {
    /// A tracker with no base (the first observation sets it).
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets the base (a new episode).
    pub fn reset(&mut self) {
        self.base = None;
    }

    /// A frame showing the tip at `progress_mm`, captured after the state whose encoder reads
    /// `encoder_mm`. Returns `(encoder displacement, tip progress along it)` since the base, and
    /// moves the base, once `|encoder displacement| >= min_insert_mm`; `None` otherwise.
    pub fn observe(
        &mut self,
        encoder_mm: f64,
        progress_mm: f64,
        min_insert_mm: f64,
    ) -> Option<(f64, f64)> {
        if !(encoder_mm.is_finite() && progress_mm.is_finite()) {
            return None;
        }
        let Some((e0, p0)) = self.base else {
            self.base = Some((encoder_mm, progress_mm));
            return None;
        };
        let d = encoder_mm - e0;
        if d.abs() < min_insert_mm.max(f64::MIN_POSITIVE) {
            return None;
        }
        self.base = Some((encoder_mm, progress_mm));
        Some((d, (progress_mm - p0) * d.signum()))
    }
}

/// `[safety]` configuration of the daemon.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// The QP filter.
    pub filter: FilterConfig,
    /// The watchdog.
    pub watchdog: WatchdogConfig,
    /// The grip-slip check.
    pub grip_slip: GripSlipConfig,
}

/// A typed safety-configuration error.
#[derive(Debug, thiserror::Error)]
pub enum SafetyError {
    /// The file cannot be read.
    #[error("safety config {path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The TOML does not parse or has unknown keys.
    #[error("safety config {path}: {message}")]
    Parse {
        /// The file.
        path: std::path::PathBuf,
        /// The parser's message.
        message: String,
    },
    /// The filter refused its configuration.
    #[error(transparent)]
    Filter(#[from] FilterError),
    /// The watchdog refused its configuration.
    #[error(transparent)]
    Watchdog(#[from] WatchdogError),
}

impl SafetyConfig {
    /// Reads a `[filter]`/`[watchdog]`/`[grip_slip]` TOML file (every key optional, unknown keys refused).
    pub fn from_file(path: &Path) -> Result<Self, SafetyError> {
        let text = std::fs::read_to_string(path).map_err(|source| SafetyError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        toml::from_str(&text).map_err(|e| SafetyError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }
}

/// A change of the monitor's mode.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Transition {
    /// Go to hold now.
    Hold {
        /// Stable reason code (`stale_frame`, `not_finite`, `estop`, ...).
        code: &'static str,
        /// The condition became true at this instant, ns.
        detectable_ns: u64,
        /// The monitor decided at this instant, ns.
        since_ns: u64,
    },
    /// Motion is allowed again.
    Resume,
}

/// The current hold, if any.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Hold {
    /// Reason code.
    pub code: &'static str,
    /// When the condition became true, ns.
    pub detectable_ns: u64,
    /// When the monitor decided, ns.
    pub since_ns: u64,
}

/// The safety monitor.
#[derive(Debug)]
pub struct SafetyMonitor {
    cfg: SafetyConfig,
    period_ns: u64,
    watchdog: Watchdog,
    latch: EstopLatch,
    filter: SafetyFilter,
    hold: Option<Hold>,
    pending_slip: Option<u64>,
    pending_estop_ns: Option<u64>,
    detections: Vec<Detection>,
}

/// Something the monitor detected at an [`SafetyMonitor::update`]: an e-stop, a rejection (bad
/// data, grip slip, a non-finite policy output) or a freshness/confidence condition that began.
/// Reported whether or not a hold was already in force, so that a fault arriving during another
/// fault's hold is recorded with its own reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Detection {
    /// The reason code (as in [`Hold::code`]).
    pub code: &'static str,
    /// When it became detectable (arrival, age limit passed, e-stop receipt), ns.
    pub detectable_ns: u64,
}

impl SafetyMonitor {
    /// A monitor for a policy of the given action scale, at `period_ns` per control step, started
    /// (holding until data arrives) at `now_ns`.
    pub fn new(
        cfg: SafetyConfig,
        period_ns: u64,
        max_translate_mm: f64,
        max_rotate_deg: f64,
        now_ns: u64,
    ) -> Result<Self, SafetyError> {
        let filter = SafetyFilter::new(
            cfg.filter.clone(),
            max_translate_mm,
            max_rotate_deg,
            period_ns as f64 * 1e-9,
        )?;
        let watchdog = Watchdog::new(cfg.watchdog.clone(), period_ns, now_ns)?;
        for (field, v) in [
            ("grip_slip.min_insert_mm", cfg.grip_slip.min_insert_mm),
            ("grip_slip.min_follow_ratio", cfg.grip_slip.min_follow_ratio),
            (
                "grip_slip.max_axial_force_n",
                cfg.grip_slip.max_axial_force_n,
            ),
            (
                "grip_slip.sensor_tolerance_mm",
                cfg.grip_slip.sensor_tolerance_mm,
            ),
        ] {
            if !v.is_finite() || v < 0.0 {
                return Err(SafetyError::Filter(FilterError::OutOfRange {
                    field,
                    value: v,
                    expected: "finite, >= 0",
                }));
            }
        }
        Ok(Self {
            cfg,
            period_ns,
            watchdog,
            latch: EstopLatch::new(),
            filter,
            hold: Some(Hold {
                code: HoldReason::NoFrameYet.code(),
                detectable_ns: now_ns,
                since_ns: now_ns,
            }),
            pending_slip: None,
            pending_estop_ns: None,
            detections: Vec::with_capacity(16),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SafetyConfig {
        &self.cfg
    }

    /// The control period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Starts a new episode at `now_ns`: fresh watchdog (holding until the episode's data
    /// arrives). The e-stop latch is kept: only a reset releases it.
    pub fn new_episode(&mut self, now_ns: u64) -> Result<(), SafetyError> {
        self.watchdog = Watchdog::new(self.cfg.watchdog.clone(), self.period_ns, now_ns)?;
        self.pending_slip = None;
        if !self.latch.is_latched() {
            self.hold = Some(Hold {
                code: HoldReason::NoFrameYet.code(),
                detectable_ns: now_ns,
                since_ns: now_ns,
            });
        }
        Ok(())
    }

    /// A camera frame that passed the arrival check.
    pub fn on_frame(
        &mut self,
        now_ns: u64,
        seq: u64,
        capture_ns: u64,
        confidence: f64,
    ) -> FrameFreshness {
        self.watchdog.on_frame(now_ns, seq, capture_ns, confidence)
    }

    /// A new camera frame that passed the arrival check and that the loop does not act on (see
    /// [`super::watchdog::Watchdog::on_frame_seen`]).
    pub fn on_frame_seen(&mut self, now_ns: u64, seq: u64, capture_ns: u64) -> bool {
        self.watchdog.on_frame_seen(now_ns, seq, capture_ns)
    }

    /// A robot state that passed the arrival check.
    pub fn on_state(&mut self, now_ns: u64, seq: u64, t_ns: u64) -> bool {
        self.watchdog.on_state(now_ns, seq, t_ns)
    }

    /// A message was rejected on arrival (or the policy's output was not finite: `nan_policy`).
    pub fn reject(&mut self, code: &'static str, now_ns: u64) {
        self.watchdog.reject(code, now_ns);
    }

    /// E-stop events collected at `now_ns` (from the event listener or the `safety/estop`
    /// publish-subscribe service).
    pub fn on_estop(&mut self, signals: EstopSignals, now_ns: u64) -> Option<LatchChange> {
        let change = self.latch.apply(signals, now_ns);
        if change == Some(LatchChange::Engaged) {
            self.pending_estop_ns = Some(now_ns);
        }
        change
    }

    /// Whether the driver has been silent past its heartbeat limit (it died or restarts).
    pub fn driver_silent(&self, now_ns: u64) -> bool {
        self.watchdog.driver_silent(now_ns)
    }

    /// Whether the e-stop is latched.
    pub fn estop_latched(&self) -> bool {
        self.latch.is_latched()
    }

    /// The grip-slip check on one executed command, from the state stream alone: the grippers'
    /// encoder (`executed_insert_mm`) against the wire-motion sensor (`wire_motion_mm`). A slip
    /// when the encoder moved more than `grip_slip.sensor_tolerance_mm` and the wire followed by
    /// less than `min_follow_ratio` of it (in its direction). Returns whether it slipped (then the
    /// watchdog holds with `grip_slip`).
    pub fn check_wire(
        &mut self,
        executed_insert_mm: f64,
        wire_motion_mm: f64,
        now_ns: u64,
    ) -> bool {
        let g = &self.cfg.grip_slip;
        let e = executed_insert_mm;
        if !(e.is_finite() && wire_motion_mm.is_finite()) || e.abs() <= g.sensor_tolerance_mm {
            return false;
        }
        if wire_motion_mm * e.signum() < g.min_follow_ratio * e.abs() {
            self.pending_slip.get_or_insert(now_ns);
            self.watchdog.reject("grip_slip", now_ns);
            true
        } else {
            false
        }
    }

    /// The grip-slip check on the image: `executed_insert_mm` by the encoder since the last check,
    /// `tip_progress_mm` the perceived tip's progress along the path over the same span,
    /// `axial_force_n` at the holding gripper. Returns whether it flagged a slip.
    pub fn check_grip(
        &mut self,
        executed_insert_mm: f64,
        tip_progress_mm: f64,
        axial_force_n: f64,
        now_ns: u64,
    ) -> bool {
        let g = &self.cfg.grip_slip;
        let by_motion = executed_insert_mm >= g.min_insert_mm
            && tip_progress_mm < g.min_follow_ratio * executed_insert_mm;
        let by_force = g.max_axial_force_n > 0.0 && axial_force_n.abs() >= g.max_axial_force_n;
        if by_motion || by_force {
            self.pending_slip.get_or_insert(now_ns);
            self.watchdog.reject("grip_slip", now_ns);
            true
        } else {
            false
        }
    }

    /// Evaluates everything at `now_ns`; returns the change of mode, if any.
    pub fn update(&mut self, now_ns: u64) -> Option<Transition> {
        let verdict = self.watchdog.tick(now_ns);
        self.detections.clear();
        if let Some(at) = self.pending_estop_ns {
            self.detections.push(Detection {
                code: "estop",
                detectable_ns: at.min(now_ns),
            });
        }
        for (reason, at) in self.watchdog.onsets() {
            self.detections.push(Detection {
                code: reason.code(),
                detectable_ns: *at,
            });
        }
        let wanted = if self.latch.is_latched() {
            let at = self
                .pending_estop_ns
                .or(self.latch.since_ns())
                .unwrap_or(now_ns);
            Some(Hold {
                code: "estop",
                detectable_ns: at,
                since_ns: now_ns,
            })
        } else {
            match verdict {
                Verdict::Run => None,
                Verdict::Hold {
                    reason,
                    since_ns,
                    detectable_ns,
                } => Some(Hold {
                    code: reason.code(),
                    detectable_ns,
                    since_ns,
                }),
            }
        };
        self.pending_estop_ns = None;
        self.pending_slip = None;
        match (self.hold, wanted) {
            (None, Some(h)) => {
                let h = Hold {
                    since_ns: now_ns,
                    ..h
                };
                self.hold = Some(h);
                Some(Transition::Hold {
                    code: h.code,
                    detectable_ns: h.detectable_ns,
                    since_ns: h.since_ns,
                })
            }
            (Some(old), Some(h)) if h.code == "estop" && old.code != "estop" => {
                // An e-stop during a watchdog hold: a new hold of its own (it is latched).
                let h = Hold {
                    since_ns: now_ns,
                    ..h
                };
                self.hold = Some(h);
                Some(Transition::Hold {
                    code: h.code,
                    detectable_ns: h.detectable_ns,
                    since_ns: h.since_ns,
                })
            }
            (Some(_), None) => {
                self.hold = None;
                Some(Transition::Resume)
            }
            _ => None,
        }
    }

    /// What the last [`SafetyMonitor::update`] detected (e-stop first, then the watchdog's onsets).
    pub fn detections(&self) -> &[Detection] {
        &self.detections
    }

    /// Whether every command must be a hold now.
    pub fn is_holding(&self) -> bool {
        self.hold.is_some()
    }

    /// The hold in force.
    pub fn hold(&self) -> Option<Hold> {
        self.hold
    }

    /// The latest instant at which the loop must call [`SafetyMonitor::update`] again.
    pub fn next_wake_ns(&self, now_ns: u64) -> u64 {
        self.watchdog
            .next_deadline_ns()
            .min(now_ns.saturating_add(self.period_ns))
    }

    /// The QP filter of one step's action (only called while not holding).
    pub fn filter(&mut self, input: &FilterInput) -> Result<FilterOutput, FilterError> {
        self.filter.filter(input)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::safety::filter::{RiskSignals, StrokeLimits};

    const P: u64 = 100_000_000;

    fn monitor() -> SafetyMonitor {
        SafetyMonitor::new(SafetyConfig::default(), P, 3.0, 30.0, 0).unwrap()
    }

    /// Healthy data for `n` periods starting at `t`; returns the last time.
    fn feed(m: &mut SafetyMonitor, t0: u64, seq0: u64, n: u64) -> (u64, Vec<Transition>) {
        let mut out = Vec::new();
        let mut t = t0;
        for i in 0..n {
            t += P;
            m.on_state(t, seq0 + i + 1, t);
            m.on_frame(t, seq0 + i + 1, t, 0.9);
            out.extend(m.update(t));
        }
        (t, out)
    }

    #[test]
    fn holds_at_start_runs_on_fresh_data_and_holds_on_estop_until_reset() {
        let mut m = monitor();
        assert!(m.is_holding());
        let (t, tr) = feed(&mut m, 0, 0, 3);
        assert_eq!(tr, vec![Transition::Resume]);
        let t = t + 10;
        m.on_estop(
            EstopSignals {
                stop: true,
                ..EstopSignals::default()
            },
            t,
        );
        assert_eq!(
            m.update(t + 5),
            Some(Transition::Hold {
                code: "estop",
                detectable_ns: t,
                since_ns: t + 5
            })
        );
        // Fresh data does not release an e-stop.
        let (t, tr) = feed(&mut m, t + 5, 3, 5);
        assert!(tr.is_empty() && m.is_holding());
        m.on_estop(
            EstopSignals {
                reset: true,
                ..EstopSignals::default()
            },
            t + 1,
        );
        assert_eq!(m.update(t + 2), Some(Transition::Resume));
    }

    #[test]
    fn detections_during_a_hold_are_reported_with_their_own_reasons() {
        let mut m = monitor();
        let (t, _) = feed(&mut m, 0, 0, 3);
        assert!(!m.is_holding());
        // A grip slip: a hold, and its detection.
        assert!(m.check_grip(3.0, 0.0, 0.0, t + 5));
        assert!(matches!(
            m.update(t + 6),
            Some(Transition::Hold {
                code: "grip_slip",
                ..
            })
        ));
        assert_eq!(
            m.detections(),
            &[Detection {
                code: "grip_slip",
                detectable_ns: t + 5
            }]
        );
        // While it holds: a NaN policy output, then an e-stop; each is a detection although the
        // first changes no verdict.
        m.reject("nan_policy", t + 10);
        assert_eq!(m.update(t + 11), None);
        assert_eq!(m.detections()[0].code, "nan_policy");
        m.on_estop(
            EstopSignals {
                stop: true,
                ..EstopSignals::default()
            },
            t + 20,
        );
        assert!(matches!(
            m.update(t + 21),
            Some(Transition::Hold { code: "estop", .. })
        ));
        assert_eq!(
            m.detections(),
            &[Detection {
                code: "estop",
                detectable_ns: t + 20
            }]
        );
        // Nothing new: no detection.
        assert_eq!(m.update(t + 22), None);
        assert!(m.detections().is_empty());
    }

    #[test]
    fn the_slip_tracker_compares_over_the_encoder_distance_whatever_came_between() {
        // Two ways of reaching the same data: a 3 mm stroke at once, or 1.2 mm then holds then
        // 1.8 mm. The comparison is made at the same data point in both.
        let mut a = SlipTracker::new();
        assert_eq!(a.observe(10.0, 50.0, 1.0), None);
        let near = |x: Option<(f64, f64)>, d: f64, along: f64| {
            x.is_some_and(|(a, b)| (a - d).abs() < 1e-9 && (b - along).abs() < 1e-9)
        };
        assert!(near(a.observe(13.0, 50.1, 1.0), 3.0, 0.1));
        let mut b = SlipTracker::new();
        assert_eq!(b.observe(10.0, 50.0, 1.0), None);
        assert_eq!(b.observe(10.5, 50.05, 1.0), None);
        assert_eq!(b.observe(10.5, 50.05, 1.0), None); // a hold
        assert_eq!(b.observe(10.5, 50.05, 1.0), None); // a hold
        let (d, along) = b.observe(13.0, 50.1, 1.0).unwrap();
        assert!((d - 3.0).abs() < 1e-12 && (along - 0.1).abs() < 1e-9);
        // A slip by the monitor's rule: 3 mm of encoder, 0.1 mm of tip.
        let mut m = monitor();
        assert!(m.check_grip(d.abs(), along, 0.0, 1));
        // A retraction compares along the retraction.
        assert!(near(b.observe(10.0, 47.1, 1.0), -3.0, 3.0));
        // Non-finite data never sets or moves the base.
        assert_eq!(b.observe(f64::NAN, 0.0, 1.0), None);
        assert!(near(b.observe(12.0, 49.1, 1.0), 2.0, 2.0));
        b.reset();
        assert_eq!(b.observe(12.0, 49.1, 1.0), None);
    }

    #[test]
    fn the_wire_sensor_sees_a_slip_of_any_stroke_above_its_resolution() {
        let mut m = monitor();
        let (t, _) = feed(&mut m, 0, 0, 3);
        // Followed: no slip, either direction; below the resolution: not looked at.
        assert!(!m.check_wire(0.09, 0.088, t));
        assert!(!m.check_wire(-2.0, -1.9, t));
        assert!(!m.check_wire(0.015, 0.0, t));
        assert!(!m.check_wire(f64::NAN, 0.0, t));
        assert_eq!(m.update(t + 1), None);
        // A 0.09 mm stroke the wire did not follow: a slip, and a hold.
        assert!(m.check_wire(0.09, 0.0, t + 2));
        assert!(matches!(
            m.update(t + 3),
            Some(Transition::Hold {
                code: "grip_slip",
                detectable_ns,
                ..
            }) if detectable_ns == t + 2
        ));
        // A retraction the wire did not follow.
        assert!(m.check_wire(-1.0, 0.05, t + 4));
    }

    #[test]
    fn the_estop_latch_survives_a_new_episode() {
        let mut m = monitor();
        m.on_estop(
            EstopSignals {
                stop: true,
                ..EstopSignals::default()
            },
            1,
        );
        assert!(matches!(
            m.update(2),
            Some(Transition::Hold { code: "estop", .. }) | None
        ));
        m.new_episode(3).unwrap();
        let (_, tr) = feed(&mut m, 3, 0, 4);
        assert!(m.is_holding() && m.estop_latched(), "{tr:?}");
    }

    #[test]
    fn a_rejection_holds_with_its_code_and_arrival_time() {
        let mut m = monitor();
        let (t, _) = feed(&mut m, 0, 0, 3);
        m.reject("not_finite", t + 7);
        assert_eq!(
            m.update(t + 9),
            Some(Transition::Hold {
                code: "not_finite",
                detectable_ns: t + 7,
                since_ns: t + 9
            })
        );
    }

    #[test]
    fn grip_slip_is_flagged_by_motion_or_force() {
        let mut m = monitor();
        let (t, _) = feed(&mut m, 0, 0, 3);
        assert!(!m.check_grip(3.0, 2.9, 0.0, t));
        assert!(!m.check_grip(0.5, 0.0, 0.0, t), "too small a step to judge");
        assert!(m.check_grip(3.0, 0.1, 0.0, t + 1));
        assert!(matches!(
            m.update(t + 2),
            Some(Transition::Hold {
                code: "grip_slip",
                ..
            })
        ));
        let mut f = SafetyMonitor::new(
            SafetyConfig {
                grip_slip: GripSlipConfig {
                    max_axial_force_n: 2.0,
                    ..GripSlipConfig::default()
                },
                ..SafetyConfig::default()
            },
            P,
            3.0,
            30.0,
            0,
        )
        .unwrap();
        assert!(f.check_grip(0.0, 0.0, 2.5, 1));
    }

    #[test]
    fn the_filter_is_reachable_through_the_monitor() {
        let mut m = monitor();
        let out = m
            .filter(&FilterInput {
                action: [2.0, 0.0],
                inserted_mm: 50.0,
                stroke: StrokeLimits::UNLIMITED,
                risk: RiskSignals::default(),
            })
            .unwrap();
        // The speed limit over one period, in the policy's units (3 mm per unit), binds below 2.
        let bound = FilterConfig::default().insert_speed_max_mm_s * (P as f64 * 1e-9) / 3.0;
        assert!(bound < 2.0);
        assert!((out.action()[0] - bound).abs() < 1e-6, "{:?}", out.action());
    }

    #[test]
    fn config_file_refuses_unknown_keys() {
        let dir = std::env::temp_dir().join(format!("vlpr-safety-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("good.toml");
        std::fs::write(
            &good,
            "[watchdog]\nframe_stale_periods = 3\nresume = \"manual\"\n",
        )
        .unwrap();
        let c = SafetyConfig::from_file(&good).unwrap();
        assert_eq!(c.watchdog.frame_stale_periods, 3);
        let bad = dir.join("bad.toml");
        std::fs::write(&bad, "[watchdog]\nframe_stale = 3\n").unwrap();
        let e = SafetyConfig::from_file(&bad).unwrap_err();
        assert!(e.to_string().contains("frame_stale"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
