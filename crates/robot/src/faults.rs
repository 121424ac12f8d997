//! Fault schedules: which fault the twin or the daemon injects, at which control step, for how
//! long. Read from TOML (`deploy ... --faults FILE.toml`):
//!
//! ```toml
//! [[faults]]
//! kind = "stale_camera"   # stale_camera | driver_crash | nan_state | nan_policy | malformed_payload | estop | grip_slip
//! at_step = 12
//! duration_steps = 4      # optional, default 1
//! ```
//!
//! Unknown keys and unknown kinds are refused; a zero duration, a step beyond [`MAX_STEP`] or two
//! faults whose windows overlap are typed errors (each fault's detection must be attributable to it).
//!
//! ```
//! use vlpr_robot::faults::{FaultKind, FaultSchedule};
//! let s = FaultSchedule::from_toml_str("[[faults]]\nkind = \"estop\"\nat_step = 3\n").unwrap();
//! assert_eq!(s.faults[0].kind, FaultKind::Estop);
//! assert_eq!(s.active_at(3).map(|f| f.kind), Some(FaultKind::Estop));
//! assert!(s.active_at(4).is_none());
//! ```

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The largest `at_step + duration_steps` accepted.
pub const MAX_STEP: u32 = 1_000_000;

/// A kind of fault, as it would occur in the field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// The camera freezes (repeats its last frame) or drops out (sends nothing).
    StaleCamera,
    /// The robot driver process dies (the twin is killed).
    DriverCrash,
    /// The robot state carries NaN.
    NanState,
    /// The policy outputs NaN.
    NanPolicy,
    /// A payload arrives with a wrong protocol version or a wrong size field.
    MalformedPayload,
    /// An operator presses the e-stop.
    Estop,
    /// The holding gripper slips: the carriage moves, the wire does not follow (on the next
    /// `duration_steps` advancing commands from `at_step` on).
    GripSlip,
}

impl FaultKind {
    /// All kinds.
    pub const ALL: [FaultKind; 7] = [
        FaultKind::StaleCamera,
        FaultKind::DriverCrash,
        FaultKind::NanState,
        FaultKind::NanPolicy,
        FaultKind::MalformedPayload,
        FaultKind::Estop,
        FaultKind::GripSlip,
    ];

    /// The snake_case name (as in the TOML).
    pub const fn name(self) -> &'static str {
        match self {
            FaultKind::StaleCamera => "stale_camera",
            FaultKind::DriverCrash => "driver_crash",
            FaultKind::NanState => "nan_state",
            FaultKind::NanPolicy => "nan_policy",
            FaultKind::MalformedPayload => "malformed_payload",
            FaultKind::Estop => "estop",
            FaultKind::GripSlip => "grip_slip",
        }
    }
}

fn one() -> u32 {
    1
}

/// One scheduled fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// What fails.
    pub kind: FaultKind,
    /// The control step (0-based, per episode) at which it starts.
    pub at_step: u32,
    /// How many steps it lasts (≥ 1; for `estop`, the steps before the operator resets it; for
    /// `driver_crash`, the episode ends with the driver).
    #[serde(default = "one")]
    pub duration_steps: u32,
}

impl Fault {
    /// Whether the fault is active at `step`.
    pub fn active_at(&self, step: u32) -> bool {
        step >= self.at_step && step - self.at_step < self.duration_steps
    }
    /// The first step after the fault.
    pub fn end_step(&self) -> u32 {
        self.at_step.saturating_add(self.duration_steps)
    }
}

/// A schedule: faults sorted by `at_step`, windows disjoint.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSchedule {
    /// The faults.
    #[serde(default)]
    pub faults: Vec<Fault>,
}

/// A typed fault-schedule error.
#[derive(Debug, thiserror::Error)]
pub enum FaultError {
    /// The file cannot be read.
    #[error("fault schedule {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The TOML does not parse or has unknown keys or kinds.
    #[error("fault schedule{}: {message}", path.as_ref().map(|p| format!(" {}", p.display())).unwrap_or_default())]
    Parse {
        /// The file, if read from one.
        path: Option<PathBuf>,
        /// The parser's message (names the key and line).
        message: String,
    },
    /// `duration_steps` is 0.
    #[error("fault schedule: faults[{index}] ({kind}) has duration_steps = 0 (expected >= 1)")]
    ZeroDuration {
        /// The entry.
        index: usize,
        /// Its kind.
        kind: &'static str,
    },
    /// The fault ends beyond [`MAX_STEP`].
    #[error("fault schedule: faults[{index}] ends at step {end}, beyond {MAX_STEP}")]
    TooLate {
        /// The entry.
        index: usize,
        /// Its end step.
        end: u64,
    },
    /// Two faults' windows overlap.
    #[error("fault schedule: faults[{first}] and faults[{second}] overlap (steps {from}..{to})")]
    Overlap {
        /// The earlier entry (index in the file).
        first: usize,
        /// The later entry.
        second: usize,
        /// First overlapping step.
        from: u32,
        /// End of the overlap (exclusive).
        to: u32,
    },
}

impl FaultSchedule {
    /// Parses and checks a schedule.
    pub fn from_toml_str(text: &str) -> Result<Self, FaultError> {
        Self::parse(text, None)
    }

    /// Reads, parses and checks a schedule file.
    pub fn from_file(path: &Path) -> Result<Self, FaultError> {
        let text = std::fs::read_to_string(path).map_err(|source| FaultError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, Some(path))
    }

    fn parse(text: &str, path: Option<&Path>) -> Result<Self, FaultError> {
        let s: FaultSchedule = toml::from_str(text).map_err(|e| FaultError::Parse {
            path: path.map(Path::to_path_buf),
            message: e.to_string(),
        })?;
        s.checked()
    }

    /// Checks durations, ends and overlaps; returns the schedule sorted by `at_step`.
    pub fn checked(self) -> Result<Self, FaultError> {
        for (index, f) in self.faults.iter().enumerate() {
            if f.duration_steps == 0 {
                return Err(FaultError::ZeroDuration {
                    index,
                    kind: f.kind.name(),
                });
            }
            let end = u64::from(f.at_step) + u64::from(f.duration_steps);
            if end > u64::from(MAX_STEP) {
                return Err(FaultError::TooLate { index, end });
            }
        }
        let mut order: Vec<usize> = (0..self.faults.len()).collect();
        order.sort_by_key(|&i| (self.faults[i].at_step, i));
        for w in order.windows(2) {
            let (a, b) = (self.faults[w[0]], self.faults[w[1]]);
            if b.at_step < a.end_step() {
                return Err(FaultError::Overlap {
                    first: w[0],
                    second: w[1],
                    from: b.at_step,
                    to: a.end_step().min(b.end_step()),
                });
            }
        }
        let faults = order.into_iter().map(|i| self.faults[i]).collect();
        Ok(Self { faults })
    }

    /// The fault active at `step`, if any.
    pub fn active_at(&self, step: u32) -> Option<&Fault> {
        self.faults.iter().find(|f| f.active_at(step))
    }

    /// The fault that starts at `step`, if any.
    pub fn starting_at(&self, step: u32) -> Option<&Fault> {
        self.faults.iter().find(|f| f.at_step == step)
    }

    /// A random schedule for soak runs: `count` faults of random kinds (uniform over
    /// [`FaultKind::ALL`]) at random, disjoint steps in `[first_step, last_step)`, each lasting
    /// 1..=`max_duration` steps. Deterministic in `seed`. Fewer faults are placed when the range is
    /// too short.
    pub fn random(
        seed: u64,
        count: usize,
        first_step: u32,
        last_step: u32,
        max_duration: u32,
    ) -> Self {
        let mut rng = SplitMix64(seed);
        let mut faults: Vec<Fault> = Vec::with_capacity(count);
        let max_duration = max_duration.max(1);
        let span = last_step.saturating_sub(first_step);
        for _ in 0..count.saturating_mul(8) {
            if faults.len() >= count || span == 0 {
                break;
            }
            let kind = FaultKind::ALL[(rng.next() % FaultKind::ALL.len() as u64) as usize];
            let at_step = first_step + (rng.next() % u64::from(span)) as u32;
            let duration_steps = 1 + (rng.next() % u64::from(max_duration)) as u32;
            let f = Fault {
                kind,
                at_step,
                duration_steps,
            };
            // Leave a gap of at least the longest duration between faults, so each is resolved
            // (or its episode ended) before the next.
            let clear = faults.iter().all(|g| {
                f.end_step().saturating_add(max_duration) <= g.at_step
                    || g.end_step().saturating_add(max_duration) <= f.at_step
            });
            if clear {
                faults.push(f);
            }
        }
        faults.sort_by_key(|f| f.at_step);
        Self { faults }
    }
}

/// Where an episode's schedule comes from: none, one file for every episode, or a random
/// schedule per episode (soak runs) derived from a seed and the episode id, so that the twin and
/// the daemon, given the same plan, agree without exchanging anything.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum FaultPlan {
    /// No faults.
    #[default]
    None,
    /// The same schedule in every episode.
    Fixed(FaultSchedule),
    /// `count` random faults per episode in steps `[first_step, last_step)`.
    Random {
        /// Base seed.
        seed: u64,
        /// Faults per episode.
        count: usize,
        /// First step a fault may start at.
        first_step: u32,
        /// End of the range.
        last_step: u32,
        /// Longest fault, steps.
        max_duration: u32,
    },
}

impl FaultPlan {
    /// The schedule of episode `episode_id`.
    pub fn schedule_for(&self, episode_id: u64) -> FaultSchedule {
        match self {
            FaultPlan::None => FaultSchedule::default(),
            FaultPlan::Fixed(s) => s.clone(),
            FaultPlan::Random {
                seed,
                count,
                first_step,
                last_step,
                max_duration,
            } => FaultSchedule::random(
                seed ^ episode_id.wrapping_mul(0x9E37_79B9_7F4A_7C15),
                *count,
                *first_step,
                *last_step,
                *max_duration,
            ),
        }
    }

    /// Parses the command-line forms `FILE.toml` (`--faults`) or `random:SEED[:COUNT]`
    /// (`--faults random:7:2`: two random faults per episode in steps 5..60, up to 4 steps long).
    pub fn parse(arg: &str) -> Result<Self, FaultError> {
        if let Some(rest) = arg.strip_prefix("random:") {
            let mut it = rest.split(':');
            let bad = |what: &str| FaultError::Parse {
                path: None,
                message: format!("--faults {arg:?}: {what} (expected random:SEED[:COUNT])"),
            };
            let seed = it
                .next()
                .and_then(|v| v.parse::<u64>().ok())
                .ok_or_else(|| bad("SEED is not an integer"))?;
            let count = match it.next() {
                Some(v) => v
                    .parse::<usize>()
                    .map_err(|_| bad("COUNT is not an integer"))?,
                None => 1,
            };
            if it.next().is_some() {
                return Err(bad("too many fields"));
            }
            return Ok(FaultPlan::Random {
                seed,
                count,
                first_step: 5,
                last_step: 60,
                max_duration: 4,
            });
        }
        Ok(FaultPlan::Fixed(FaultSchedule::from_file(Path::new(arg))?))
    }

    /// The command-line form of this plan for a child process (`None` for no faults), writing a
    /// fixed schedule to `dir` when needed.
    pub fn to_arg(&self, dir: &Path) -> Result<Option<String>, FaultError> {
        match self {
            FaultPlan::None => Ok(None),
            FaultPlan::Random { seed, count, .. } => Ok(Some(format!("random:{seed}:{count}"))),
            FaultPlan::Fixed(s) => {
                let path = dir.join("faults.toml");
                let text = toml::to_string(s).map_err(|e| FaultError::Parse {
                    path: Some(path.clone()),
                    message: e.to_string(),
                })?;
                std::fs::write(&path, text).map_err(|source| FaultError::Io {
                    path: path.clone(),
                    source,
                })?;
                Ok(Some(path.display().to_string()))
            }
        }
    }
}

/// The hold reason codes that count as detecting a fault of `kind` (a hold for another reason
/// during the fault's window is not its detection).
pub fn detecting_reasons(kind: FaultKind) -> &'static [&'static str] {
    match kind {
        // A frozen camera repeats its sequence number (rejected on arrival as a replay); a
        // dropped one goes stale.
        FaultKind::StaleCamera => &["stale_frame", "sequence", "no_frame_yet"],
        FaultKind::DriverCrash => &["heartbeat_lost", "stale_state"],
        FaultKind::NanState => &["not_finite"],
        FaultKind::NanPolicy => &["nan_policy"],
        FaultKind::MalformedPayload => &["version", "kind", "malformed"],
        FaultKind::Estop => &["estop"],
        FaultKind::GripSlip => &["grip_slip"],
    }
}

/// One fault's outcome, as the deploy summary reports it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultReport {
    /// The fault kind.
    pub kind: FaultKind,
    /// The step it was injected at.
    pub at_step: u32,
    /// Whether the daemon went to hold for a reason that detects this kind.
    pub detected: bool,
    /// The hold's reason (typed reason of the rejection or of the watchdog), if detected.
    pub reason: Option<String>,
    /// From the instant the fault was detectable (bad message arrived; data became older than
    /// its limit; e-stop event received) to the hold command published, ms.
    pub time_to_safe_ms: Option<f64>,
    /// Motion commanded or executed after the detection while the hold lasted, mm (|Δinsert|
    /// summed; rotation as arc length at the wire's surface is not included).
    pub motion_after_fault_mm: f64,
}

/// Attributes the daemon's holds to the scheduled faults. The schedule is used only to label what
/// the daemon detected on its own; no decision reads it.
#[derive(Debug, Clone)]
pub struct FaultLedger {
    faults: Vec<Fault>,
    reports: Vec<FaultReport>,
    grace_steps: u32,
    /// Index of the report whose hold is in force (motion is charged to it).
    open: Option<usize>,
}

impl FaultLedger {
    /// A ledger for one episode's schedule. A hold up to `grace_steps` after a fault's window
    /// still counts (a stale limit of k periods detects k steps late by definition).
    pub fn new(schedule: &FaultSchedule, grace_steps: u32) -> Self {
        Self {
            faults: schedule.faults.clone(),
            reports: schedule
                .faults
                .iter()
                .map(|f| FaultReport {
                    kind: f.kind,
                    at_step: f.at_step,
                    detected: false,
                    reason: None,
                    time_to_safe_ms: None,
                    motion_after_fault_mm: 0.0,
                })
                .collect(),
            grace_steps,
            open: None,
        }
    }

    /// The daemon went to hold at `step` for `reason`; the fault was detectable at
    /// `detectable_ns` and the hold command went out at `safe_ns`.
    pub fn on_hold(&mut self, step: u32, reason: &str, detectable_ns: u64, safe_ns: u64) {
        for (i, f) in self.faults.iter().enumerate() {
            let r = &mut self.reports[i];
            if r.detected {
                continue;
            }
            // A worn gripper slips at the next advancing command after its step, whenever that is.
            let window_end = if f.kind == FaultKind::GripSlip {
                u32::MAX
            } else {
                f.end_step().saturating_add(self.grace_steps)
            };
            if step >= f.at_step
                && step <= window_end
                && detecting_reasons(f.kind).contains(&reason)
            {
                r.detected = true;
                r.reason = Some(reason.to_string());
                r.time_to_safe_ms = Some(safe_ns.saturating_sub(detectable_ns) as f64 / 1e6);
                self.open = Some(i);
                return;
            }
        }
    }

    /// The daemon left the hold.
    pub fn on_resume(&mut self) {
        self.open = None;
    }

    /// Motion commanded or executed (|Δinsert| mm) while a detected fault's hold is in force.
    pub fn on_motion(&mut self, insert_mm_abs: f64) {
        if let Some(i) = self.open
            && insert_mm_abs.is_finite()
        {
            self.reports[i].motion_after_fault_mm += insert_mm_abs.abs();
        }
    }

    /// The reports, in schedule order.
    pub fn reports(&self) -> &[FaultReport] {
        &self.reports
    }
}

/// SplitMix64: a small deterministic generator for schedules (not for statistics).
#[derive(Debug, Clone)]
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_kind() {
        let mut text = String::new();
        for (i, k) in FaultKind::ALL.iter().enumerate() {
            text.push_str(&format!(
                "[[faults]]\nkind = \"{}\"\nat_step = {}\nduration_steps = 2\n",
                k.name(),
                10 * i + 3
            ));
        }
        let s = FaultSchedule::from_toml_str(&text).unwrap();
        let kinds: Vec<_> = s.faults.iter().map(|f| f.kind).collect();
        assert_eq!(kinds, FaultKind::ALL.to_vec());
        assert!(s.faults.iter().all(|f| f.duration_steps == 2));
        assert_eq!(s.active_at(4).map(|f| f.kind), Some(FaultKind::StaleCamera));
        assert!(s.active_at(5).is_none());
        assert_eq!(
            s.starting_at(13).map(|f| f.kind),
            Some(FaultKind::DriverCrash)
        );
    }

    #[test]
    fn issue_example_parses() {
        let s = FaultSchedule::from_toml_str(
            "[[faults]]\nkind = \"stale_camera\"   # comment\nat_step = 12\nduration_steps = 4\n",
        )
        .unwrap();
        assert_eq!(
            s.faults,
            vec![Fault {
                kind: FaultKind::StaleCamera,
                at_step: 12,
                duration_steps: 4
            }]
        );
    }

    #[test]
    fn empty_file_is_an_empty_schedule() {
        assert!(FaultSchedule::from_toml_str("").unwrap().faults.is_empty());
    }

    #[test]
    fn unknown_key_kind_and_missing_field_are_refused() {
        for (text, needle) in [
            (
                "[[faults]]\nkind = \"estop\"\nat_step = 1\ncolour = 3\n",
                "colour",
            ),
            ("[[faults]]\nkind = \"meteor\"\nat_step = 1\n", "meteor"),
            ("[[faults]]\nkind = \"estop\"\n", "at_step"),
            ("[[faults]]\nkind = \"estop\"\nat_step = -1\n", "at_step"),
            ("[[fault]]\nkind = \"estop\"\nat_step = 1\n", "fault"),
        ] {
            match FaultSchedule::from_toml_str(text) {
                Err(FaultError::Parse { message, .. }) => {
                    assert!(message.contains(needle), "{needle}: {message}")
                }
                other => panic!("{text:?}: {other:?}"),
            }
        }
    }

    #[test]
    fn zero_duration_late_and_overlapping_faults_are_refused() {
        assert!(matches!(
            FaultSchedule::from_toml_str(
                "[[faults]]\nkind = \"estop\"\nat_step = 1\nduration_steps = 0\n"
            ),
            Err(FaultError::ZeroDuration {
                index: 0,
                kind: "estop"
            })
        ));
        assert!(matches!(
            FaultSchedule::from_toml_str(
                "[[faults]]\nkind = \"estop\"\nat_step = 999999\nduration_steps = 5\n"
            ),
            Err(FaultError::TooLate { index: 0, .. })
        ));
        let e = FaultSchedule::from_toml_str(
            "[[faults]]\nkind = \"nan_state\"\nat_step = 10\nduration_steps = 3\n\
             [[faults]]\nkind = \"estop\"\nat_step = 12\n",
        )
        .unwrap_err();
        assert!(
            matches!(
                e,
                FaultError::Overlap {
                    first: 0,
                    second: 1,
                    from: 12,
                    to: 13
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn schedule_is_sorted_by_step() {
        let s = FaultSchedule::from_toml_str(
            "[[faults]]\nkind = \"estop\"\nat_step = 30\n[[faults]]\nkind = \"nan_policy\"\nat_step = 5\n",
        )
        .unwrap();
        assert_eq!(s.faults[0].kind, FaultKind::NanPolicy);
    }

    #[test]
    fn missing_file_names_the_path() {
        let e = FaultSchedule::from_file(Path::new("/nonexistent/faults.toml")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/faults.toml"));
    }

    #[test]
    fn random_schedules_are_valid_deterministic_and_cover_every_kind() {
        let a = FaultSchedule::random(7, 3, 5, 200, 4);
        assert_eq!(a, FaultSchedule::random(7, 3, 5, 200, 4));
        assert_ne!(a, FaultSchedule::random(8, 3, 5, 200, 4));
        assert_eq!(a.clone().checked().unwrap(), a);
        let mut seen = std::collections::BTreeSet::new();
        for seed in 0..200 {
            let s = FaultSchedule::random(seed, 2, 5, 100, 4);
            assert!(!s.faults.is_empty());
            for f in &s.faults {
                assert!(f.at_step >= 5 && f.at_step < 100 && (1..=4).contains(&f.duration_steps));
                seen.insert(f.kind);
            }
            s.checked().unwrap();
        }
        assert_eq!(seen.len(), FaultKind::ALL.len());
    }
    #[test]
    fn the_ledger_attributes_holds_by_reason_and_window() {
        let s = FaultSchedule::from_toml_str(
            "[[faults]]\nkind = \"stale_camera\"\nat_step = 5\nduration_steps = 3\n\
             [[faults]]\nkind = \"nan_policy\"\nat_step = 20\n",
        )
        .unwrap();
        let mut l = FaultLedger::new(&s, 4);
        // A hold for another reason inside the window is not a detection.
        l.on_hold(6, "low_confidence", 0, 1);
        assert!(!l.reports()[0].detected);
        l.on_hold(8, "stale_frame", 1_000_000, 1_250_000);
        let r = &l.reports()[0];
        assert!(r.detected);
        assert_eq!(r.reason.as_deref(), Some("stale_frame"));
        assert_eq!(r.time_to_safe_ms, Some(0.25));
        l.on_motion(0.0);
        l.on_motion(-0.5);
        assert_eq!(l.reports()[0].motion_after_fault_mm, 0.5);
        l.on_resume();
        l.on_motion(3.0);
        assert_eq!(l.reports()[0].motion_after_fault_mm, 0.5);
        // Out of its window: not detected.
        l.on_hold(30, "nan_policy", 0, 0);
        assert!(!l.reports()[1].detected);
        l.on_hold(20, "nan_policy", 10, 20);
        assert!(l.reports()[1].detected);
    }

    #[test]
    fn every_kind_has_detecting_reasons() {
        for k in FaultKind::ALL {
            assert!(!detecting_reasons(k).is_empty());
        }
    }
    #[test]
    fn plans_parse_and_roundtrip() {
        let p = FaultPlan::parse("random:7:2").unwrap();
        let a = p.schedule_for(3);
        assert_eq!(a, p.schedule_for(3));
        assert_eq!(a.faults.len(), 2);
        assert_ne!(a, p.schedule_for(4));
        assert!(FaultPlan::parse("random:x").is_err());
        assert!(FaultPlan::parse("random:1:2:3").is_err());
        let dir = std::env::temp_dir().join(format!("vlpr-faultplan-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fixed = FaultPlan::Fixed(
            FaultSchedule::from_toml_str(
                "[[faults]]\nkind = \"grip_slip\"\nat_step = 4\nduration_steps = 2\n",
            )
            .unwrap(),
        );
        let arg = fixed.to_arg(&dir).unwrap().unwrap();
        assert_eq!(FaultPlan::parse(&arg).unwrap(), fixed);
        assert_eq!(
            FaultPlan::parse("random:5")
                .unwrap()
                .to_arg(&dir)
                .unwrap()
                .as_deref(),
            Some("random:5:1")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
