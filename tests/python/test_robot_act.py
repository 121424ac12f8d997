"""The Rust policy runtime (`vlpr-robot --example act`) matches torch within 1e-5 on every shipped policy."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from conftest import REPO, example_bin
from vlpr_bridge.envs import make_env
from vlpr_bridge.policy_io import load_policy

POLICIES = sorted((REPO / "policies").glob("*/policy.safetensors"))


def _observations(policy, obs_mode: str = "route") -> np.ndarray:
    """Real states (in the policy's observation mode) from short rollouts of the policy on each
    reference anatomy, plus random ones."""
    rows = []
    for env_id in ("vlpr/Coronary-v0", "vlpr/Carotid-v0", "vlpr/Renal-v0"):
        env = make_env(env_id, obs=obs_mode)
        obs, _ = env.reset(seed=11)
        for _ in range(20):
            rows.append(obs.copy())
            obs, _, term, trunc, _ = env.step(policy.act(obs[None])[0])
            if term or trunc:
                obs, _ = env.reset(seed=12)
    rng = np.random.default_rng(0)
    rand = rng.normal(0.0, 1.0, size=(64, rows[0].shape[0])).astype(np.float32)
    return np.concatenate([np.stack(rows).astype(np.float32), rand, np.zeros((1, rand.shape[1]), np.float32)])


@pytest.mark.slow
@pytest.mark.parametrize("path", POLICIES, ids=[p.parent.name for p in POLICIES])
def test_rust_runtime_matches_torch(tmp_path, path):
    policy, meta = load_policy(path)
    obs = _observations(policy, meta["obs_mode"])
    np.save(tmp_path / "obs.npy", obs)
    out = tmp_path / "act.npy"
    cmd = [example_bin("act"),
           "--policy", str(path), "--obs", str(tmp_path / "obs.npy"), "--out", str(out)]
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, check=True)
    info = json.loads(res.stdout.strip().splitlines()[-1])
    assert info["n"] == obs.shape[0]
    rust = np.load(out)
    torch_actions = policy.act(obs)
    assert rust.shape == (obs.shape[0], 2) and rust.dtype == np.float32
    err = float(np.max(np.abs(rust - torch_actions)))
    assert err <= 1e-5, err


def test_rust_runtime_refuses_a_wrong_width(tmp_path):
    np.save(tmp_path / "obs.npy", np.zeros((3, 7), np.float32))
    cmd = [example_bin("act"),
           "--policy", str(POLICIES[0]), "--obs", str(tmp_path / "obs.npy"), "--out", str(tmp_path / "o.npy")]
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    assert res.returncode != 0
    assert "columns" in res.stderr
    assert not (tmp_path / "o.npy").exists()
