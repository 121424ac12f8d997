//! The watchdog: a state machine over data freshness that sends the daemon to hold (grippers
//! closed, no motion) and decides when it may resume.
//!
//! Hold when, at a [`Watchdog::tick`]:
//! - no fresh camera frame has been captured in the last `frame_stale_periods` control periods (a
//!   dropped camera: nothing arrives; a frozen one: frames arrive with a sequence number that does
//!   not advance, or with an old capture time);
//! - no fresh robot state has been sampled in the last `state_stale_periods` periods, or no message
//!   at all has come from the driver for `heartbeat_timeout_periods` (a crashed driver);
//! - the perception confidence has stayed below `confidence_min` for `low_confidence_frames`
//!   consecutive frames;
//! - bad data was rejected on arrival ([`Watchdog::reject`]).
//!
//! [`Watchdog::next_deadline_ns`] is the instant at which a freshness condition fails if nothing new
//! arrives; a daemon that waits no longer than `min(next period, deadline)` holds within one control
//! period of any condition failing. Resume needs every condition good again and then, by
//! [`ResumePolicy`], `resume_fresh_frames` consecutive fresh confident frames (`auto`) or, in
//! addition, an explicit [`Watchdog::operator_resume`] (`manual`).
//!
//! Time is passed in explicitly (`now_ns`, the host's monotonic clock, the same clock as the
//! payload timestamps), so the machine is tested with a fake clock.

use serde::{Deserialize, Serialize};

/// How the daemon may leave a watchdog hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ResumePolicy {
    /// Resume by itself once data is good again and `resume_fresh_frames` fresh confident frames arrived.
    Auto,
    /// As `auto`, and an operator must also confirm (`operator_resume`).
    Manual,
}

/// Watchdog thresholds (`[safety.watchdog]` in the daemon's TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WatchdogConfig {
    /// Camera frame older than this many control periods, beyond `camera_latency_ms`, is stale (k).
    pub frame_stale_periods: u32,
    /// The camera's nominal capture-to-publish latency, ms (a device figure, as its frame rate):
    /// a frame is stale once captured more than `camera_latency_ms` + k periods ago. With 0, a
    /// latency longer than (k - 1) periods holds the loop on every frame (a 40 ms fluoroscope at
    /// 30 fps: every tick found the newest frame 73 ms old against a 67 ms window).
    pub camera_latency_ms: f64,
    /// Robot state older than this many control periods is stale.
    pub state_stale_periods: u32,
    /// No message from the driver for this many periods: its heartbeat is lost.
    pub heartbeat_timeout_periods: u32,
    /// Perception confidence below this counts as a low-confidence frame.
    pub confidence_min: f64,
    /// This many consecutive low-confidence frames send to hold (n).
    pub low_confidence_frames: u32,
    /// How a hold ends.
    pub resume: ResumePolicy,
    /// Consecutive fresh, confident frames needed after a hold before resuming.
    pub resume_fresh_frames: u32,
}

impl Default for WatchdogConfig {
    fn default() -> Self {
        Self {
            frame_stale_periods: 2,
            camera_latency_ms: 0.0,
            state_stale_periods: 2,
            heartbeat_timeout_periods: 3,
            confidence_min: 0.3,
            low_confidence_frames: 3,
            resume: ResumePolicy::Auto,
            resume_fresh_frames: 2,
        }
    }
}

/// A typed watchdog configuration error.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum WatchdogError {
    /// A field is out of range.
    #[error("watchdog: {field} = {value} is out of range (expected {expected})")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// The value.
        value: f64,
        /// The allowed range.
        expected: &'static str,
    },
}

/// Why the watchdog holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum HoldReason {
    /// No fresh frame yet since start.
    NoFrameYet,
    /// The newest fresh frame was captured `age_ns` ago.
    StaleFrame {
        /// Age of the newest fresh frame, ns.
        age_ns: u64,
    },
    /// No robot state yet since start.
    NoStateYet,
    /// The newest fresh state was sampled `age_ns` ago.
    StaleState {
        /// Age of the newest fresh state, ns.
        age_ns: u64,
    },
    /// No message from the driver for `silent_ns`.
    HeartbeatLost {
        /// Time since the last driver message, ns.
        silent_ns: u64,
    },
    /// `frames` consecutive frames below the confidence threshold.
    LowConfidence {
        /// The run length.
        frames: u32,
    },
    /// Data was rejected on arrival; `code` is the rejection's reason code.
    BadData {
        /// The [`crate::safety::validate::Rejection::code`] of the rejection.
        code: &'static str,
    },
}

impl HoldReason {
    /// A short stable name for logs and the fault summary.
    pub fn code(&self) -> &'static str {
        match self {
            HoldReason::NoFrameYet => "no_frame_yet",
            HoldReason::StaleFrame { .. } => "stale_frame",
            HoldReason::NoStateYet => "no_state_yet",
            HoldReason::StaleState { .. } => "stale_state",
            HoldReason::HeartbeatLost { .. } => "heartbeat_lost",
            HoldReason::LowConfidence { .. } => "low_confidence",
            HoldReason::BadData { code } => code,
        }
    }
}

/// The watchdog's verdict at a tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Motion allowed.
    Run,
    /// Hold: no motion. `since_ns` is when this hold began.
    Hold {
        /// The first reason of this hold.
        reason: HoldReason,
        /// The tick at which the hold began, ns.
        since_ns: u64,
        /// The instant the failing condition became true (the bad message's arrival, the moment
        /// data passed its age limit), ns: `since_ns - detectable_ns` is the detection latency.
        detectable_ns: u64,
    },
}

impl Verdict {
    /// Whether this is a hold.
    pub fn is_hold(&self) -> bool {
        matches!(self, Verdict::Hold { .. })
    }
}

/// What [`Watchdog::on_frame`] made of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameFreshness {
    /// A new frame captured within the staleness window.
    Fresh,
    /// Its sequence number did not advance (a frozen or replayed camera).
    Repeated,
    /// New, but captured longer ago than the staleness window (or in the future beyond one period).
    TooOld,
}

// Condition bits (onset detection).
const COND_HEARTBEAT: u8 = 1;
const COND_NO_STATE: u8 = 2;
const COND_STALE_STATE: u8 = 4;
const COND_NO_FRAME: u8 = 8;
const COND_STALE_FRAME: u8 = 16;
const COND_LOW_CONFIDENCE: u8 = 32;

/// The watchdog state machine.
#[derive(Debug, Clone)]
pub struct Watchdog {
    cfg: WatchdogConfig,
    period_ns: u64,
    last_frame_seq: Option<u64>,
    last_fresh_frame_t_ns: Option<u64>,
    /// Sequence of the last frame seen without being acted on ([`Self::on_frame_seen`]).
    last_seen_seq: Option<u64>,
    last_state_seq: Option<u64>,
    last_fresh_state_t_ns: Option<u64>,
    last_driver_msg_ns: Option<u64>,
    started_ns: u64,
    low_conf_run: u32,
    low_conf_since_ns: u64,
    good_frames_since_hold: u32,
    pending_bad: Option<(&'static str, u64)>,
    /// Every distinct rejection code since the last tick, with its first instant.
    bad_events: Vec<(&'static str, u64)>,
    /// The conditions failing at the last tick (`COND_*` bits).
    prev_mask: u8,
    /// What began at the last tick: rejections, and conditions newly failing.
    onsets: Vec<(HoldReason, u64)>,
    operator_ok: bool,
    verdict: Verdict,
}

impl Watchdog {
    /// A watchdog for a loop of `period_ns` per control step, started (and holding, until data
    /// arrives) at `now_ns`.
    pub fn new(cfg: WatchdogConfig, period_ns: u64, now_ns: u64) -> Result<Self, WatchdogError> {
        let positive = |field: &'static str, v: u32| {
            if v == 0 {
                Err(WatchdogError::OutOfRange {
                    field,
                    value: 0.0,
                    expected: ">= 1",
                })
            } else {
                Ok(())
            }
        };
        positive("frame_stale_periods", cfg.frame_stale_periods)?;
        positive("state_stale_periods", cfg.state_stale_periods)?;
        positive("heartbeat_timeout_periods", cfg.heartbeat_timeout_periods)?;
        positive("low_confidence_frames", cfg.low_confidence_frames)?;
        positive("resume_fresh_frames", cfg.resume_fresh_frames)?;
        if !(0.0..=1.0).contains(&cfg.confidence_min) {
            return Err(WatchdogError::OutOfRange {
                field: "confidence_min",
                value: cfg.confidence_min,
                expected: "[0, 1]",
            });
        }
        if !(cfg.camera_latency_ms.is_finite() && (0.0..=10_000.0).contains(&cfg.camera_latency_ms))
        {
            return Err(WatchdogError::OutOfRange {
                field: "camera_latency_ms",
                value: cfg.camera_latency_ms,
                expected: "[0, 10000]",
            });
        }
        if period_ns == 0 {
            return Err(WatchdogError::OutOfRange {
                field: "period_ns",
                value: 0.0,
                expected: ">= 1",
            });
        }
        Ok(Self {
            cfg,
            period_ns,
            last_frame_seq: None,
            last_fresh_frame_t_ns: None,
            last_seen_seq: None,
            last_state_seq: None,
            last_fresh_state_t_ns: None,
            last_driver_msg_ns: None,
            started_ns: now_ns,
            low_conf_run: 0,
            low_conf_since_ns: now_ns,
            good_frames_since_hold: 0,
            pending_bad: None,
            bad_events: Vec::with_capacity(16),
            // Start-up is not a fault: no frame and no state yet are failing from the start.
            prev_mask: COND_NO_FRAME | COND_NO_STATE,
            onsets: Vec::with_capacity(16),
            operator_ok: false,
            verdict: Verdict::Hold {
                reason: HoldReason::NoFrameYet,
                since_ns: now_ns,
                detectable_ns: now_ns,
            },
        })
    }

    /// The configuration.
    pub fn config(&self) -> &WatchdogConfig {
        &self.cfg
    }

    /// The control period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    fn frame_window_ns(&self) -> u64 {
        // Validated in [0, 10 s]: the cast is exact to the ns.
        let latency_ns = (self.cfg.camera_latency_ms * 1e6).round() as u64;
        self.period_ns
            .saturating_mul(u64::from(self.cfg.frame_stale_periods))
            .saturating_add(latency_ns)
    }

    fn state_window_ns(&self) -> u64 {
        self.period_ns
            .saturating_mul(u64::from(self.cfg.state_stale_periods))
    }

    fn heartbeat_window_ns(&self) -> u64 {
        self.period_ns
            .saturating_mul(u64::from(self.cfg.heartbeat_timeout_periods))
    }

    /// Whether a sample taken at `t_ns` is recent at `now_ns`: no older than `window_ns`, and no
    /// more than one period in the future (clocks a little apart).
    fn within(&self, now_ns: u64, t_ns: u64, window_ns: u64) -> bool {
        now_ns.saturating_sub(t_ns) <= window_ns && t_ns.saturating_sub(now_ns) <= self.period_ns
    }

    /// A camera frame arrived at `now_ns` with sequence `seq`, capture time `t_ns` and perception
    /// confidence `confidence` (already validated as finite, in [0, 1]).
    pub fn on_frame(
        &mut self,
        now_ns: u64,
        seq: u64,
        t_ns: u64,
        confidence: f64,
    ) -> FrameFreshness {
        if self.last_frame_seq.is_some_and(|last| seq <= last) {
            return FrameFreshness::Repeated;
        }
        self.last_frame_seq = Some(seq);
        if !self.within(now_ns, t_ns, self.frame_window_ns()) {
            self.good_frames_since_hold = 0;
            return FrameFreshness::TooOld;
        }
        self.last_fresh_frame_t_ns = Some(t_ns.min(now_ns));
        if confidence < self.cfg.confidence_min {
            self.low_conf_run = self.low_conf_run.saturating_add(1);
            if self.low_conf_run == self.cfg.low_confidence_frames {
                self.low_conf_since_ns = now_ns;
            }
            self.good_frames_since_hold = 0;
        } else {
            self.low_conf_run = 0;
            self.good_frames_since_hold = self.good_frames_since_hold.saturating_add(1);
        }
        FrameFreshness::Fresh
    }

    /// A new camera frame arrived that the loop does not act on (captured before the robot's last
    /// motion ended: stop and look): it shows the camera alive, so a fresh one keeps the frame
    /// stream fresh, but it carries no confidence and does not count toward a resume. Returns
    /// whether it was fresh. A repeated sequence (a frozen grabber) is not fresh.
    pub fn on_frame_seen(&mut self, now_ns: u64, seq: u64, t_ns: u64) -> bool {
        if self.last_frame_seq.is_some_and(|last| seq <= last)
            || self.last_seen_seq.is_some_and(|last| seq <= last)
        {
            return false;
        }
        self.last_seen_seq = Some(seq);
        if !self.within(now_ns, t_ns, self.frame_window_ns()) {
            return false;
        }
        self.last_fresh_frame_t_ns = Some(t_ns.min(now_ns));
        true
    }

    /// A robot state arrived at `now_ns` with sequence `seq` and sample time `t_ns`. Any message
    /// from the driver counts as its heartbeat; only an advancing, recent sample is fresh state.
    pub fn on_state(&mut self, now_ns: u64, seq: u64, t_ns: u64) -> bool {
        self.on_driver_message(now_ns);
        if self.last_state_seq.is_some_and(|last| seq <= last) {
            return false;
        }
        self.last_state_seq = Some(seq);
        if !self.within(now_ns, t_ns, self.state_window_ns()) {
            return false;
        }
        self.last_fresh_state_t_ns = Some(t_ns.min(now_ns));
        true
    }

    /// Any other message from the driver (a heartbeat) arrived at `now_ns`.
    pub fn on_driver_message(&mut self, now_ns: u64) {
        self.last_driver_msg_ns = Some(now_ns);
    }

    /// Data was rejected on arrival at `now_ns` (see [`crate::safety::ArrivalGate`]): hold at
    /// the next tick; the resume count starts again.
    pub fn reject(&mut self, code: &'static str, now_ns: u64) {
        if self.pending_bad.is_none() {
            self.pending_bad = Some((code, now_ns));
        }
        if !self.bad_events.iter().any(|(c, _)| *c == code) && self.bad_events.len() < 16 {
            self.bad_events.push((code, now_ns));
        }
        self.good_frames_since_hold = 0;
    }

    /// Whether no message has come from the driver for longer than its heartbeat limit.
    pub fn driver_silent(&self, now_ns: u64) -> bool {
        let from = self.last_driver_msg_ns.unwrap_or(self.started_ns);
        now_ns.saturating_sub(from) > self.heartbeat_window_ns()
    }

    /// The operator confirms a resume (only meaningful with [`ResumePolicy::Manual`]).
    pub fn operator_resume(&mut self) {
        self.operator_ok = true;
    }

    /// Every failing freshness or confidence condition at `now_ns`, in priority order, each with
    /// its bit (for onset detection) and the instant it became true. Bad data is not among them
    /// (it is an event, not a condition).
    fn conditions(&self, now_ns: u64) -> [Option<(u8, HoldReason, u64)>; 3] {
        let mut out = [None; 3];
        let hb = self.heartbeat_window_ns();
        let hb_from = self.last_driver_msg_ns.unwrap_or(self.started_ns);
        let driver = if now_ns.saturating_sub(hb_from) > hb {
            Some((
                COND_HEARTBEAT,
                HoldReason::HeartbeatLost {
                    silent_ns: now_ns.saturating_sub(hb_from),
                },
                hb_from.saturating_add(hb),
            ))
        } else {
            match self.last_fresh_state_t_ns {
                None => Some((COND_NO_STATE, HoldReason::NoStateYet, self.started_ns)),
                Some(t) if now_ns.saturating_sub(t) > self.state_window_ns() => Some((
                    COND_STALE_STATE,
                    HoldReason::StaleState {
                        age_ns: now_ns.saturating_sub(t),
                    },
                    t.saturating_add(self.state_window_ns()),
                )),
                _ => None,
            }
        };
        let frame = match self.last_fresh_frame_t_ns {
            None => Some((COND_NO_FRAME, HoldReason::NoFrameYet, self.started_ns)),
            Some(t) if now_ns.saturating_sub(t) > self.frame_window_ns() => Some((
                COND_STALE_FRAME,
                HoldReason::StaleFrame {
                    age_ns: now_ns.saturating_sub(t),
                },
                t.saturating_add(self.frame_window_ns()),
            )),
            _ => None,
        };
        let conf = (self.low_conf_run >= self.cfg.low_confidence_frames).then_some((
            COND_LOW_CONFIDENCE,
            HoldReason::LowConfidence {
                frames: self.low_conf_run,
            },
            self.low_conf_since_ns,
        ));
        for (slot, c) in out
            .iter_mut()
            .zip([driver, frame, conf].into_iter().flatten())
        {
            *slot = Some(c);
        }
        out
    }

    /// Evaluates every condition at `now_ns` and returns (and remembers) the verdict.
    pub fn tick(&mut self, now_ns: u64) -> Verdict {
        let conditions = self.conditions(now_ns);
        let failing = match self.pending_bad {
            Some((code, at)) => Some((HoldReason::BadData { code }, at)),
            None => conditions[0].map(|(_, r, at)| (r, at)),
        };
        // Onsets: every rejection since the last tick, and every condition that was not failing
        // at the last tick. They are reported whether or not a hold is already in force, so that a
        // fault arriving during another fault's hold is still recorded with its own reason.
        self.onsets.clear();
        for &(code, at) in &self.bad_events {
            self.onsets
                .push((HoldReason::BadData { code }, at.min(now_ns)));
        }
        self.bad_events.clear();
        let mut mask = 0u8;
        for (bit, reason, at) in conditions.into_iter().flatten() {
            mask |= bit;
            if self.prev_mask & bit == 0 {
                self.onsets.push((reason, at.min(now_ns)));
            }
        }
        self.prev_mask = mask;
        self.pending_bad = None;
        self.verdict = match (self.verdict, failing) {
            (Verdict::Run, Some((reason, detectable_ns))) => {
                self.good_frames_since_hold = 0;
                self.operator_ok = false;
                Verdict::Hold {
                    reason,
                    since_ns: now_ns,
                    detectable_ns: detectable_ns.min(now_ns),
                }
            }
            (Verdict::Run, None) => Verdict::Run,
            (hold @ Verdict::Hold { .. }, Some(_)) => {
                self.good_frames_since_hold = 0;
                hold
            }
            (hold @ Verdict::Hold { reason, .. }, None) => {
                // Start-up is not a fault: the first fresh frame suffices.
                let needed = match reason {
                    HoldReason::NoFrameYet | HoldReason::NoStateYet => 1,
                    _ => self.cfg.resume_fresh_frames,
                };
                let fresh_enough = self.good_frames_since_hold >= needed;
                let confirmed = match self.cfg.resume {
                    ResumePolicy::Auto => true,
                    ResumePolicy::Manual => self.operator_ok,
                };
                if fresh_enough && confirmed {
                    self.operator_ok = false;
                    Verdict::Run
                } else {
                    hold
                }
            }
        };
        self.verdict
    }

    /// The verdict of the last tick.
    pub fn verdict(&self) -> Verdict {
        self.verdict
    }

    /// What began at the last [`Watchdog::tick`], in order: each rejection since the tick before
    /// (one per code) and each condition that became true, with the instant it became detectable.
    /// Reported whether or not the watchdog was already holding.
    pub fn onsets(&self) -> &[(HoldReason, u64)] {
        &self.onsets
    }

    /// The earliest instant after which a freshness condition fails if nothing new arrives (the
    /// daemon must tick no later than this to hold within one control period).
    pub fn next_deadline_ns(&self) -> u64 {
        let mut d = u64::MAX;
        if let Some(t) = self.last_fresh_frame_t_ns {
            d = d.min(t.saturating_add(self.frame_window_ns()).saturating_add(1));
        }
        if let Some(t) = self.last_fresh_state_t_ns {
            d = d.min(t.saturating_add(self.state_window_ns()).saturating_add(1));
        }
        let hb_from = self.last_driver_msg_ns.unwrap_or(self.started_ns);
        d.min(
            hb_from
                .saturating_add(self.heartbeat_window_ns())
                .saturating_add(1),
        )
    }
}

/// A source of the host's monotonic time in ns.
pub trait Clock {
    /// Now, ns.
    fn now_ns(&self) -> u64;
}

/// A clock the test sets by hand.
#[derive(Debug, Default)]
pub struct FakeClock {
    now: std::cell::Cell<u64>,
}

impl FakeClock {
    /// A clock at `t_ns`.
    pub fn at(t_ns: u64) -> Self {
        Self {
            now: std::cell::Cell::new(t_ns),
        }
    }
    /// Moves the clock forward by `dt_ns`.
    pub fn advance(&self, dt_ns: u64) {
        self.now.set(self.now.get().saturating_add(dt_ns));
    }
}

impl Clock for FakeClock {
    fn now_ns(&self) -> u64 {
        self.now.get()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 100_000_000; // 100 ms

    /// A loop that delivers a fresh frame and state every period, ticking after each.
    struct Rig {
        clock: FakeClock,
        wd: Watchdog,
        frame_seq: u64,
        state_seq: u64,
    }

    impl Rig {
        fn new(cfg: WatchdogConfig) -> Self {
            let clock = FakeClock::at(1_000_000_000);
            let wd = Watchdog::new(cfg, P, clock.now_ns()).unwrap();
            Self {
                clock,
                wd,
                frame_seq: 0,
                state_seq: 0,
            }
        }
        fn frame(&mut self, confidence: f64) -> FrameFreshness {
            self.frame_seq += 1;
            let now = self.clock.now_ns();
            self.wd
                .on_frame(now, self.frame_seq, now - 5_000_000, confidence)
        }
        fn state(&mut self) {
            self.state_seq += 1;
            let now = self.clock.now_ns();
            self.wd.on_state(now, self.state_seq, now - 1_000_000);
        }
        /// One healthy period: state, frame, tick.
        fn healthy(&mut self) -> Verdict {
            self.clock.advance(P);
            self.state();
            self.frame(0.9);
            self.wd.tick(self.clock.now_ns())
        }
        fn tick(&mut self) -> Verdict {
            self.wd.tick(self.clock.now_ns())
        }
        fn run_until_running(&mut self) {
            for _ in 0..10 {
                if self.healthy() == Verdict::Run {
                    return;
                }
            }
            panic!("never reached Run");
        }
    }

    fn reason(v: Verdict) -> HoldReason {
        match v {
            Verdict::Hold { reason, .. } => reason,
            Verdict::Run => panic!("expected a hold"),
        }
    }

    #[test]
    fn holds_until_data_arrives_then_runs() {
        let mut r = Rig::new(WatchdogConfig::default());
        assert_eq!(reason(r.tick()), HoldReason::NoFrameYet);
        r.run_until_running();
        // Start-up is not a fault: the first fresh frame runs.
        assert_eq!(r.frame_seq, 1);
    }

    #[test]
    fn dropped_camera_holds_within_one_period_of_the_stale_threshold() {
        let cfg = WatchdogConfig::default();
        let mut r = Rig::new(cfg.clone());
        r.run_until_running();
        let last_capture = r.clock.now_ns() - 5_000_000;
        // State keeps coming; frames stop. Tick exactly at the deadline the watchdog names.
        let deadline = r.wd.next_deadline_ns();
        assert_eq!(
            deadline,
            last_capture + u64::from(cfg.frame_stale_periods) * P + 1
        );
        r.clock.advance(deadline - 1 - r.clock.now_ns());
        r.state();
        assert_eq!(r.tick(), Verdict::Run, "not stale at exactly k periods");
        r.clock.advance(1);
        let v = r.tick();
        assert!(
            matches!(reason(v), HoldReason::StaleFrame { age_ns } if age_ns == u64::from(cfg.frame_stale_periods) * P + 1)
        );
        // The condition became true at last capture + k periods: detected 1 ns later.
        let Verdict::Hold {
            since_ns,
            detectable_ns,
            ..
        } = v
        else {
            panic!("expected hold")
        };
        assert_eq!(
            detectable_ns,
            last_capture + u64::from(cfg.frame_stale_periods) * P
        );
        assert_eq!(since_ns - detectable_ns, 1);
    }

    #[test]
    fn frames_seen_but_not_acted_on_keep_the_stream_fresh_but_a_frozen_one_does_not() {
        // Stop and look: the loop acts on one frame in four (the others were captured while the
        // robot moved). The skipped ones are new frames: the camera is alive.
        let clock = FakeClock::at(1_000_000_000);
        let mut wd = Watchdog::new(WatchdogConfig::default(), P, clock.now_ns()).unwrap();
        let mut held = 0;
        for k in 1..=30u64 {
            clock.advance(P);
            let now = clock.now_ns();
            wd.on_state(now, k, now);
            if k % 4 == 1 {
                assert_eq!(wd.on_frame(now, k, now, 0.9), FrameFreshness::Fresh);
            } else {
                assert!(wd.on_frame_seen(now, k, now), "frame {k} fresh");
            }
            held += usize::from(wd.tick(now).is_hold());
        }
        assert!(held <= 1, "only start-up may hold: {held}");
        // Only the acted-on frames count: without the seen ones, the gaps of 4 periods go stale.
        let clock = FakeClock::at(1_000_000_000);
        let mut wd = Watchdog::new(WatchdogConfig::default(), P, clock.now_ns()).unwrap();
        let mut stale = 0;
        for k in 1..=30u64 {
            clock.advance(P);
            let now = clock.now_ns();
            wd.on_state(now, k, now);
            if k % 4 == 1 {
                wd.on_frame(now, k, now, 0.9);
            }
            stale += usize::from(wd.tick(now).is_hold());
        }
        assert!(stale >= 5, "{stale}");
        // A frozen grabber repeats its sequence: seen again, it is not fresh.
        let now = clock.now_ns();
        assert!(!wd.on_frame_seen(now, 28, now));
        assert!(wd.on_frame_seen(now, 31, now));
        assert!(!wd.on_frame_seen(now, 31, now));
        // Nor is a frame captured longer ago than the window.
        assert!(!wd.on_frame_seen(now, 32, now - 3 * P));
    }

    #[test]
    fn a_known_camera_latency_longer_than_the_period_is_not_staleness() {
        // Frames published 1.5 periods after capture, one per period; the loop ticks half a period
        // after each arrival, when the newest frame was captured 2 periods ago.
        let lat = 3 * P / 2;
        let held_ticks = |cfg: WatchdogConfig| {
            let clock = FakeClock::at(1_000_000_000);
            let mut wd = Watchdog::new(cfg, P, clock.now_ns()).unwrap();
            let mut held = 0;
            for k in 1..=20u64 {
                clock.advance(P / 2);
                let now = clock.now_ns();
                wd.on_state(now, k, now - 1_000_000);
                let fresh = wd.on_frame(now, k, now - lat, 0.9) == FrameFreshness::Fresh;
                clock.advance(P / 2);
                held += usize::from(!fresh);
                held += usize::from(wd.tick(clock.now_ns()).is_hold());
            }
            held
        };
        let k1 = WatchdogConfig {
            frame_stale_periods: 1,
            ..WatchdogConfig::default()
        };
        // Without the latency every frame arrives too old and every tick is stale.
        assert_eq!(held_ticks(k1.clone()), 40);
        let cfg = WatchdogConfig {
            camera_latency_ms: lat as f64 / 1e6,
            ..k1
        };
        assert!(held_ticks(cfg.clone()) <= 1, "with it the loop runs");
        // A camera that stops is still caught, latency + k periods after the last capture.
        let clock = FakeClock::at(1_000_000_000);
        let mut wd = Watchdog::new(cfg, P, clock.now_ns()).unwrap();
        let now = clock.now_ns();
        wd.on_frame(now, 1, now - lat, 0.9);
        assert_eq!(wd.next_deadline_ns(), now - lat + (lat + P) + 1);
        // A latency that is not a number, or negative, is refused by name.
        for bad in [f64::NAN, -1.0] {
            let e = Watchdog::new(
                WatchdogConfig {
                    camera_latency_ms: bad,
                    ..WatchdogConfig::default()
                },
                P,
                0,
            )
            .unwrap_err();
            assert!(e.to_string().contains("camera_latency_ms"), "{e}");
        }
    }

    #[test]
    fn frozen_camera_repeating_its_sequence_number_holds() {
        let mut r = Rig::new(WatchdogConfig::default());
        r.run_until_running();
        let seq = r.frame_seq;
        for i in 0..4 {
            r.clock.advance(P);
            r.state();
            let now = r.clock.now_ns();
            // The same frame again (same seq, same capture time), as a frozen grabber sends it.
            assert_eq!(
                r.wd.on_frame(now, seq, now - 5_000_000 - (i + 1) * P, 0.9),
                FrameFreshness::Repeated
            );
            let v = r.tick();
            if i >= 1 {
                assert!(
                    matches!(reason(v), HoldReason::StaleFrame { .. }),
                    "period {i}: {v:?}"
                );
            }
        }
    }

    #[test]
    fn old_capture_time_is_not_fresh() {
        let mut r = Rig::new(WatchdogConfig::default());
        r.run_until_running();
        r.clock.advance(P);
        let now = r.clock.now_ns();
        assert_eq!(
            r.wd.on_frame(now, r.frame_seq + 1, now - 3 * P, 0.9),
            FrameFreshness::TooOld
        );
        // A capture time more than one period in the future is refused too.
        assert_eq!(
            r.wd.on_frame(now, r.frame_seq + 2, now + 2 * P, 0.9),
            FrameFreshness::TooOld
        );
    }

    #[test]
    fn crashed_driver_loses_its_heartbeat() {
        let cfg = WatchdogConfig {
            state_stale_periods: 10,
            ..WatchdogConfig::default()
        };
        let mut r = Rig::new(cfg);
        r.run_until_running();
        assert!(!r.wd.driver_silent(r.clock.now_ns()));
        // Frames keep arriving (camera alive), the driver is silent.
        for i in 1..=4u64 {
            r.clock.advance(P);
            r.frame(0.9);
            let v = r.tick();
            if i <= 3 {
                assert_eq!(v, Verdict::Run, "period {i}");
            } else {
                assert!(matches!(reason(v), HoldReason::HeartbeatLost { .. }));
                assert!(r.wd.driver_silent(r.clock.now_ns()));
            }
        }
    }

    #[test]
    fn frozen_state_is_stale_although_the_driver_talks() {
        let mut r = Rig::new(WatchdogConfig::default());
        r.run_until_running();
        let seq = r.state_seq;
        for i in 1..=3u64 {
            r.clock.advance(P);
            let now = r.clock.now_ns();
            assert!(!r.wd.on_state(now, seq, now - i * P));
            r.frame(0.9);
            let v = r.tick();
            if i >= 3 {
                assert!(matches!(reason(v), HoldReason::StaleState { .. }), "{v:?}");
            }
        }
    }

    #[test]
    fn low_confidence_for_n_frames_holds_and_confident_frames_resume() {
        let mut r = Rig::new(WatchdogConfig::default());
        r.run_until_running();
        for i in 1..=3 {
            r.clock.advance(P);
            r.state();
            r.frame(0.1);
            let v = r.tick();
            if i < 3 {
                assert_eq!(v, Verdict::Run);
            } else {
                assert_eq!(reason(v), HoldReason::LowConfidence { frames: 3 });
            }
        }
        // One confident frame is not enough (resume_fresh_frames = 2), two are.
        assert!(r.healthy().is_hold());
        assert_eq!(r.healthy(), Verdict::Run);
    }

    #[test]
    fn a_low_confidence_frame_breaks_the_run_of_good_frames() {
        let mut r = Rig::new(WatchdogConfig {
            low_confidence_frames: 1,
            resume_fresh_frames: 3,
            ..WatchdogConfig::default()
        });
        r.run_until_running();
        r.clock.advance(P);
        r.state();
        r.frame(0.0);
        assert!(r.tick().is_hold());
        assert!(r.healthy().is_hold());
        r.clock.advance(P);
        r.state();
        r.frame(0.0);
        assert!(r.tick().is_hold());
        assert!(r.healthy().is_hold());
        assert!(r.healthy().is_hold());
        assert_eq!(r.healthy(), Verdict::Run);
    }

    #[test]
    fn bad_data_holds_at_the_next_tick() {
        let mut r = Rig::new(WatchdogConfig::default());
        r.run_until_running();
        r.wd.reject("nan", r.clock.now_ns());
        let v = r.tick();
        assert_eq!(reason(v), HoldReason::BadData { code: "nan" });
        assert!(r.healthy().is_hold());
        assert_eq!(r.healthy(), Verdict::Run);
    }

    #[test]
    fn manual_policy_needs_the_operator() {
        let mut r = Rig::new(WatchdogConfig {
            resume: ResumePolicy::Manual,
            ..WatchdogConfig::default()
        });
        for _ in 0..5 {
            assert!(r.healthy().is_hold());
        }
        r.wd.operator_resume();
        assert_eq!(r.healthy(), Verdict::Run);
        r.wd.reject("wrong_version", r.clock.now_ns());
        assert!(r.tick().is_hold());
        // The earlier confirmation was consumed by the first resume: good data alone does not resume.
        for _ in 0..5 {
            assert!(r.healthy().is_hold());
        }
        r.wd.operator_resume();
        assert_eq!(r.healthy(), Verdict::Run);
    }

    #[test]
    fn hold_keeps_its_first_reason_and_start() {
        let mut r = Rig::new(WatchdogConfig::default());
        r.run_until_running();
        r.clock.advance(3 * P);
        let v1 = r.tick();
        let Verdict::Hold { since_ns, .. } = v1 else {
            panic!("expected hold")
        };
        r.clock.advance(P);
        assert_eq!(r.tick(), v1);
        assert_eq!(since_ns, r.clock.now_ns() - P);
    }

    #[test]
    fn zero_thresholds_are_refused() {
        let cfg = WatchdogConfig {
            frame_stale_periods: 0,
            ..WatchdogConfig::default()
        };
        assert!(matches!(
            Watchdog::new(cfg, P, 0),
            Err(WatchdogError::OutOfRange {
                field: "frame_stale_periods",
                ..
            })
        ));
        assert!(Watchdog::new(WatchdogConfig::default(), 0, 0).is_err());
    }

    fn onset_codes(wd: &Watchdog) -> Vec<&'static str> {
        wd.onsets().iter().map(|(r, _)| r.code()).collect()
    }

    #[test]
    fn start_up_is_no_onset_and_faults_during_a_hold_are_onsets() {
        let mut r = Rig::new(WatchdogConfig::default());
        r.tick();
        assert!(onset_codes(&r.wd).is_empty(), "{:?}", onset_codes(&r.wd));
        r.run_until_running();
        // A NaN state: a hold, with its onset.
        r.clock.advance(P / 10);
        let t_bad = r.clock.now_ns();
        r.wd.reject("not_finite", t_bad);
        assert!(r.tick().is_hold());
        assert_eq!(
            r.wd.onsets(),
            &[(HoldReason::BadData { code: "not_finite" }, t_bad)]
        );
        // While that hold lasts, a malformed frame and then the camera dropping out are each
        // reported with their own reason and instant, although the verdict does not change.
        r.clock.advance(P / 10);
        let t_mal = r.clock.now_ns();
        r.wd.reject("version", t_mal);
        r.wd.reject("version", t_mal + 5);
        r.wd.reject("malformed", t_mal + 7);
        assert!(r.tick().is_hold());
        assert_eq!(onset_codes(&r.wd), vec!["version", "malformed"]);
        assert_eq!(r.wd.onsets()[0].1, t_mal);
        // Frames stop; the state keeps coming.
        let last_frame_t = r.clock.now_ns() - P / 5 - 5_000_000;
        let mut seen = Vec::new();
        for _ in 0..4 {
            r.clock.advance(P / 2);
            r.state();
            r.tick();
            seen.extend(r.wd.onsets().iter().copied());
        }
        assert_eq!(seen.len(), 1, "{seen:?}");
        assert_eq!(seen[0].0.code(), "stale_frame");
        // Detectable when the last fresh frame passed its age limit (k periods).
        assert_eq!(seen[0].1, last_frame_t + 2 * P);
        // A persisting condition is one onset, not one per tick.
        r.clock.advance(P / 2);
        r.state();
        r.tick();
        assert!(r.wd.onsets().is_empty());
    }

    #[test]
    fn a_driver_that_dies_during_a_hold_is_an_onset() {
        let mut r = Rig::new(WatchdogConfig::default());
        r.run_until_running();
        r.wd.reject("sequence", r.clock.now_ns());
        assert!(r.tick().is_hold());
        // Frames keep coming, the driver is silent.
        let mut codes = Vec::new();
        for _ in 0..8 {
            r.clock.advance(P / 2);
            r.frame(0.9);
            r.tick();
            codes.extend(onset_codes(&r.wd));
        }
        assert_eq!(codes, vec!["stale_state", "heartbeat_lost"]);
    }
}
