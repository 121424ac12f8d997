//! The daemon's two safety seams.
//!
//! 1. [`ArrivalGate::admit`] is the ONE place where received data is checked: every sample the
//!    daemon takes from a subscriber passes through it before anything reads its fields. It rejects
//!    a wrong protocol version or message kind, a size field out of range, a non-finite or
//!    out-of-range value, a sequence number that goes backwards, and data of another episode, with
//!    a typed [`Rejection`].
//! 2. [`monitor::SafetyMonitor::filter`] ([`filter::SafetyFilter`], a clarabel QP) is the ONE place
//!    where the policy's action is filtered before the gait; [`monitor::SafetyMonitor`] also holds
//!    the watchdog ([`watchdog`]), the e-stop latch ([`estop`]) and the grip-slip check.
//!
//! What is guaranteed and under which assumptions: `docs/safety.md`.

pub mod estop;
pub mod filter;
pub mod monitor;
pub mod watchdog;

use crate::protocol::{
    ActuatorCommand, CameraFrame, EstopEvent, FRAME_MAX_SIDE_PX, MsgHeader, MsgKind,
    PROTOCOL_VERSION, Payload, Procedure, RobotState, TipTruth,
};

/// Why a received message was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Rejection {
    /// The payload's protocol version is not this build's.
    #[error("{service}: protocol version {got}, expected {expected}")]
    Version {
        /// Service.
        service: &'static str,
        /// Received version.
        got: u32,
        /// This build's version.
        expected: u32,
    },
    /// The header names another message kind.
    #[error("{service}: message kind {got}, expected {expected}")]
    Kind {
        /// Service.
        service: &'static str,
        /// Received kind.
        got: u32,
        /// Expected kind.
        expected: u32,
    },
    /// The sequence number did not increase.
    #[error("{service}: sequence {got} after {last} (replayed or reordered)")]
    Sequence {
        /// Service.
        service: &'static str,
        /// Received.
        got: u64,
        /// Last accepted.
        last: u64,
    },
    /// A message the driver published before its restart was seen: one still queued from the
    /// previous process (after a driver crash), whose sequence numbers are not comparable with the
    /// new process's.
    #[error(
        "{service}: published at {published_ns} ns, before the driver's restart was seen at {not_before_ns} ns (from the previous process)"
    )]
    BeforeRestart {
        /// Service.
        service: &'static str,
        /// The message's publish time.
        published_ns: u64,
        /// When the daemon saw the driver silent and forgot its sequence numbers.
        not_before_ns: u64,
    },
    /// A field is malformed (size, flag, range).
    #[error("{service}: field {field} malformed: {detail}")]
    Malformed {
        /// Service.
        service: &'static str,
        /// Field.
        field: &'static str,
        /// What is wrong.
        detail: String,
    },
    /// A float is NaN or infinite.
    #[error("{service}: field {field} is not finite")]
    NotFinite {
        /// Service.
        service: &'static str,
        /// Field.
        field: &'static str,
    },
}

impl Rejection {
    /// A short machine-readable code for logs.
    pub fn code(&self) -> &'static str {
        match self {
            Self::Version { .. } => "version",
            Self::Kind { .. } => "kind",
            // the same code: a message out of its publisher's order, for the holds and fault reports
            Self::Sequence { .. } | Self::BeforeRestart { .. } => "sequence",
            Self::Malformed { .. } => "malformed",
            Self::NotFinite { .. } => "not_finite",
        }
    }
}

/// A received message, by type.
#[derive(Debug, Clone, Copy)]
pub enum Arrival<'a> {
    /// A camera frame.
    Frame(&'a CameraFrame),
    /// A robot state.
    State(&'a RobotState),
    /// A procedure message.
    Procedure(&'a Procedure),
    /// An e-stop event.
    Estop(&'a EstopEvent),
    /// Privileged tip state (ground-truth mode only).
    Truth(&'a TipTruth),
    /// An actuator command (seen by drivers and monitors).
    Command(&'a ActuatorCommand),
}

/// Last accepted sequence number per service.
#[derive(Debug, Clone, Default)]
pub struct ArrivalGate {
    last_seq: [u64; 8],
    /// Per service: messages published before this time are refused (set by
    /// [`ArrivalGate::reset_sequences`] for the driver's services).
    not_before_ns: [u64; 8],
    /// Messages rejected so far.
    pub rejected: u64,
}

fn finite(service: &'static str, field: &'static str, vals: &[f64]) -> Result<(), Rejection> {
    if vals.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Rejection::NotFinite { service, field })
    }
}

fn flag(service: &'static str, field: &'static str, vals: &[u8]) -> Result<(), Rejection> {
    match vals.iter().find(|&&v| v > 1) {
        None => Ok(()),
        Some(v) => Err(Rejection::Malformed {
            service,
            field,
            detail: format!("boolean byte {v} is neither 0 nor 1"),
        }),
    }
}

impl ArrivalGate {
    /// A gate that has accepted nothing yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets the sequence numbers (a publisher restarted, e.g. a new twin process, numbers its
    /// messages from 1 again), and from now on refuses the driver's frames, states and truth
    /// published before `now_ns`. Those are messages of the dead process still queued in the
    /// subscribers. Admitting one would set the last sequence number back to the old process's
    /// count, and every message of the new one would then be refused as replayed (seen in a soak:
    /// the truth stream of a restarted twin refused for 4 episodes). E-stop events and procedures
    /// are not refused by time: an operator's stop is never dropped.
    ///
    /// A stream that has accepted nothing yet gets no such bound (at start-up the driver's first
    /// frame may well be older than the daemon's first silence check).
    pub fn reset_sequences(&mut self, now_ns: u64) {
        for kind in [MsgKind::CameraFrame, MsgKind::RobotState, MsgKind::TipTruth] {
            let slot = kind as usize % self.last_seq.len();
            if self.last_seq.get(slot).is_some_and(|&s| s > 0)
                && let Some(t) = self.not_before_ns.get_mut(slot)
            {
                *t = now_ns;
            }
        }
        self.last_seq = [0; 8];
    }

    fn header<T: Payload>(&mut self, h: &MsgHeader) -> Result<(), Rejection> {
        let service = T::SERVICE;
        if h.version != PROTOCOL_VERSION {
            return Err(Rejection::Version {
                service,
                got: h.version,
                expected: PROTOCOL_VERSION,
            });
        }
        if h.kind != T::KIND as u32 {
            return Err(Rejection::Kind {
                service,
                got: h.kind,
                expected: T::KIND as u32,
            });
        }
        let slot = T::KIND as usize % self.last_seq.len();
        let not_before_ns = self.not_before_ns.get(slot).copied().unwrap_or(0);
        if h.timestamp_ns < not_before_ns {
            return Err(Rejection::BeforeRestart {
                service,
                published_ns: h.timestamp_ns,
                not_before_ns,
            });
        }
        let last = self.last_seq.get(slot).copied().unwrap_or(0);
        if h.sequence <= last {
            return Err(Rejection::Sequence {
                service,
                got: h.sequence,
                last,
            });
        }
        Ok(())
    }

    fn accept<T: Payload>(&mut self, h: &MsgHeader) {
        let slot = T::KIND as usize % self.last_seq.len();
        if let Some(last) = self.last_seq.get_mut(slot) {
            *last = h.sequence;
        }
    }

    /// Checks one received message; every daemon input goes through here before it is used.
    pub fn admit(&mut self, msg: Arrival<'_>) -> Result<(), Rejection> {
        let r = self.check(msg);
        match r {
            Ok(()) => match msg {
                Arrival::Frame(m) => self.accept::<CameraFrame>(&m.header),
                Arrival::State(m) => self.accept::<RobotState>(&m.header),
                Arrival::Procedure(m) => self.accept::<Procedure>(&m.header),
                Arrival::Estop(m) => self.accept::<EstopEvent>(&m.header),
                Arrival::Truth(m) => self.accept::<TipTruth>(&m.header),
                Arrival::Command(m) => self.accept::<ActuatorCommand>(&m.header),
            },
            Err(_) => self.rejected += 1,
        }
        r
    }

    fn check(&mut self, msg: Arrival<'_>) -> Result<(), Rejection> {
        match msg {
            Arrival::Frame(f) => {
                self.header::<CameraFrame>(&f.header)?;
                let (w, h) = (f.width_px as usize, f.height_px as usize);
                if w == 0 || h == 0 || w > FRAME_MAX_SIDE_PX || h > FRAME_MAX_SIDE_PX {
                    return Err(Rejection::Malformed {
                        service: CameraFrame::SERVICE,
                        field: "width_px/height_px",
                        detail: format!("{w}x{h} outside 1..={FRAME_MAX_SIDE_PX}"),
                    });
                }
                Ok(())
            }
            Arrival::State(s) => {
                let svc = RobotState::SERVICE;
                self.header::<RobotState>(&s.header)?;
                finite(svc, "insertion_mm", &[s.insertion_mm])?;
                finite(svc, "rotation_deg", &[s.rotation_deg])?;
                finite(svc, "carriage_mm", &s.carriage_mm)?;
                finite(svc, "carriage_travel_mm", &[s.carriage_travel_mm])?;
                finite(svc, "axial_force_n", &[s.axial_force_n])?;
                finite(
                    svc,
                    "executed_insert_mm/executed_rotate_deg",
                    &[s.executed_insert_mm, s.executed_rotate_deg],
                )?;
                finite(svc, "wire_motion_mm", &[s.wire_motion_mm])?;
                flag(svc, "gripper_closed", &s.gripper_closed)?;
                flag(svc, "busy", &[s.busy])?;
                if s.carriage_travel_mm <= 0.0
                    || s.carriage_mm
                        .iter()
                        .any(|&c| c < -1e-6 || c > s.carriage_travel_mm + 1e-6)
                {
                    return Err(Rejection::Malformed {
                        service: svc,
                        field: "carriage_mm",
                        detail: format!(
                            "{:?} outside [0, {}]",
                            s.carriage_mm, s.carriage_travel_mm
                        ),
                    });
                }
                Ok(())
            }
            Arrival::Procedure(p) => {
                self.header::<Procedure>(&p.header)?;
                if p.active > 1 {
                    return Err(Rejection::Malformed {
                        service: Procedure::SERVICE,
                        field: "active",
                        detail: format!("{} is neither 0 nor 1", p.active),
                    });
                }
                Ok(())
            }
            Arrival::Estop(e) => {
                self.header::<EstopEvent>(&e.header)?;
                if e.action != 1 && e.action != 2 {
                    return Err(Rejection::Malformed {
                        service: EstopEvent::SERVICE,
                        field: "action",
                        detail: format!("{} is neither 1 (stop) nor 2 (reset)", e.action),
                    });
                }
                Ok(())
            }
            Arrival::Truth(t) => {
                let svc = TipTruth::SERVICE;
                self.header::<TipTruth>(&t.header)?;
                finite(svc, "tip_mm", &t.tip_mm)?;
                finite(svc, "tip_dir", &t.tip_dir)?;
                finite(svc, "bend_dir", &t.bend_dir)?;
                finite(svc, "inserted_mm", &[t.inserted_mm])?;
                Ok(())
            }
            Arrival::Command(c) => {
                let svc = ActuatorCommand::SERVICE;
                self.header::<ActuatorCommand>(&c.header)?;
                if c.mode > 1 {
                    return Err(Rejection::Malformed {
                        service: svc,
                        field: "mode",
                        detail: format!("{} is neither 0 (hold) nor 1 (strokes)", c.mode),
                    });
                }
                if c.n_strokes as usize > c.strokes.len() {
                    return Err(Rejection::Malformed {
                        service: svc,
                        field: "n_strokes",
                        detail: format!("{} > {}", c.n_strokes, c.strokes.len()),
                    });
                }
                finite(svc, "insert_mm/rotate_deg", &[c.insert_mm, c.rotate_deg])?;
                for s in c.strokes() {
                    flag(svc, "strokes.gripper_closed", &s.gripper_closed)?;
                    finite(svc, "strokes.carriage_delta_mm", &s.carriage_delta_mm)?;
                    finite(svc, "strokes.rotate_deg", &[s.rotate_deg])?;
                }
                Ok(())
            }
        }
    }
}

/// Kinds of message the gate handles, for logs.
pub fn kind_name(k: MsgKind) -> &'static str {
    match k {
        MsgKind::CameraFrame => "camera_frame",
        MsgKind::RobotState => "robot_state",
        MsgKind::ActuatorCommand => "actuator_command",
        MsgKind::DaemonStatus => "daemon_status",
        MsgKind::EstopEvent => "estop_event",
        MsgKind::Procedure => "procedure",
        MsgKind::TipTruth => "tip_truth",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> RobotState {
        RobotState {
            header: MsgHeader {
                version: PROTOCOL_VERSION,
                kind: MsgKind::RobotState as u32,
                sequence: 1,
                timestamp_ns: 1,
            },
            episode_id: 1,
            insertion_mm: 10.0,
            rotation_deg: 0.0,
            carriage_mm: [1.0, 0.0],
            carriage_travel_mm: 10.0,
            axial_force_n: 0.0,
            last_command_seq: 0,
            executed_insert_mm: 0.0,
            executed_rotate_deg: 0.0,
            gripper_closed: [1, 0],
            busy: 0,
            reserved: 0,
            commands_executed: 0,
            wire_motion_mm: 0.0,
        }
    }

    #[test]
    fn a_restarted_driver_is_admitted_and_what_the_dead_one_left_queued_is_not() {
        let mut g = ArrivalGate::new();
        let mut s = state();
        s.header.timestamp_ns = 1_000;
        // start-up: silent before anything arrived, then the driver's first (older) state is taken
        g.reset_sequences(5_000);
        assert!(g.admit(Arrival::State(&s)).is_ok());
        for k in 2..=400 {
            s.header.sequence = k;
            s.header.timestamp_ns = 1_000 + k;
            assert!(g.admit(Arrival::State(&s)).is_ok());
        }
        // the driver dies with a message still queued; the daemon sees it silent at t = 10_000
        let mut queued = s;
        queued.header.sequence = 401;
        queued.header.timestamp_ns = 1_401;
        g.reset_sequences(10_000);
        let e = g.admit(Arrival::State(&queued)).unwrap_err();
        assert_eq!(e.code(), "sequence");
        assert!(matches!(e, Rejection::BeforeRestart { .. }), "{e}");
        // the new process numbers from 1 again: admitted, and its successors too
        let mut fresh = state();
        fresh.header.timestamp_ns = 10_500;
        assert!(g.admit(Arrival::State(&fresh)).is_ok());
        fresh.header.sequence = 2;
        fresh.header.timestamp_ns = 10_600;
        assert!(g.admit(Arrival::State(&fresh)).is_ok());
        // a replay within the new process is still refused
        assert_eq!(
            g.admit(Arrival::State(&fresh)).unwrap_err().code(),
            "sequence"
        );
        // e-stop events are never refused by time
        let e = EstopEvent {
            header: MsgHeader {
                version: PROTOCOL_VERSION,
                kind: MsgKind::EstopEvent as u32,
                sequence: 1,
                timestamp_ns: 1,
            },
            action: 1,
            reserved: 0,
            reason: [0; crate::protocol::REASON_BYTES],
        };
        assert!(g.admit(Arrival::Estop(&e)).is_ok());
    }

    #[test]
    fn the_gate_rejects_version_kind_sequence_nan_and_ranges() {
        let mut g = ArrivalGate::new();
        let s = state();
        assert!(g.admit(Arrival::State(&s)).is_ok());
        assert_eq!(g.admit(Arrival::State(&s)).unwrap_err().code(), "sequence");
        let mut v = s;
        v.header.sequence = 2;
        v.header.version = 9;
        assert_eq!(g.admit(Arrival::State(&v)).unwrap_err().code(), "version");
        let mut k = s;
        k.header.sequence = 3;
        k.header.kind = 1;
        assert_eq!(g.admit(Arrival::State(&k)).unwrap_err().code(), "kind");
        let mut n = s;
        n.header.sequence = 4;
        n.insertion_mm = f64::NAN;
        assert_eq!(
            g.admit(Arrival::State(&n)).unwrap_err().code(),
            "not_finite"
        );
        let mut r = s;
        r.header.sequence = 5;
        r.carriage_mm = [11.0, 0.0];
        assert_eq!(g.admit(Arrival::State(&r)).unwrap_err().code(), "malformed");
        let mut b = s;
        b.header.sequence = 6;
        b.gripper_closed = [2, 0];
        assert_eq!(g.admit(Arrival::State(&b)).unwrap_err().code(), "malformed");
        assert_eq!(g.rejected, 6);
        let mut ok = s;
        ok.header.sequence = 7;
        assert!(g.admit(Arrival::State(&ok)).is_ok());
    }
}
