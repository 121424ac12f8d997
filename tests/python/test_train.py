"""Smoke runs of each training algorithm (a few hundred steps), export, reload, evaluation, bench."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import vlpr_bridge as vb
from vlpr_bridge import policy_io
from vlpr_bridge.sac import SAC, SACConfig, SuccessReplayBuffer

HERE = Path(__file__).parent


def run_module(mod: str, *args: str, timeout: int = 240) -> str:
    env = os.environ | {"PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-m", mod, *args], capture_output=True, text=True, timeout=timeout, env=env)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    return r.stdout


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["sac", "td3", "ddpg", "ppo"])
def test_smoke_training_exports(algo: str, tmp_path: Path) -> None:
    out = tmp_path / algo
    args = ["--algo", algo, "--context", "oracle", "--env", "vlpr/Mixed-v0", "--steps", "256", "--seed", "1", "--out", str(out),
            "--num-envs", "4", "--learning-starts", "64", "--batch-size", "32", "--buffer-size", "5000", "--no-progress"]
    last = run_module("vlpr_bridge.train", *args).strip().splitlines()[-1]
    assert json.loads(last)["algo"] == algo
    pol, meta = policy_io.load_policy(out / "policy.safetensors")
    assert meta["algo"] == algo and meta["layout"] == "local" and meta["layout_version"] == vb.LOCAL_LAYOUT_VERSION
    assert json.loads(meta["obs_names"]) == list(vb.LOCAL_OBS_NAMES)
    assert json.loads(meta["action_scale"])["max_translate_mm"] > 0
    a = pol.act(np.zeros((3, vb.LOCAL_OBS_DIM), np.float32))
    assert a.shape == (3, 2) and np.all(np.abs(a) <= 1.0)
    assert (out / "progress.csv").exists() and any((out / "tb").rglob("events.*"))
    if algo == "sac":
        resumed = run_module("vlpr_bridge.train", *[x if x != "256" else "320" for x in args], "--resume").strip().splitlines()[-1]
        assert json.loads(resumed)["steps"] == 320
        cfg = json.loads((out / "config.json").read_text())
        assert cfg["args"]["seed"] == 1 and cfg["args"]["reward_config"] is None and cfg["package_version"] == vb.__version__
        assert "[risk]" in cfg["reward_toml"] and "episode" in cfg["sim_config"] and "git_commit" in cfg
        env = os.environ | {"PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])}
        bad = [x if x != "1" else "2" for x in args]  # another --seed
        r = subprocess.run([sys.executable, "-m", "vlpr_bridge.train", *bad, "--resume"], capture_output=True, text=True,
                           timeout=240, env=env)
        assert r.returncode != 0 and "differ" in r.stderr


@pytest.mark.slow
def test_model_context_training(tmp_path: Path) -> None:
    out = tmp_path / "model"
    run_module("vlpr_bridge.train", "--algo", "sac", "--context", "model", "--classifier", "tiny_classifier:TinyClassifier",
               "--env", "vlpr/Renal-v0", "--steps", "128", "--num-envs", "2", "--learning-starts", "64", "--batch-size", "32",
               "--buffer-size", "2000", "--out", str(out), "--no-progress")
    assert (out / "policy.safetensors").exists()
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(str(out / "tb"))
    ea.Reload()
    agreement = [e.value for e in ea.Scalars("context/model_oracle_agreement")]
    assert agreement and all(0.0 <= a <= 1.0 for a in agreement)


def test_exported_sac_policy_reloads_with_identical_actions(tmp_path: Path) -> None:
    torch.manual_seed(0)
    agent = SAC(vb.OBS_DIM, 2, SACConfig())
    path = policy_io.export_policy(tmp_path / "p.safetensors", agent.actor.export_linears(), activation="relu", output="tanh",
                                   algo="sac", env_id="vlpr/Mixed-v0", context="oracle", steps=0)
    pol, _ = policy_io.load_policy(path)
    obs = np.random.default_rng(0).normal(size=(64, vb.OBS_DIM)).astype(np.float32)
    np.testing.assert_array_equal(pol.act(obs), agent.act(obs, deterministic=True))


def test_layout_mismatch_is_refused(tmp_path: Path) -> None:
    from safetensors.torch import load_file, save_file

    agent = SAC(vb.OBS_DIM, 2, SACConfig())
    path = policy_io.export_policy(tmp_path / "p.safetensors", agent.actor.export_linears(), activation="relu", output="tanh",
                                   algo="sac", env_id="vlpr/Mixed-v0", context="oracle", steps=0)
    meta = policy_io.read_metadata(path) | {"layout_version": "999"}
    save_file(load_file(str(path)), str(path), metadata=meta)
    with pytest.raises(vb.InvalidConfig, match="layout"):
        policy_io.load_policy(path)


def test_success_biased_replay_fraction() -> None:
    buf = SuccessReplayBuffer(1000, 3, 2, num_envs=2, seed=0)
    for _ in range(50):
        buf.add(np.zeros((2, 3)), np.zeros((2, 2)), np.array([1.0, 0.0]), np.zeros((2, 3)), np.zeros(2))
    buf.end_episode(0, success=True)  # env 0's 50 transitions (reward 1) join the success pool
    buf.end_episode(1, success=False)
    b = buf.sample(1000, 0.3)
    # 30% from successes plus half of the uniform 70%.
    assert abs(b["rew"].mean() - (0.3 + 0.7 * 0.5)) < 0.06
    assert buf.sample(100, 0.0)["rew"].shape == (100,)


@pytest.mark.slow
def test_evaluate_expert_json() -> None:
    last = run_module("vlpr_bridge.evaluate", "--policy", "expert", "--env", "vlpr/Coronary-v0", "--trials", "2", "--seed", "5000", "--json")
    r = json.loads(last.strip().splitlines()[-1])
    for k in ("env", "policy", "trials", "successes", "success_rate", "steps_mean", "steps_std", "contact_fraction", "peak_force_n"):
        assert k in r
    assert r["trials"] == 2


@pytest.mark.slow
def test_bench_json() -> None:
    last = run_module("vlpr_bridge.bench", "--envs", "4", "--steps", "50")
    r = json.loads(last.strip().splitlines()[-1])
    assert r["raw_env_steps_per_s"] > 0 and r["vector_env_steps_per_s"] > 0


def test_evaluate_return_follows_context_and_reward_config(tmp_path) -> None:
    from vlpr_bridge import evaluate

    base = evaluate.run("expert", "vlpr/Coronary-v0", 1, 5000, "oracle")
    assert base["successes"] == 1 and base["context"] == "oracle"
    cfg = tmp_path / "reward.toml"
    cfg.write_text("[terminal]\nsuccess_bonus = 0.0\nfailure_penalty = 50.0\n")
    no_bonus = evaluate.run("expert", "vlpr/Coronary-v0", 1, 5000, "oracle", str(cfg))
    assert no_bonus["return_mean"] == pytest.approx(base["return_mean"] - 50.0, abs=1e-9)
    assert evaluate.run("expert", "vlpr/Coronary-v0", 1, 5000, "static")["return_mean"] != base["return_mean"]
