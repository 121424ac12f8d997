//! iceoryx2 transport: one node per process, one publish-subscribe service per payload type, all
//! under a namespace (`vlpr/<namespace>/<service>`), so that parallel deployments never meet.
//!
//! Services are opened with identical settings on both sides (queue depth per payload type, safe
//! overflow: a slow subscriber loses the oldest sample, never blocks the publisher). Dropping the
//! [`Bus`] and its ports removes this process's resources; [`cleanup_dead_nodes`] removes what a
//! killed process left behind (iceoryx2 keeps it under the temp dir and `/dev/shm/iox2_*`).

use crate::protocol::{MsgHeader, PROTOCOL_VERSION, Payload, now_ns};
use core::mem::MaybeUninit;
use iceoryx2::prelude::*;
use std::time::Duration;

/// A transport failure, naming the operation and the service.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The node could not be created.
    #[error("iceoryx2 node {name:?}: {message}")]
    Node {
        /// Node name.
        name: String,
        /// Cause.
        message: String,
    },
    /// A service could not be opened or created.
    #[error("iceoryx2 service {service:?}: {message}")]
    Service {
        /// Full service name.
        service: String,
        /// Cause.
        message: String,
    },
    /// A port (publisher/subscriber) could not be created.
    #[error("iceoryx2 port on {service:?}: {message}")]
    Port {
        /// Full service name.
        service: String,
        /// Cause.
        message: String,
    },
    /// Loaning, sending or receiving failed.
    #[error("iceoryx2 {op} on {service:?}: {message}")]
    Transfer {
        /// `loan`, `send` or `receive`.
        op: &'static str,
        /// Full service name.
        service: String,
        /// Cause.
        message: String,
    },
    /// The process was asked to terminate (SIGINT/SIGTERM).
    #[error("termination requested")]
    Terminated,
}

/// How long opening a service retries the failures of two processes creating it at once. Two
/// seconds were not always enough with ten deploys starting together on two busy cores (a Table I
/// sweep, session 17); a peer's creation that has not finished in ten seconds is not a race.
const SERVICE_RETRY: Duration = Duration::from_secs(10);

/// `open` (an iceoryx2 `open_or_create`) retried while it fails with an error that `transient`
/// accepts, 5 ms apart, for up to [`SERVICE_RETRY`]. Two processes opening a new service at once can
/// both find it missing, and the one that loses the race to create it then fails to open it while
/// the other is still creating it (iceoryx2's `open_or_create` race, seen under load when the
/// daemon and the twin start together): those failures pass once the creator is done.
pub(crate) fn open_retrying<T, E>(
    mut open: impl FnMut() -> Result<T, E>,
    transient: impl Fn(&E) -> bool,
) -> Result<T, E> {
    let deadline = std::time::Instant::now() + SERVICE_RETRY;
    loop {
        match open() {
            Err(e) if transient(&e) && std::time::Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(5));
            }
            r => return r,
        }
    }
}

/// Whether a publish-subscribe `open_or_create` failure is another process's creation of the same
/// service still in progress (retrying succeeds), not a mismatch or a lack of resources.
fn is_transient(
    e: &iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError,
) -> bool {
    use iceoryx2::service::builder::publish_subscribe::{
        PublishSubscribeCreateError as C, PublishSubscribeOpenError as O,
        PublishSubscribeOpenOrCreateError as E,
    };
    matches!(
        e,
        E::SystemInFlux
            | E::PublishSubscribeOpenError(
                O::DoesNotExist | O::HangsInCreation | O::Interrupt | O::IsMarkedForDestruction
            )
            | E::PublishSubscribeCreateError(
                C::AlreadyExists
                    | C::IsBeingCreatedByAnotherInstance
                    | C::HangsInCreation
                    | C::Interrupt
            )
    )
}

/// The same for an event service's `open_or_create`.
pub(crate) fn is_transient_event(
    e: &iceoryx2::service::builder::event::EventOpenOrCreateError,
) -> bool {
    use iceoryx2::service::builder::event::{
        EventCreateError as C, EventOpenError as O, EventOpenOrCreateError as E,
    };
    matches!(
        e,
        E::SystemInFlux
            | E::EventOpenError(O::DoesNotExist | O::HangsInCreation | O::Interrupt)
            | E::EventCreateError(
                C::AlreadyExists | C::IsBeingCreatedByAnotherInstance | C::Interrupt
            )
    )
}

/// The process's iceoryx2 node and namespace.
pub struct Bus {
    node: Node<ipc::Service>,
    namespace: String,
}

impl std::fmt::Debug for Bus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bus")
            .field("namespace", &self.namespace)
            .finish_non_exhaustive()
    }
}

/// A valid namespace: 1..=48 characters of `[A-Za-z0-9_-]`.
pub fn validate_namespace(ns: &str) -> Result<(), IpcError> {
    if ns.is_empty()
        || ns.len() > 48
        || !ns
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
    {
        return Err(IpcError::Service {
            service: ns.into(),
            message: "namespace must be 1-48 characters of [A-Za-z0-9_-]".into(),
        });
    }
    Ok(())
}

impl Bus {
    /// Creates the node `name` for services under `vlpr/<namespace>/`. SIGINT and SIGTERM are turned
    /// into [`IpcError::Terminated`] by [`Bus::wait`], so that every exit path drops the ports.
    pub fn new(name: &str, namespace: &str) -> Result<Self, IpcError> {
        validate_namespace(namespace)?;
        // iceoryx2 warns on stderr that no config file exists; the defaults are what we use.
        set_log_level(LogLevel::Error);
        let err = |message: String| IpcError::Node {
            name: name.into(),
            message,
        };
        let node_name = NodeName::new(name).map_err(|e| err(format!("{e:?}")))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<ipc::Service>()
            .map_err(|e| err(format!("{e:?}")))?;
        Ok(Self {
            node,
            namespace: namespace.into(),
        })
    }

    /// The iceoryx2 node (for services other than publish-subscribe: the e-stop events).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// The namespace.
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// Full service name of a payload type.
    pub fn service_name<T: Payload>(&self) -> String {
        format!("vlpr/{}/{}", self.namespace, T::SERVICE)
    }

    fn service<T: Payload>(
        &self,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        IpcError,
    > {
        let full = self.service_name::<T>();
        let err = |message: String| IpcError::Service {
            service: full.clone(),
            message,
        };
        let name = ServiceName::new(&full).map_err(|e| err(format!("{e:?}")))?;
        open_retrying(
            || {
                self.node
                    .service_builder(&name)
                    .publish_subscribe::<T>()
                    .max_publishers(4)
                    .max_subscribers(8)
                    .history_size(0)
                    .subscriber_max_buffer_size(T::QUEUE)
                    .enable_safe_overflow(true)
                    .open_or_create()
            },
            is_transient,
        )
        .map_err(|e| err(format!("{e:?}")))
    }

    /// A publisher of `T`.
    pub fn publisher<T: Payload>(&self) -> Result<Pub<T>, IpcError> {
        let service = self.service::<T>()?;
        let full = self.service_name::<T>();
        let port = service
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| IpcError::Port {
                service: full.clone(),
                message: format!("{e:?}"),
            })?;
        Ok(Pub {
            port,
            service: full,
            sequence: 0,
        })
    }

    /// A subscriber of `T`.
    pub fn subscriber<T: Payload>(&self) -> Result<Sub<T>, IpcError> {
        let service = self.service::<T>()?;
        let full = self.service_name::<T>();
        let port = service
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::Port {
                service: full.clone(),
                message: format!("{e:?}"),
            })?;
        Ok(Sub {
            port,
            service: full,
        })
    }

    /// Sleeps up to `dt`; [`IpcError::Terminated`] once SIGINT or SIGTERM arrived.
    pub fn wait(&self, dt: Duration) -> Result<(), IpcError> {
        self.node.wait(dt).map_err(|_| IpcError::Terminated)
    }
}

/// A typed publisher that stamps the header (version, kind, sequence, timestamp).
pub struct Pub<T: Payload> {
    port: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    service: String,
    sequence: u64,
}

impl<T: Payload> std::fmt::Debug for Pub<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pub")
            .field("service", &self.service)
            .field("sequence", &self.sequence)
            .finish_non_exhaustive()
    }
}

/// Zeroes a loaned, uninitialised payload in place and hands it out initialised.
fn zeroed_in_place<T: Payload>(slot: &mut MaybeUninit<T>) -> &mut T {
    #[allow(unsafe_code)]
    // SAFETY: `Payload` guarantees that the all-zero bit pattern is a valid `T`, so after
    // `write_bytes(0, 1)` over exactly one `T` the slot is initialised.
    unsafe {
        slot.as_mut_ptr().write_bytes(0, 1);
        slot.assume_init_mut()
    }
}

impl<T: Payload> Pub<T> {
    /// The sequence number of the last message sent (0 before the first).
    pub fn sequence(&self) -> u64 {
        self.sequence
    }

    /// The full service name.
    pub fn service(&self) -> &str {
        &self.service
    }

    /// Loans a sample (`loan_uninit`), zeroes it in shared memory, lets `fill` write the payload
    /// in place (no copy of large payloads through the stack), stamps the header and sends it.
    /// Returns the sequence number.
    pub fn send_with(&mut self, fill: impl FnOnce(&mut T)) -> Result<u64, IpcError> {
        let mut sample = self.port.loan_uninit().map_err(|e| IpcError::Transfer {
            op: "loan",
            service: self.service.clone(),
            message: format!("{e:?}"),
        })?;
        let payload = zeroed_in_place(sample.payload_mut());
        fill(payload);
        self.sequence += 1;
        *payload.header_mut() = MsgHeader {
            version: PROTOCOL_VERSION,
            kind: T::KIND as u32,
            sequence: self.sequence,
            timestamp_ns: now_ns(),
        };
        #[allow(unsafe_code)]
        // SAFETY: `zeroed_in_place` initialised the payload above.
        let sample = unsafe { sample.assume_init() };
        sample.send().map_err(|e| IpcError::Transfer {
            op: "send",
            service: self.service.clone(),
            message: format!("{e:?}"),
        })?;
        Ok(self.sequence)
    }

    /// As [`Pub::send_with`], then lets `tamper` change the stamped payload (header included)
    /// before it is sent: fault injection of wrong-version or wrong-size payloads, and of a frozen
    /// camera that repeats its last header. Normal senders never call this.
    pub fn send_tampered(
        &mut self,
        fill: impl FnOnce(&mut T),
        tamper: impl FnOnce(&mut T),
    ) -> Result<u64, IpcError> {
        let mut sample = self.port.loan_uninit().map_err(|e| IpcError::Transfer {
            op: "loan",
            service: self.service.clone(),
            message: format!("{e:?}"),
        })?;
        let payload = zeroed_in_place(sample.payload_mut());
        fill(payload);
        self.sequence += 1;
        *payload.header_mut() = MsgHeader {
            version: PROTOCOL_VERSION,
            kind: T::KIND as u32,
            sequence: self.sequence,
            timestamp_ns: now_ns(),
        };
        tamper(payload);
        #[allow(unsafe_code)]
        // SAFETY: `zeroed_in_place` initialised the payload above.
        let sample = unsafe { sample.assume_init() };
        sample.send().map_err(|e| IpcError::Transfer {
            op: "send",
            service: self.service.clone(),
            message: format!("{e:?}"),
        })?;
        Ok(self.sequence)
    }

    /// Sends a payload whose header is taken as it is (used to inject malformed payloads in tests
    /// and fault injection; normal senders use [`Pub::send_with`]).
    pub fn send_raw(&mut self, value: T) -> Result<(), IpcError> {
        let sample = self.port.loan_uninit().map_err(|e| IpcError::Transfer {
            op: "loan",
            service: self.service.clone(),
            message: format!("{e:?}"),
        })?;
        sample
            .write_payload(value)
            .send()
            .map_err(|e| IpcError::Transfer {
                op: "send",
                service: self.service.clone(),
                message: format!("{e:?}"),
            })?;
        Ok(())
    }
}

/// A received sample (a zero-copy view into shared memory).
pub type Received<T> = iceoryx2::sample::Sample<ipc::Service, T, ()>;

/// A typed subscriber.
pub struct Sub<T: Payload> {
    port: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    service: String,
}

impl<T: Payload> std::fmt::Debug for Sub<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sub")
            .field("service", &self.service)
            .finish_non_exhaustive()
    }
}

impl<T: Payload> Sub<T> {
    /// The full service name.
    pub fn service(&self) -> &str {
        &self.service
    }

    /// The next queued sample, if any.
    pub fn receive(&self) -> Result<Option<Received<T>>, IpcError> {
        self.port.receive().map_err(|e| IpcError::Transfer {
            op: "receive",
            service: self.service.clone(),
            message: format!("{e:?}"),
        })
    }

    /// The newest queued sample, dropping older ones; `skipped` counts the dropped ones.
    pub fn latest(&self, skipped: &mut u64) -> Result<Option<Received<T>>, IpcError> {
        let mut last = None;
        while let Some(s) = self.receive()? {
            if last.is_some() {
                *skipped += 1;
            }
            last = Some(s);
        }
        Ok(last)
    }
}

/// Removes the iceoryx2 resources of processes that died without cleaning up (killed with
/// SIGKILL, crashed). Returns (cleaned, failed).
pub fn cleanup_dead_nodes() -> Result<(u64, u64), IpcError> {
    set_log_level(LogLevel::Error);
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| IpcError::Node {
            name: "cleanup".into(),
            message: format!("{e:?}"),
        })?;
    let state = node.blocking_cleanup_dead_nodes(Duration::from_millis(200));
    Ok((state.cleanups, state.failed_cleanups))
}

#[cfg(test)]
mod tests {
    use super::open_retrying;

    /// A transient failure is retried until the open succeeds; any other failure is returned at
    /// once; a failure that stays transient is returned after the retry time.
    #[test]
    fn open_retrying_retries_only_transient_failures() {
        let mut calls = 0;
        let r: Result<u32, &str> = open_retrying(
            || {
                calls += 1;
                if calls < 4 { Err("busy") } else { Ok(7) }
            },
            |e| *e == "busy",
        );
        assert_eq!((r, calls), (Ok(7), 4));
        let mut calls = 0;
        let r: Result<u32, &str> = open_retrying(
            || {
                calls += 1;
                Err("incompatible")
            },
            |e| *e == "busy",
        );
        assert_eq!((r, calls), (Err("incompatible"), 1));
        let t = std::time::Instant::now();
        let r: Result<u32, &str> = open_retrying(|| Err("busy"), |e| *e == "busy");
        assert_eq!(r, Err("busy"));
        assert!(t.elapsed() >= super::SERVICE_RETRY);
    }
}
