"""vlpr_bridge.robot against the Rust daemon: e-stop, latch, reset and status over iceoryx2.

The daemon binary is the one `make test` builds (`cargo build --workspace --release --all-targets`).
It runs idle (no twin, no procedure): the e-stop and the status service work without an episode.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from vlpr_bridge import VlprError
from vlpr_bridge.robot import DaemonStatus, RobotClient, RobotError, RobotTimeout

ROOT = Path(__file__).resolve().parents[2]
DAEMON = ROOT / "target" / "release" / "vlpr-daemon"
POLICY = ROOT / "policies" / "sac-oracle-mixed" / "policy.safetensors"


def test_status_layout_matches_the_protocol() -> None:
    # DaemonStatus: 80 bytes of fields, then 64 bytes of reason (docs/protocol.md).
    assert ctypes.sizeof(DaemonStatus) == 144
    assert DaemonStatus.reason.offset == 80
    assert DaemonStatus.rejected.offset == 72


def test_bad_namespace_is_a_typed_error() -> None:
    with pytest.raises(RobotError, match="namespace"):
        RobotClient("has space")
    assert issubclass(RobotError, VlprError)
    assert issubclass(RobotTimeout, RobotError)


@pytest.fixture()
def daemon():
    if not DAEMON.exists():
        pytest.fail(f"{DAEMON} is missing: run `cargo build --workspace --release --all-targets` first")
    ns = f"pytest-robot-{os.getpid()}"
    proc = subprocess.Popen(
        [str(DAEMON), "--policy", str(POLICY), "--anatomy", "coronary", "--state", "ground-truth",
         "--namespace", ns],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        yield ns, proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_estop_latches_until_reset(daemon) -> None:
    ns, proc = daemon
    with RobotClient(ns) as robot:
        first = robot.wait_for(lambda s: s.state == "idle", timeout_s=20.0)
        assert first.rejected == 0
        # The daemon listens: the stop reaches one listener.
        deadline = time.monotonic() + 5
        while robot.estop() < 1:
            assert time.monotonic() < deadline, "no daemon listener on the e-stop service"
            time.sleep(0.05)
        robot.wait_for(lambda s: s.state == "estop", timeout_s=5.0)
        # Latched: it stays in estop with no further events.
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:
            s = robot.poll()
            if s is not None:
                assert s.state == "estop", s
            time.sleep(0.01)
        assert robot.reset() >= 1
        s = robot.wait_for(lambda s: s.state == "idle", timeout_s=5.0)
        assert s.reason == ""
    assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""


def test_cli_estop_reaches_the_python_status(daemon) -> None:
    ns, _ = daemon
    with RobotClient(ns) as robot:
        robot.wait_for(lambda s: s.state == "idle", timeout_s=20.0)
        out = subprocess.run([str(DAEMON), "estop", "--namespace", ns], capture_output=True, text=True, timeout=30)
        assert out.returncode == 0, out.stderr
        robot.wait_for(lambda s: s.state == "estop", timeout_s=5.0)
        out = subprocess.run([str(DAEMON), "estop", "--reset", "--namespace", ns], capture_output=True, text=True,
                             timeout=30)
        assert out.returncode == 0, out.stderr
        robot.wait_for(lambda s: s.state == "idle", timeout_s=5.0)


def test_wait_for_times_out_with_a_typed_error() -> None:
    with RobotClient(f"pytest-nodaemon-{os.getpid()}") as robot:
        assert robot.estop() == 0  # nobody listens
        with pytest.raises(RobotTimeout):
            robot.wait_for(lambda s: True, timeout_s=0.1)
