"""Python client of the robot daemon (``vlpr-daemon``): e-stop, reset and status subscription.

It speaks the daemon's iceoryx2 services directly through the iceoryx2 PyPI package (0.10), with
no native code of ours in between, as a driver or an operator console in Python would:

- ``vlpr/<namespace>/safety/estop_event``: an event service; event id 1 = stop, 2 = reset. The
  daemon latches a stop until a reset that arrives after it has seen the stop.
- ``vlpr/<namespace>/daemon/status``: publish-subscribe of the ``DaemonStatus`` payload
  (``#[repr(C)]``, type name ``vlpr::DaemonStatus``, layout in ``docs/protocol.md``).

Example::

    from vlpr_bridge.robot import RobotClient
    with RobotClient("demo") as robot:
        robot.estop()
        status = robot.wait_for(lambda s: s.state == "estop", timeout_s=1.0)
        robot.reset()
"""

from __future__ import annotations

import ctypes
import time
from dataclasses import dataclass
from typing import Callable, Optional

from vlpr_bridge._native import VlprError

__all__ = [
    "DAEMON_STATES",
    "PROTOCOL_VERSION",
    "DaemonStatus",
    "RobotClient",
    "RobotError",
    "RobotTimeout",
    "Status",
]

#: Layout version of the payloads (``PROTOCOL_VERSION`` in ``crates/robot/src/protocol.rs``).
PROTOCOL_VERSION = 2
#: ``DaemonStatus.state`` values, by index.
DAEMON_STATES = ("idle", "running", "hold", "estop")
_KIND_DAEMON_STATUS = 4
_REASON_BYTES = 64
_STOP_EVENT = 1
_RESET_EVENT = 2
# Service limits: identical to the Rust side (crates/robot/src/safety/estop.rs, ipc.rs).
_ESTOP_MAX_EVENT_ID = 7
_ESTOP_MAX_NOTIFIERS = 16
_ESTOP_MAX_LISTENERS = 4
_PS_MAX_PUBLISHERS = 4
_PS_MAX_SUBSCRIBERS = 8
_STATUS_QUEUE = 4


class RobotError(VlprError):
    """A transport error talking to the daemon (service missing, port limits, bad payload)."""


class RobotTimeout(RobotError):
    """No status satisfying the condition arrived within the timeout."""


class _MsgHeader(ctypes.Structure):
    _fields_ = [
        ("version", ctypes.c_uint32),
        ("kind", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("timestamp_ns", ctypes.c_uint64),
    ]


class DaemonStatus(ctypes.Structure):
    """The ``DaemonStatus`` payload, field for field (144 bytes)."""

    _fields_ = [
        ("header", _MsgHeader),
        ("episode_id", ctypes.c_uint64),
        ("step", ctypes.c_uint64),
        ("state", ctypes.c_uint32),
        ("state_source", ctypes.c_uint32),
        ("control_rate_hz", ctypes.c_double),
        ("latency_ms", ctypes.c_double),
        ("confidence", ctypes.c_double),
        ("rejected", ctypes.c_uint64),
        ("reason", ctypes.c_uint8 * _REASON_BYTES),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name the Rust side registers."""
        return "vlpr::DaemonStatus"


@dataclass(frozen=True)
class Status:
    """One daemon status, decoded."""

    sequence: int
    timestamp_ns: int
    episode_id: int
    step: int
    state: str
    state_source: str
    control_rate_hz: float
    latency_ms: float
    confidence: float
    rejected: int
    reason: str


def _decode(raw: DaemonStatus) -> Status:
    if raw.header.version != PROTOCOL_VERSION:
        raise RobotError(
            f"daemon/status: protocol version {raw.header.version}, expected {PROTOCOL_VERSION}"
        )
    if raw.header.kind != _KIND_DAEMON_STATUS:
        raise RobotError(f"daemon/status: message kind {raw.header.kind}, expected {_KIND_DAEMON_STATUS}")
    if raw.state >= len(DAEMON_STATES):
        raise RobotError(f"daemon/status: state {raw.state} is not one of {DAEMON_STATES}")
    reason = bytes(raw.reason).split(b"\0", 1)[0].decode("utf-8", errors="replace")
    return Status(
        sequence=int(raw.header.sequence),
        timestamp_ns=int(raw.header.timestamp_ns),
        episode_id=int(raw.episode_id),
        step=int(raw.step),
        state=DAEMON_STATES[raw.state],
        state_source="ground-truth" if raw.state_source == 1 else "perception",
        control_rate_hz=float(raw.control_rate_hz),
        latency_ms=float(raw.latency_ms),
        confidence=float(raw.confidence),
        rejected=int(raw.rejected),
        reason=reason,
    )


class RobotClient:
    """E-stop, reset and status of the daemon running in ``namespace`` (``--namespace`` of
    ``vlpr-daemon``/``deploy``). Use as a context manager, or call :meth:`close`, so that the
    iceoryx2 ports are released."""

    def __init__(self, namespace: str, *, node_name: str = "vlpr-py-client") -> None:
        try:
            import iceoryx2 as iox2
        except ImportError as e:  # pragma: no cover - iceoryx2 is in requirements-dev.txt
            raise RobotError("the iceoryx2 package (0.10) is not installed: pip install iceoryx2") from e
        if not namespace or len(namespace) > 48 or not all(c.isalnum() or c in "-_" for c in namespace):
            raise RobotError(f"namespace {namespace!r} must be 1-48 characters of [A-Za-z0-9_-]")
        self._iox2 = iox2
        iox2.set_log_level(iox2.LogLevel.Error)
        self.namespace = namespace
        try:
            self._node = (
                iox2.NodeBuilder.new()
                .name(iox2.NodeName.new(node_name))
                .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
                .create(iox2.ServiceType.Ipc)
            )
            estop = (
                self._node.service_builder(iox2.ServiceName.new(f"vlpr/{namespace}/safety/estop_event"))
                .event()
                .max_notifiers(_ESTOP_MAX_NOTIFIERS)
                .max_listeners(_ESTOP_MAX_LISTENERS)
                .event_id_max_value(_ESTOP_MAX_EVENT_ID)
                .open_or_create()
            )
            self._notifier = estop.notifier_builder().create()
            status = (
                self._node.service_builder(iox2.ServiceName.new(f"vlpr/{namespace}/daemon/status"))
                .publish_subscribe(DaemonStatus)
                .max_publishers(_PS_MAX_PUBLISHERS)
                .max_subscribers(_PS_MAX_SUBSCRIBERS)
                .history_size(0)
                .subscriber_max_buffer_size(_STATUS_QUEUE)
                .enable_safe_overflow(True)
                .open_or_create()
            )
            self._subscriber = status.subscriber_builder().create()
        except Exception as e:  # iceoryx2 raises its own exception types
            raise RobotError(f"cannot open the daemon's services in namespace {namespace!r}: {e!r}") from e
        self._last: Optional[Status] = None

    def __enter__(self) -> "RobotClient":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Releases the ports and the node."""
        for name in ("_subscriber", "_notifier"):
            port = getattr(self, name, None)
            if port is not None:
                port.delete()
                setattr(self, name, None)
        self._node = None

    def _notify(self, event_id: int) -> int:
        if self._notifier is None:
            raise RobotError("client is closed")
        try:
            return int(self._notifier.notify_with_custom_event_id(self._iox2.EventId.new(event_id)))
        except Exception as e:
            raise RobotError(f"e-stop notify failed: {e!r}") from e

    def estop(self) -> int:
        """Sends an e-stop; returns the number of listeners notified (0: no daemon listens)."""
        return self._notify(_STOP_EVENT)

    def reset(self) -> int:
        """Sends a reset of the e-stop latch; returns the number of listeners notified."""
        return self._notify(_RESET_EVENT)

    def poll(self) -> Optional[Status]:
        """The newest status received since the last call, or ``None``."""
        if self._subscriber is None:
            raise RobotError("client is closed")
        newest: Optional[Status] = None
        while True:
            try:
                sample = self._subscriber.receive()
            except Exception as e:
                raise RobotError(f"daemon/status receive failed: {e!r}") from e
            if sample is None:
                break
            newest = _decode(sample.payload().contents)
            sample.delete()
        if newest is not None:
            self._last = newest
        return newest

    @property
    def last_status(self) -> Optional[Status]:
        """The newest status seen by :meth:`poll` or :meth:`wait_for`."""
        return self._last

    def wait_for(self, condition: Callable[[Status], bool], *, timeout_s: float = 5.0) -> Status:
        """Polls statuses until one satisfies ``condition``; raises :class:`RobotTimeout`."""
        deadline = time.monotonic() + timeout_s
        while True:
            s = self.poll()
            if s is not None and condition(s):
                return s
            if time.monotonic() >= deadline:
                raise RobotTimeout(
                    f"no daemon status satisfied the condition within {timeout_s} s (last: {self._last})"
                )
            time.sleep(0.002)
