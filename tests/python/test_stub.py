"""The typed stub `_native.pyi` against the runtime module (mypy.stubtest)."""

import subprocess
import sys


def test_stub_matches_runtime() -> None:
    r = subprocess.run([sys.executable, "-m", "mypy.stubtest", "vlpr_bridge._native"], capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
