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
        let mut order: Vec<(usize, &Fault)> = self.faults.iter().enumerate().collect();
        order.sort_by_key(|&(i, f)| (f.at_step, i));
        for w in order.windows(2) {
            let &[(ia, a), (ib, b)] = w else { continue };
            if b.at_step < a.end_step() {
                return Err(FaultError::Overlap {
                    first: ia,
                    second: ib,
                    from: b.at_step,
                    to: a.end_step().min(b.end_step()),
                });
            }
        }
        let faults = order.into_iter().map(|(_, &f)| f).collect();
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
            let kind = FaultKind::ALL
                .get((rng.next() % FaultKind::ALL.len() as u64) as usize)
                .copied()
                .unwrap_or(FaultKind::ALL[0]);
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
    /// Whether the daemon recorded a detection of it: a hold, or (when a hold was already in
    /// force) a detection event, for a reason that detects this kind, inside its window.
    pub detected: bool,
    /// The detection's reason (typed reason of the rejection or of the watchdog), if detected.
    pub reason: Option<String>,
    /// From the instant the fault was detectable (bad message arrived; data became older than
    /// its limit; e-stop event received) to the hold command published, ms; 0 when a hold
    /// command was already in force at that instant.
    pub time_to_safe_ms: Option<f64>,
    /// Insertion (|Δinsert| summed, mm, by the robot's encoder in its state stream) of every
    /// command whose execution the robot reported finished at or after the instant the fault
    /// became detectable, up to the daemon's resume (commands sent after the resume are not
    /// counted). A command sent before that instant but finished after it counts in full.
    pub motion_after_fault_mm: f64,
    /// Insertion the daemon commanded (|Δinsert| summed, mm) in commands it published at or
    /// after the instant the fault became detectable, up to its resume.
    pub commanded_after_fault_mm: f64,
}

/// What is charged to a detected fault.
#[derive(Debug, Clone, Copy)]
struct Charge {
    /// The instant the fault became detectable, ns.
    from_ns: u64,
    /// The last command sequence number sent before the daemon resumed; `None` while holding.
    until_seq: Option<u64>,
}

/// Attributes the daemon's detections to the scheduled faults. The schedule is used only to label
/// what the daemon detected on its own (and, for `grip_slip`, which of the daemon's own commands
/// could have slipped); no decision reads it.
#[derive(Debug, Clone)]
pub struct FaultLedger {
    faults: Vec<Fault>,
    reports: Vec<FaultReport>,
    charges: Vec<Option<Charge>>,
    /// Per fault: the robot steps of the advancing commands the robot executed at or after its
    /// step (only `grip_slip` uses them), at most `duration_steps`.
    advances: Vec<Vec<u32>>,
    /// Per fault: whether the daemon injected it itself (`nan_policy`: the policy ran in its
    /// window).
    injected_here: Vec<bool>,
    /// The robot's own step counter (`RobotState::commands_executed`) in its last accepted
    /// state: the clock fault schedules count in (commands the robot never received, dropped from
    /// a full queue, do not advance it).
    robot_steps: u32,
    grace_steps: u32,
}

impl FaultLedger {
    /// A ledger for one episode's schedule. A detection up to `grace_steps` after a fault's window
    /// still counts (a stale limit of k periods detects k steps late by definition).
    pub fn new(schedule: &FaultSchedule, grace_steps: u32) -> Self {
        let n = schedule.faults.len();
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
                    commanded_after_fault_mm: 0.0,
                })
                .collect(),
            charges: vec![None; n],
            advances: vec![Vec::new(); n],
            injected_here: vec![false; n],
            robot_steps: 0,
            grace_steps,
        }
    }

    /// The steps during which a detection of fault `i` counts, if the fault can have happened yet.
    /// A worn gripper slips on the next `duration_steps` advancing commands from its step on, so
    /// its window runs from the first of them to the last plus the grace.
    fn window(&self, i: usize) -> Option<(u32, u32)> {
        let f = self.faults.get(i)?;
        if f.kind == FaultKind::GripSlip {
            let a = self.advances.get(i)?;
            let first = *a.first()?;
            let last = if a.len() as u32 >= f.duration_steps {
                a.last()
                    .map_or(u32::MAX, |s| s.saturating_add(self.grace_steps))
            } else {
                u32::MAX
            };
            Some((first, last))
        } else {
            Some((f.at_step, f.end_step().saturating_add(self.grace_steps)))
        }
    }

    /// The daemon detected `reason` when it had sent `step` commands in the episode; the fault was
    /// detectable at `detectable_ns` and the safe state (a hold command) was in force from
    /// `safe_ns`. Credits the first undetected fault whose window holds the step and whose kind the
    /// reason detects; returns whether one was credited. The step is the robot's own counter for
    /// the faults the robot injects (its last accepted state reported `r` commands taken up; the
    /// window holds it when `r + 1 >= from` — the robot's next message may be the fault — and
    /// `r <= to`): holds sent to a driver that died, or dropped from a full queue, do not advance
    /// it. `nan_policy`, which the daemon injects by its own count, uses `step`.
    pub fn on_detection(
        &mut self,
        step: u32,
        reason: &str,
        detectable_ns: u64,
        safe_ns: u64,
    ) -> bool {
        for i in 0..self.faults.len() {
            // `reports` and `charges` have one entry per fault (`new`).
            let (Some(f), Some(rep)) = (self.faults.get(i), self.reports.get(i)) else {
                continue;
            };
            if rep.detected || !detecting_reasons(f.kind).contains(&reason) {
                continue;
            }
            let kind = f.kind;
            let Some((from, to)) = self.window(i) else {
                continue;
            };
            let inside = if kind == FaultKind::NanPolicy {
                step >= from && step <= to
            } else {
                let r = self.robot_steps;
                r.saturating_add(1) >= from && r <= to
            };
            if inside
                && let (Some(r), Some(charge)) = (self.reports.get_mut(i), self.charges.get_mut(i))
            {
                r.detected = true;
                r.reason = Some(reason.to_string());
                r.time_to_safe_ms = Some(safe_ns.saturating_sub(detectable_ns) as f64 / 1e6);
                *charge = Some(Charge {
                    from_ns: detectable_ns,
                    until_seq: None,
                });
                return true;
            }
        }
        false
    }

    /// The daemon published a command at `sent_ns`, commanding `insert_mm` of insertion (0 for a
    /// hold).
    pub fn on_command(&mut self, sent_ns: u64, insert_mm: f64) {
        let insert = if insert_mm.is_finite() {
            insert_mm.abs()
        } else {
            0.0
        };
        for (charge, report) in self.charges.iter().zip(self.reports.iter_mut()) {
            if let Some(c) = charge
                && c.until_seq.is_none()
                && sent_ns >= c.from_ns
            {
                report.commanded_after_fault_mm += insert;
            }
        }
    }

    /// The daemon injected a fault of `kind` at `step` (only `nan_policy` is injected by the
    /// daemon).
    pub fn on_injected(&mut self, kind: FaultKind, step: u32) {
        for (f, inj) in self.faults.iter().zip(self.injected_here.iter_mut()) {
            if f.kind == kind && f.active_at(step) {
                *inj = true;
            }
        }
    }

    /// The daemon resumed; `last_seq` is the last command it sent while holding.
    pub fn on_resume(&mut self, last_seq: u64) {
        for c in self.charges.iter_mut().flatten() {
            c.until_seq.get_or_insert(last_seq);
        }
    }

    /// The robot reported (in a state sampled at `state_ns`) that it finished command `seq`,
    /// moving `insert_mm` by its encoder, and that it has taken up `robot_steps` commands in the
    /// episode (the finished one included).
    pub fn on_executed(&mut self, seq: u64, state_ns: u64, insert_mm: f64, robot_steps: u32) {
        self.robot_steps = self.robot_steps.max(robot_steps);
        let robot_step = robot_steps.saturating_sub(1);
        for (f, a) in self.faults.iter().zip(self.advances.iter_mut()) {
            if f.kind == FaultKind::GripSlip
                && insert_mm > 0.0
                && robot_steps > 0
                && robot_step >= f.at_step
                && (a.len() as u32) < f.duration_steps
            {
                a.push(robot_step);
            }
        }
        if !insert_mm.is_finite() {
            return;
        }
        for (c, r) in self.charges.iter().zip(self.reports.iter_mut()) {
            if let Some(c) = c
                && state_ns >= c.from_ns
                && c.until_seq.is_none_or(|u| seq <= u)
            {
                r.motion_after_fault_mm += insert_mm.abs();
            }
        }
    }

    /// Every report, in schedule order (faults never reached included).
    pub fn reports(&self) -> &[FaultReport] {
        &self.reports
    }

    /// The faults the episode reached: detected ones, and the others whose step the robot
    /// reached by its own account (it reported executing `at_step` commands and went on, or
    /// exactly `at_step` when the episode did not end there by the robot's own procedure end: a
    /// driver that died reaches no later step, however many holds the daemon sent it); for
    /// `grip_slip`, an advancing command at or after its step that the robot reported executing;
    /// for `nan_policy`, the daemon's own injection. `ended_by_robot`: the robot ended the
    /// procedure itself (success, step limit), so a fault due at its last step never came.
    pub fn reached(&self, ended_by_robot: bool) -> Vec<FaultReport> {
        let per_fault = self.faults.iter().zip(&self.reports);
        let state = self.advances.iter().zip(&self.injected_here);
        per_fault
            .zip(state)
            .filter(|&((f, report), (advances, &injected))| {
                report.detected
                    || match f.kind {
                        FaultKind::GripSlip => !advances.is_empty(),
                        FaultKind::NanPolicy => injected,
                        _ => {
                            let (at, r) = (f.at_step, self.robot_steps);
                            at < r || (at == r && !ended_by_robot)
                        }
                    }
            })
            .map(|((_, report), _)| report.clone())
            .collect()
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
    fn the_ledger_attributes_detections_by_reason_and_window() {
        let s = FaultSchedule::from_toml_str(
            "[[faults]]\nkind = \"stale_camera\"\nat_step = 5\nduration_steps = 3\n\
             [[faults]]\nkind = \"nan_policy\"\nat_step = 20\n",
        )
        .unwrap();
        let mut l = FaultLedger::new(&s, 4);
        // The robot has taken up 6 commands.
        l.on_executed(6, 0, 0.0, 6);
        // A detection for another reason inside the window is not this fault's.
        assert!(!l.on_detection(6, "low_confidence", 0, 1));
        assert!(!l.reports()[0].detected);
        assert!(l.on_detection(8, "stale_frame", 1_000_000, 1_250_000));
        let r = &l.reports()[0];
        assert!(r.detected);
        assert_eq!(r.reason.as_deref(), Some("stale_frame"));
        assert_eq!(r.time_to_safe_ms, Some(0.25));
        // Once credited, a fault is not credited again.
        assert!(!l.on_detection(9, "stale_frame", 2_000_000, 2_000_000));
        // nan_policy: by the daemon's count. Out of its window: not detected; inside: detected.
        assert!(!l.on_detection(30, "nan_policy", 0, 0));
        assert!(!l.reports()[1].detected);
        assert!(l.on_detection(20, "nan_policy", 10, 20));
        assert!(l.reports()[1].detected);
        assert_eq!(l.reached(false).len(), 2);
    }

    #[test]
    fn robot_faults_count_in_the_robots_own_steps() {
        let s = FaultSchedule::from_toml_str(
            "[[faults]]\nkind = \"estop\"\nat_step = 5\nduration_steps = 2\n\
             [[faults]]\nkind = \"nan_policy\"\nat_step = 20\n",
        )
        .unwrap();
        let mut l = FaultLedger::new(&s, 3);
        // Not reached before the robot took up 5 commands, however many the daemon sent (a dead
        // driver, a full queue).
        l.on_executed(10, 0, 0.0, 3);
        assert!(l.reached(false).is_empty());
        assert!(!l.on_detection(40, "estop", 0, 0), "robot at 3 of 5");
        // Its next message may carry the fault: credited from robot step 4 on.
        l.on_executed(11, 0, 0.0, 4);
        let mut early = l.clone();
        assert!(
            early.on_detection(60, "estop", 0, 0),
            "the daemon's count does not matter"
        );
        // Up to the window's end plus the grace, in the robot's steps.
        l.on_executed(12, 0, 0.0, 11);
        assert!(!l.clone().on_detection(0, "estop", 0, 0));
        let mut edge = FaultLedger::new(&s, 3);
        edge.on_executed(1, 0, 0.0, 10);
        assert!(edge.on_detection(0, "estop", 0, 0));
        // Reached: at its step only when the robot did not end the episode there.
        let mut end = FaultLedger::new(&s, 3);
        end.on_executed(1, 0, 0.0, 5);
        assert_eq!(end.reached(false).len(), 1);
        assert!(end.reached(true).is_empty());
        end.on_executed(2, 0, 0.0, 6);
        assert_eq!(end.reached(true).len(), 1);
        // A stale report does not move the robot's counter back.
        end.on_executed(3, 0, 0.0, 2);
        assert_eq!(end.reached(true).len(), 1);
        // nan_policy counts once the daemon injected it, inside its window only.
        end.on_injected(FaultKind::NanPolicy, 19);
        assert_eq!(end.reached(true).len(), 1);
        end.on_injected(FaultKind::NanPolicy, 20);
        assert_eq!(end.reached(true).len(), 2);
    }

    #[test]
    fn the_ledger_charges_motion_from_the_detectable_instant_to_the_resume() {
        let s = FaultSchedule::from_toml_str(
            "[[faults]]\nkind = \"estop\"\nat_step = 5\nduration_steps = 3\n",
        )
        .unwrap();
        let mut l = FaultLedger::new(&s, 4);
        // Before any detection nothing is charged.
        l.on_command(900, 2.0);
        l.on_executed(10, 950, 2.0, 5);
        assert!(l.on_detection(5, "estop", 1_000, 1_010));
        // A command sent before the fault but reported finished after it counts in full.
        l.on_executed(11, 1_005, -1.5, 6);
        // A report sampled before the instant does not.
        l.on_executed(12, 999, 3.0, 7);
        // Commanded motion after the instant counts as commanded.
        l.on_command(1_020, 0.5);
        l.on_command(1_030, 0.0);
        l.on_resume(14);
        // Motion of a command sent while holding, reported after the resume, still counts;
        // commands after the resume do not.
        l.on_executed(14, 2_000, 0.25, 8);
        l.on_executed(15, 2_100, 3.0, 9);
        l.on_command(2_050, 3.0);
        let r = &l.reports()[0];
        assert_eq!(r.motion_after_fault_mm, 1.75);
        assert_eq!(r.commanded_after_fault_mm, 0.5);
        // Non-finite reports are ignored.
        l.on_executed(13, 1_100, f64::NAN, 9);
        assert_eq!(l.reports()[0].motion_after_fault_mm, 1.75);
    }

    #[test]
    fn a_grip_slip_window_follows_the_advancing_commands() {
        let s = FaultSchedule::from_toml_str(
            "[[faults]]\nkind = \"grip_slip\"\nat_step = 5\nduration_steps = 2\n",
        )
        .unwrap();
        let mut l = FaultLedger::new(&s, 3);
        // Retractions, holds, and an advance before its step: no slip can have happened.
        l.on_executed(1, 0, 2.0, 5);
        for k in 6..10u32 {
            l.on_executed(u64::from(k), 0, -1.0, k);
        }
        assert!(l.reached(false).is_empty());
        assert!(!l.on_detection(8, "grip_slip", 0, 0));
        // An advance executed as the robot's step 9.
        l.on_executed(10, 0, 2.0, 10);
        assert_eq!(l.reached(false).len(), 1);
        l.on_executed(11, 0, 0.0, 11);
        l.on_executed(12, 0, 1.0, 13);
        // The window ends 3 steps after the second advance (robot step 12).
        let mut late = l.clone();
        late.on_executed(13, 0, 0.0, 16);
        assert!(!late.on_detection(0, "grip_slip", 0, 0));
        l.on_executed(13, 0, 0.0, 15);
        assert!(l.on_detection(0, "grip_slip", 0, 0));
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
