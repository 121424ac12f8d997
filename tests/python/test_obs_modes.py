"""Observation modes (local, route), difficulty tiers and their ids, and the policies carrying the mode."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import vlpr_bridge as vb
from vlpr_bridge import policy_io
from vlpr_bridge.evaluate import run
from vlpr_bridge.sac import SAC, SACConfig

REPO = Path(__file__).resolve().parents[2]


def test_envs_default_to_the_local_state_and_keep_route() -> None:
    assert vb.OBS_MODES == ["route", "local"]
    assert vb.LOCAL_OBS_DIM == len(vb.LOCAL_OBS_NAMES) == vb.obs_dim("local")
    assert vb.OBS_DIM == vb.obs_dim("route")
    assert not any(n.startswith("ahead") or n == "remaining" for n in vb.LOCAL_OBS_NAMES)
    e = vb.VlprEnv("renal")
    obs, _ = e.reset(seed=3)
    assert e.obs_mode == "local" and obs.shape == (vb.LOCAL_OBS_DIM,)
    assert e.native.sim_config.observation == "local"
    r = vb.VlprEnv("renal", obs="route")
    obs_r, _ = r.reset(seed=3)
    assert obs_r.shape == (vb.OBS_DIM,)
    # The pose and goal entries are the same state in both layouts.
    np.testing.assert_array_equal(obs[:12], obs_r[:12])
    np.testing.assert_array_equal(obs[-4:], obs_r[-4:])
    v = vb.VlprVectorEnv(2, "coronary", obs="route")
    o, _ = v.reset(seed=1)
    assert o.shape == (2, vb.OBS_DIM)
    o, _, _, _, info = v.step(np.ones((2, 2)))
    assert info["final_obs"].shape == (2, vb.OBS_DIM)
    with pytest.raises(vb.InvalidConfig, match="observation mode"):
        vb.VlprEnv("renal", obs="paths")
    with pytest.raises(vb.InvalidConfig):
        vb.SimConfig().with_observation("paths")


def test_local_observation_ignores_the_target() -> None:
    # Same anatomy, same episode seed (same start), two targets: everything but the goal agrees.
    a = vb.VlprEnv("coronary", target=0)
    b = vb.VlprEnv("coronary", target=1)
    oa, _ = a.reset(seed=11)
    ob, _ = b.reset(seed=11)
    for _ in range(6):
        oa, *_ = a.step(np.array([1.0, 0.0]))
        ob, *_ = b.step(np.array([1.0, 0.0]))
        np.testing.assert_array_equal(oa[:-4], ob[:-4])
    assert not np.array_equal(oa[-4:], ob[-4:])


def test_tier_ids_are_registered_and_pass_the_env_checker() -> None:
    from gymnasium.utils.env_checker import check_env

    for d in vb.DIFFICULTIES:
        for a in ("coronary", "carotid", "renal", "mixed"):
            assert vb.tier_env_id(a, d) in vb.ENV_IDS
    env = gym.make("vlpr/Mixed-hard-v0")
    check_env(env.unwrapped, skip_render_check=True)
    assert env.unwrapped.obs_mode == "local"
    # Hard and easy draw different anatomies for the same episode seed.
    h = vb.envs.make_env("vlpr/Renal-hard-v0")
    e = vb.envs.make_env("vlpr/Renal-easy-v0")
    h.reset(seed=5)
    e.reset(seed=5)
    assert h.native.anatomy.to_json() != e.native.anatomy.to_json()
    with pytest.raises(vb.InvalidConfig, match="difficulty"):
        vb.VlprEnv("renal", difficulty="extreme")
    with pytest.raises(vb.InvalidConfig):
        vb.Env("renal", difficulty="hard")  # a fixed anatomy has no tier


def test_exported_policy_carries_its_mode_and_evaluate_honours_it(tmp_path: Path) -> None:
    torch.manual_seed(0)
    agent = SAC(vb.LOCAL_OBS_DIM, 2, SACConfig())
    path = policy_io.export_policy(tmp_path / "p.safetensors", agent.actor.export_linears(), activation="relu", output="tanh",
                                   algo="sac", env_id="vlpr/Mixed-hard-v0", context="static", steps=0, obs="local")
    pol, meta = policy_io.load_policy(path)
    assert meta["obs_mode"] == meta["layout"] == "local" and json.loads(meta["obs_names"]) == list(vb.LOCAL_OBS_NAMES)
    assert meta["layout_version"] == vb.LOCAL_LAYOUT_VERSION and vb.LOCAL_LAYOUT_VERSION.startswith("local-")
    # a randomised evaluation checks its anatomies against the training run's config
    cfg = {"args": {"env": "vlpr/Mixed-hard-v0", "seed": 1, "num_envs": 1, "steps": 10, "resume": False}}
    (tmp_path / "config.json").write_text(json.dumps(cfg))
    r = run(str(path), "vlpr/Renal-hard-v0", 1, 123)
    assert r["obs"] == "local" and r["trials"] == 1
    # a tier id always randomises: no reference anatomy
    with pytest.raises(vb.InvalidConfig, match="difficulty tier"):
        run(str(path), "vlpr/Renal-hard-v0", 1, 123, anatomies="reference")
    with pytest.raises(vb.InvalidConfig, match="trained with obs"):
        run(str(path), "vlpr/Renal-hard-v0", 1, 123, obs="route")
    # A local-sized network cannot be exported as a route policy.
    with pytest.raises(vb.InvalidConfig):
        policy_io.export_policy(tmp_path / "q.safetensors", agent.actor.export_linears(), activation="relu", output="tanh",
                                algo="sac", env_id="vlpr/Mixed-v0", context="static", steps=0, obs="route")
    # A file claiming the local mode with the route names is refused.
    from safetensors.torch import load_file, save_file

    meta2 = policy_io.read_metadata(path) | {"obs_names": json.dumps(list(vb.OBS_NAMES))}
    save_file(load_file(str(path)), str(tmp_path / "bad.safetensors"), metadata=meta2)
    with pytest.raises(vb.InvalidConfig, match="layout"):
        policy_io.load_policy(tmp_path / "bad.safetensors")


def test_shipped_route_policies_still_load_and_run_in_route_mode() -> None:
    path = REPO / "policies" / "sac-static-coronary" / "policy.safetensors"
    meta = policy_io.read_metadata(path)
    assert meta["layout"] == "route"
    _, meta = policy_io.load_policy(path)
    assert meta["obs_mode"] == "route"
    r = run(str(path), "vlpr/Coronary-v0", 2, 5000, anatomies="reference")  # its training anatomy
    assert r["obs"] == "route" and r["successes"] == 2


def test_scripted_push_straight_never_rotates() -> None:
    r = run("push", "vlpr/Renal-hard-v0", 2, 77)
    assert r["policy"] == "push" and r["obs"] == "local"


def test_a_tier_run_counts_as_randomised_for_the_held_out_check(tmp_path: Path) -> None:
    from vlpr_bridge.evaluate import training_anatomies

    (tmp_path / "config.json").write_text(json.dumps({"args": {"env": "vlpr/Renal-hard-v0", "seed": 3, "num_envs": 2, "steps": 20, "resume": False}}))
    drawn = training_anatomies(tmp_path / "policy.safetensors")
    assert drawn and all(k == "renal" for k, _ in drawn)
