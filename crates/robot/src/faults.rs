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
    /// The holding gripper slips: the carriage moves, the wire does not follow.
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
    pub fn random(seed: u64, count: usize, first_step: u32, last_step: u32, max_duration: u32) -> Self {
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
        assert_eq!(s.starting_at(13).map(|f| f.kind), Some(FaultKind::DriverCrash));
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
            ("[[faults]]\nkind = \"estop\"\nat_step = 1\ncolour = 3\n", "colour"),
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
            FaultSchedule::from_toml_str("[[faults]]\nkind = \"estop\"\nat_step = 1\nduration_steps = 0\n"),
            Err(FaultError::ZeroDuration { index: 0, kind: "estop" })
        ));
        assert!(matches!(
            FaultSchedule::from_toml_str("[[faults]]\nkind = \"estop\"\nat_step = 999999\nduration_steps = 5\n"),
            Err(FaultError::TooLate { index: 0, .. })
        ));
        let e = FaultSchedule::from_toml_str(
            "[[faults]]\nkind = \"nan_state\"\nat_step = 10\nduration_steps = 3\n\
             [[faults]]\nkind = \"estop\"\nat_step = 12\n",
        )
        .unwrap_err();
        assert!(matches!(e, FaultError::Overlap { first: 0, second: 1, from: 12, to: 13 }), "{e}");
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
}
