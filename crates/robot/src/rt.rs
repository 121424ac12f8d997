//! Real-time scheduling of the deployed loop.
//!
//! A control step is a fraction of a millisecond of work, but on a loaded machine (the twin
//! rendering on the same cores, a training job beside it) the scheduler can hold the daemon off
//! for several milliseconds, which is what its p99 frame-to-command latency measures. Robot control
//! loops ask the kernel for a real-time policy: [`request_fifo`] puts the calling thread (and the
//! threads it starts afterwards, which inherit it) under `SCHED_FIFO` at the given priority, so it
//! runs as soon as its frame arrives. The loop sleeps between polls, so it cannot starve the
//! machine.
//!
//! The kernel grants it to root, to a process with `CAP_SYS_NICE`, or within the user's `RLIMIT_RTPRIO`
//! (`ulimit -r`, `/etc/security/limits.conf`). When refused the daemon keeps the normal policy and
//! says so (its summary's `scheduling`); it does not stop.

use serde::Serialize;

/// The scheduling policy a thread runs under.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Scheduling {
    /// The normal time-sharing policy (`SCHED_OTHER`).
    #[default]
    Other,
    /// `SCHED_FIFO` at this priority (1–99).
    Fifo(i32),
}

impl std::fmt::Display for Scheduling {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Other => write!(f, "other"),
            Self::Fifo(p) => write!(f, "fifo:{p}"),
        }
    }
}

/// Why a real-time policy was not obtained.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RtError {
    /// The priority is outside `SCHED_FIFO`'s range.
    #[error("real-time priority {0} is outside [1, 99]")]
    Priority(i32),
    /// The kernel refused the policy.
    #[error(
        "SCHED_FIFO priority {priority} refused: {reason} (it needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO of at least {priority}: `ulimit -r`)"
    )]
    Refused {
        /// The priority asked for.
        priority: i32,
        /// The kernel's error.
        reason: String,
    },
    /// Not available on this platform.
    #[error("real-time scheduling is only implemented on Linux")]
    Unsupported,
}

/// Puts the calling thread under `SCHED_FIFO` at `priority` (1–99).
#[cfg(target_os = "linux")]
pub fn request_fifo(priority: i32) -> Result<Scheduling, RtError> {
    if !(1..=99).contains(&priority) {
        return Err(RtError::Priority(priority));
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `sched_setscheduler` reads the `sched_param` it is given and changes only the
    // scheduling attributes of the calling thread (pid 0); it has no memory effects on the program.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(Scheduling::Fifo(priority))
    } else {
        Err(RtError::Refused {
            priority,
            reason: std::io::Error::last_os_error().to_string(),
        })
    }
}

/// Puts the calling thread under `SCHED_FIFO` at `priority` (1–99).
#[cfg(not(target_os = "linux"))]
pub fn request_fifo(priority: i32) -> Result<Scheduling, RtError> {
    if !(1..=99).contains(&priority) {
        return Err(RtError::Priority(priority));
    }
    Err(RtError::Unsupported)
}

/// The calling thread's current policy.
#[cfg(target_os = "linux")]
pub fn current() -> Scheduling {
    // SAFETY: both calls only read the calling thread's (pid 0) scheduling attributes; the
    // `sched_param` they fill is a plain struct owned here.
    #[allow(unsafe_code)]
    let (policy, prio) = unsafe {
        let mut param = libc::sched_param { sched_priority: 0 };
        let policy = libc::sched_getscheduler(0);
        libc::sched_getparam(0, &mut param);
        (policy, param.sched_priority)
    };
    if policy == libc::SCHED_FIFO {
        Scheduling::Fifo(prio)
    } else {
        Scheduling::Other
    }
}

/// The calling thread's current policy.
#[cfg(not(target_os = "linux"))]
pub fn current() -> Scheduling {
    Scheduling::Other
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Out-of-range priorities are refused by name before the kernel is asked. A granted request
    /// is what `current` then reports; a refused one leaves the thread's policy as it was. (Run in
    /// a thread of its own, so the test harness's threads keep their policy.)
    #[test]
    fn fifo_is_granted_or_refused_with_a_reason_and_current_tells() {
        assert_eq!(request_fifo(0), Err(RtError::Priority(0)));
        assert_eq!(request_fifo(100), Err(RtError::Priority(100)));
        let h = std::thread::spawn(|| {
            let before = current();
            match request_fifo(5) {
                Ok(s) => {
                    assert_eq!(s, Scheduling::Fifo(5));
                    assert_eq!(current(), Scheduling::Fifo(5));
                }
                Err(e) => {
                    assert!(e.to_string().contains("priority 5"), "{e}");
                    assert_eq!(current(), before);
                }
            }
        });
        assert!(h.join().is_ok());
        assert_eq!(Scheduling::Fifo(10).to_string(), "fifo:10");
        assert_eq!(Scheduling::Other.to_string(), "other");
    }
}
