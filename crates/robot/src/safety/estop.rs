//! The emergency stop: an iceoryx2 *event* service, `vlpr/<namespace>/safety/estop_event`, with
//! event id [`STOP_EVENT`] (1) = stop and [`RESET_EVENT`] (2) = reset.
//!
//! An event wakes a listener at once (the daemon waits on it between control steps), carries no
//! payload and is not queued in order: a listener that collects several activations at once sees
//! a set of ids. The daemon's [`EstopLatch`] therefore lets a stop win over a reset collected in
//! the same batch: a reset counts only when it arrives after the daemon has seen the stop (its
//! `daemon/status` shows `estop`). Once latched, the hold stays until an explicit reset; nothing
//! else (fresh data, a new episode, a resume of the watchdog) clears it.
//!
//! Senders: `vlpr-daemon estop [--reset]` and the Python client `vlpr_bridge.robot`, both through
//! [`EstopNotifier`] settings (the service's limits below must match on every side).

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use std::time::Duration;

/// Service name below `vlpr/<namespace>/`.
pub const ESTOP_EVENT_SERVICE: &str = "safety/estop_event";
/// Event id of a stop.
pub const STOP_EVENT: usize = 1;
/// Event id of a reset.
pub const RESET_EVENT: usize = 2;
/// Largest event id of the service.
pub const MAX_EVENT_ID: usize = 7;
/// Most notifiers (operator consoles, CLIs, Python clients) at once.
pub const MAX_NOTIFIERS: usize = 16;
/// Most listeners (the daemon, monitors) at once.
pub const MAX_LISTENERS: usize = 4;

/// A typed e-stop transport error.
#[derive(Debug, thiserror::Error)]
pub enum EstopError {
    /// The event service could not be opened or created.
    #[error("e-stop service {service:?}: {message}")]
    Service {
        /// Full service name.
        service: String,
        /// Cause.
        message: String,
    },
    /// The notifier or listener could not be created.
    #[error("e-stop port on {service:?}: {message}")]
    Port {
        /// Full service name.
        service: String,
        /// Cause.
        message: String,
    },
    /// Sending the event failed.
    #[error("e-stop notify on {service:?}: {message}")]
    Notify {
        /// Full service name.
        service: String,
        /// Cause.
        message: String,
    },
    /// The event was sent but no daemon listens on the service.
    #[error(
        "e-stop {what} on {service:?} reached no listener: is the daemon running in this namespace?"
    )]
    NoListener {
        /// `stop` or `reset`.
        what: &'static str,
        /// Full service name.
        service: String,
    },
    /// Waiting for events failed.
    #[error("e-stop wait on {service:?}: {message}")]
    Wait {
        /// Full service name.
        service: String,
        /// Cause.
        message: String,
    },
}

/// Full service name of the e-stop events in `namespace`.
pub fn service_name(namespace: &str) -> String {
    format!("vlpr/{namespace}/{ESTOP_EVENT_SERVICE}")
}

fn open_service(
    node: &Node<ipc::Service>,
    namespace: &str,
) -> Result<
    (
        iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
        String,
    ),
    EstopError,
> {
    let full = service_name(namespace);
    let err = |message: String| EstopError::Service {
        service: full.clone(),
        message,
    };
    let name = ServiceName::new(&full).map_err(|e| err(format!("{e:?}")))?;
    let factory = crate::ipc::open_retrying(
        || {
            node.service_builder(&name)
                .event()
                .max_notifiers(MAX_NOTIFIERS)
                .max_listeners(MAX_LISTENERS)
                .event_id_max_value(MAX_EVENT_ID)
                .open_or_create()
        },
        crate::ipc::is_transient_event,
    )
    .map_err(|e| err(format!("{e:?}")))?;
    Ok((factory, full))
}

/// What one batch of activations asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EstopSignals {
    /// A stop was received.
    pub stop: bool,
    /// A reset was received.
    pub reset: bool,
    /// Activations with an id that is neither stop nor reset (ignored, counted).
    pub unknown: u64,
}

impl EstopSignals {
    fn add(&mut self, id: usize) {
        match id {
            STOP_EVENT => self.stop = true,
            RESET_EVENT => self.reset = true,
            _ => self.unknown += 1,
        }
    }
}

/// The daemon's end: a listener on the e-stop events.
pub struct EstopListener {
    listener: Listener<ipc::Service>,
    service: String,
}

impl std::fmt::Debug for EstopListener {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EstopListener")
            .field("service", &self.service)
            .finish_non_exhaustive()
    }
}

impl EstopListener {
    /// Opens (or creates) the service and a listener on it.
    pub fn open(node: &Node<ipc::Service>, namespace: &str) -> Result<Self, EstopError> {
        let (factory, service) = open_service(node, namespace)?;
        let listener = factory
            .listener_builder()
            .create()
            .map_err(|e| EstopError::Port {
                service: service.clone(),
                message: format!("{e:?}"),
            })?;
        Ok(Self { listener, service })
    }

    /// Collects the activations that arrived, without blocking.
    pub fn poll(&self) -> Result<EstopSignals, EstopError> {
        let mut s = EstopSignals::default();
        self.listener
            .try_wait(|a| s.add(a.id.as_value()))
            .map_err(|e| EstopError::Wait {
                service: self.service.clone(),
                message: format!("{e:?}"),
            })?;
        Ok(s)
    }

    /// Waits up to `timeout` for an activation (returns at once when one arrives) and collects them.
    /// A timeout under 1 µs polls (the socket layer below reads a zero timeout as "forever").
    pub fn wait(&self, timeout: Duration) -> Result<EstopSignals, EstopError> {
        if timeout < Duration::from_micros(1) {
            return self.poll();
        }
        let mut s = EstopSignals::default();
        self.listener
            .timed_wait(|a| s.add(a.id.as_value()), timeout)
            .map_err(|e| EstopError::Wait {
                service: self.service.clone(),
                message: format!("{e:?}"),
            })?;
        Ok(s)
    }
}

/// The sender's end (CLI, operator console).
pub struct EstopNotifier {
    notifier: Notifier<ipc::Service>,
    service: String,
}

impl std::fmt::Debug for EstopNotifier {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EstopNotifier")
            .field("service", &self.service)
            .finish_non_exhaustive()
    }
}

impl EstopNotifier {
    /// Opens (or creates) the service and a notifier on it.
    pub fn open(node: &Node<ipc::Service>, namespace: &str) -> Result<Self, EstopError> {
        let (factory, service) = open_service(node, namespace)?;
        let notifier = factory
            .notifier_builder()
            .create()
            .map_err(|e| EstopError::Port {
                service: service.clone(),
                message: format!("{e:?}"),
            })?;
        Ok(Self { notifier, service })
    }

    fn send(&self, id: usize) -> Result<usize, EstopError> {
        self.notifier
            .notify_with_custom_event_id(EventId::new(id))
            .map_err(|e| EstopError::Notify {
                service: self.service.clone(),
                message: format!("{e:?}"),
            })
    }

    /// Sends a stop; returns how many listeners were notified (0: no daemon listens).
    pub fn stop(&self) -> Result<usize, EstopError> {
        self.send(STOP_EVENT)
    }

    /// Sends a reset; returns how many listeners were notified.
    pub fn reset(&self) -> Result<usize, EstopError> {
        self.send(RESET_EVENT)
    }
}

/// Usage of `vlpr-daemon estop`.
pub const CLI_USAGE: &str = "vlpr-daemon estop [--reset] [--namespace NS] [--reason TEXT]\n  \
sends an e-stop (or, with --reset, a reset of the latch) to the daemon of namespace NS (default \"default\")";

/// `vlpr-daemon estop [--reset] [--namespace NS]`: sends one stop (or reset) event and returns a
/// line for the operator. `--reason` is accepted for the log line (events carry no payload).
pub fn cli(args: &[String]) -> Result<String, EstopError> {
    let mut namespace = "default".to_string();
    let mut reset = false;
    let mut reason = String::from("cli");
    let mut i = 0;
    let bad = |message: String| EstopError::Service {
        service: ESTOP_EVENT_SERVICE.into(),
        message: format!("{message}\nusage: {CLI_USAGE}"),
    };
    while let Some(arg) = args.get(i) {
        match arg.as_str() {
            "--reset" => {
                reset = true;
                i += 1;
            }
            "--namespace" => {
                namespace = args
                    .get(i + 1)
                    .ok_or_else(|| bad("--namespace needs a value".into()))?
                    .clone();
                i += 2;
            }
            "--reason" => {
                reason = args
                    .get(i + 1)
                    .ok_or_else(|| bad("--reason needs a value".into()))?
                    .clone();
                i += 2;
            }
            other => return Err(bad(format!("unknown argument {other:?}"))),
        }
    }
    crate::ipc::validate_namespace(&namespace).map_err(|e| bad(e.to_string()))?;
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| EstopError::Service {
            service: service_name(&namespace),
            message: format!("{e:?}"),
        })?;
    let notifier = EstopNotifier::open(&node, &namespace)?;
    let (what, n) = if reset {
        ("reset", notifier.reset()?)
    } else {
        ("stop", notifier.stop()?)
    };
    if n == 0 {
        return Err(EstopError::NoListener {
            what,
            service: service_name(&namespace),
        });
    }
    Ok(serde_json::json!({
        "estop": what,
        "namespace": namespace,
        "listeners_notified": n,
        "reason": reason,
    })
    .to_string())
}

/// What a batch did to the latch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LatchChange {
    /// The latch engaged.
    Engaged,
    /// The latch was released by a reset.
    Released,
}

/// The latched e-stop state. Only [`EstopLatch::apply`] with a reset releases it.
#[derive(Debug, Clone, Default)]
pub struct EstopLatch {
    latched: bool,
    since_ns: Option<u64>,
    stops: u64,
    resets: u64,
}

impl EstopLatch {
    /// An unlatched e-stop.
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether the e-stop holds.
    pub fn is_latched(&self) -> bool {
        self.latched
    }

    /// When the current latch engaged, ns.
    pub fn since_ns(&self) -> Option<u64> {
        self.since_ns
    }

    /// Stops and resets received so far.
    pub fn counts(&self) -> (u64, u64) {
        (self.stops, self.resets)
    }

    /// Applies one batch received at `now_ns`. A stop in the batch wins over a reset in the same
    /// batch (their order is unknown); a reset releases only a latch engaged by an earlier batch.
    pub fn apply(&mut self, s: EstopSignals, now_ns: u64) -> Option<LatchChange> {
        if s.stop {
            self.stops += 1;
        }
        if s.reset {
            self.resets += 1;
        }
        if s.stop {
            if self.latched {
                return None;
            }
            self.latched = true;
            self.since_ns = Some(now_ns);
            return Some(LatchChange::Engaged);
        }
        if s.reset && self.latched {
            self.latched = false;
            self.since_ns = None;
            return Some(LatchChange::Released);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stop() -> EstopSignals {
        EstopSignals {
            stop: true,
            ..EstopSignals::default()
        }
    }

    fn reset() -> EstopSignals {
        EstopSignals {
            reset: true,
            ..EstopSignals::default()
        }
    }

    #[test]
    fn the_latch_holds_until_an_explicit_reset() {
        let mut l = EstopLatch::new();
        assert!(!l.is_latched());
        assert_eq!(l.apply(stop(), 10), Some(LatchChange::Engaged));
        assert!(l.is_latched());
        assert_eq!(l.since_ns(), Some(10));
        // Nothing but a reset releases it.
        assert_eq!(l.apply(EstopSignals::default(), 20), None);
        assert_eq!(
            l.apply(
                EstopSignals {
                    unknown: 3,
                    ..EstopSignals::default()
                },
                25
            ),
            None
        );
        assert!(l.is_latched());
        assert_eq!(l.apply(stop(), 30), None);
        assert_eq!(l.since_ns(), Some(10));
        assert_eq!(l.apply(reset(), 40), Some(LatchChange::Released));
        assert!(!l.is_latched());
        assert_eq!(l.counts(), (2, 1));
    }

    #[test]
    fn a_stop_wins_over_a_reset_in_the_same_batch() {
        let mut l = EstopLatch::new();
        let both = EstopSignals {
            stop: true,
            reset: true,
            unknown: 0,
        };
        assert_eq!(l.apply(both, 1), Some(LatchChange::Engaged));
        assert_eq!(l.apply(both, 2), None);
        assert!(l.is_latched());
    }

    #[test]
    fn a_reset_without_a_stop_does_nothing() {
        let mut l = EstopLatch::new();
        assert_eq!(l.apply(reset(), 1), None);
        assert!(!l.is_latched());
    }

    #[test]
    fn events_travel_over_iceoryx2() {
        let ns = format!("estop-test-{}", std::process::id());
        let node = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .unwrap();
        let listener = EstopListener::open(&node, &ns).unwrap();
        let notifier = EstopNotifier::open(&node, &ns).unwrap();
        assert_eq!(listener.poll().unwrap(), EstopSignals::default());
        // A zero timeout returns at once (it does not block forever).
        assert_eq!(
            listener.wait(Duration::ZERO).unwrap(),
            EstopSignals::default()
        );
        assert_eq!(notifier.stop().unwrap(), 1);
        let s = listener.wait(Duration::from_secs(5)).unwrap();
        assert!(s.stop && !s.reset);
        let mut latch = EstopLatch::new();
        assert_eq!(latch.apply(s, 1), Some(LatchChange::Engaged));
        notifier.reset().unwrap();
        let s = listener.wait(Duration::from_secs(5)).unwrap();
        assert!(s.reset && !s.stop);
        assert_eq!(latch.apply(s, 2), Some(LatchChange::Released));
        // Ports and the node are dropped here: iceoryx2 removes the service with its last port.
    }
}
