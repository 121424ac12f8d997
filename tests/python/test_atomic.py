"""Writers killed mid-way leave the old file or the new one, never a half-written one."""

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vlpr_bridge.atomic import atomic_path, atomic_write_text

KILL_MID_WRITE = """
import os, signal, sys
from vlpr_bridge.atomic import atomic_path
with atomic_path(sys.argv[1]) as tmp:
    with open(tmp, "w") as f:
        f.write("new-half")
        f.flush()
    os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_killed_writer_leaves_the_old_file(tmp_path: Path) -> None:
    dest = tmp_path / "policy.safetensors"
    dest.write_text("old")
    r = subprocess.run([sys.executable, "-c", KILL_MID_WRITE, str(dest)], check=False)
    assert r.returncode == -signal.SIGKILL
    assert dest.read_text() == "old"
    atomic_write_text(dest, "new")
    assert dest.read_text() == "new"


def test_an_exception_leaves_the_old_file_and_no_temp(tmp_path: Path) -> None:
    dest = tmp_path / "config.json"
    dest.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(dest) as tmp:
        tmp.write_text("half")
        raise RuntimeError("writer failed")
    assert dest.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["config.json"]


KILL_BETWEEN_PAIR = """
import sys, os, signal
from pathlib import Path
import numpy as np
from vlpr_bridge import train
out = Path(sys.argv[1])
train.write_checkpoint_pair(out, 1, lambda p: Path(p).write_text("agent-1"), {"x": np.arange(3)})
real = train.atomic_write_text
def killed(dest, text):
    if Path(dest).name == train.CHECKPOINT_POINTER:
        os.kill(os.getpid(), signal.SIGKILL)
    return real(dest, text)
train.atomic_write_text = killed
train.write_checkpoint_pair(out, 2, lambda p: Path(p).write_text("agent-2"), {"x": np.arange(4)})
"""


def test_the_checkpoint_and_buffer_are_one_pair(tmp_path: Path) -> None:
    from vlpr_bridge import train

    r = subprocess.run([sys.executable, "-c", KILL_BETWEEN_PAIR, str(tmp_path)], check=False)
    assert r.returncode == -signal.SIGKILL
    ptr = train.read_checkpoint_pointer(tmp_path)
    assert ptr is not None and ptr["step"] == 1
    assert (tmp_path / ptr["checkpoint"]).read_text() == "agent-1"
    np.testing.assert_array_equal(np.load(tmp_path / ptr["buffer"])["x"], np.arange(3))
    # a completed write replaces the pair and removes the old one
    train.write_checkpoint_pair(tmp_path, 3, lambda p: Path(p).write_text("agent-3"), {"x": np.arange(5)})
    ptr = train.read_checkpoint_pointer(tmp_path)
    assert ptr is not None and ptr["step"] == 3
    assert not (tmp_path / "checkpoint-1.pt").exists() and not (tmp_path / "buffer-1.npz").exists()
    assert json.loads((tmp_path / train.CHECKPOINT_POINTER).read_text())["buffer"] == "buffer-3.npz"
