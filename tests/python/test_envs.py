"""Gymnasium envs, the vector env, the SB3 adapter and the model-context hook."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vlpr_bridge as vb
from tiny_classifier import TinyClassifier


@pytest.mark.parametrize("env_id", vb.ENV_IDS)
@pytest.mark.parametrize("context", ["static", "oracle", "rule"])
def test_check_env(env_id: str, context: str) -> None:
    check_env(gym.make(env_id, context=context).unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", vb.ENV_IDS)
def test_check_env_model_context_and_render(env_id: str) -> None:
    env = gym.make(env_id, context="model", classifier=TinyClassifier(), render_mode="rgb_array")
    check_env(env.unwrapped)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (512, 512, 3) and frame.dtype == np.uint8


def test_info_fields() -> None:
    env = gym.make("vlpr/Coronary-v0", context="oracle")
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.array([1.0, 0.0], np.float32))
    for k in ("phi", "xi", "oracle", "rule", "contact", "success", "probs", "progress_mm", "max_contact_force_n"):
        assert k in info
    assert info["phi"].shape == (2, 2)
    assert isinstance(r, float)


def test_model_hook_uses_classifier_output_of_previous_observation() -> None:
    clf = TinyClassifier()
    env = vb.VlprEnv("renal", context="model", classifier=clf)
    env.reset(seed=2)
    for _ in range(5):
        x = env.native.classifier_inputs()
        expected = clf({k: v[None] for k, v in x.items()})[0]
        _, r, term, trunc, info = env.step(np.array([0.5, 0.1], np.float32))
        np.testing.assert_allclose(info["probs"], expected, rtol=1e-12)
        assert r == pytest.approx(vb.reward.context_reward(expected, info["phi"], info["xi"]) + info["terminal_reward"], abs=1e-9)
        if term or trunc:
            break
    with pytest.raises(vb.InvalidConfig):
        vb.VlprEnv("renal", context="model")


def test_vector_env_matches_single_env_first_episode() -> None:
    """Env i of the vector env runs, until its first reset, exactly the single env reset with its
    episode seed ``episode_seed(seed, i, 0)``: same observations, rewards and flags, bit for bit."""
    n = 3
    v = gym.make_vec("vlpr/Carotid-v0", num_envs=n, vectorization_mode="vector_entry_point", context="rule")
    assert isinstance(v.unwrapped, vb.VlprVectorEnv)
    assert v.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    obs, _ = v.reset(seed=9)
    assert obs.shape == (n, vb.LOCAL_OBS_DIM) and obs.dtype == np.float32  # local: the default mode
    seeds = vb._native.episode_seeds(9, n, 1)
    singles = [vb.VlprEnv("carotid", context="rule") for _ in range(n)]
    single_obs = [s.reset(seed=int(seeds[i]))[0] for i, s in enumerate(singles)]
    for i in range(n):
        np.testing.assert_array_equal(obs[i], single_obs[i])
    rng = np.random.default_rng(0)
    live = np.ones(n, bool)
    seen_reset = False
    for _ in range(400):
        act = rng.uniform(-1, 1, (n, 2))
        obs, r, te, tr, info = v.step(act)
        assert r.shape == (n,) and te.dtype == bool
        for i in np.flatnonzero(live):
            o1, r1, te1, tr1, _ = singles[i].step(act[i])
            final = info["final_obs"][i] if info["reset"][i] else obs[i]
            np.testing.assert_array_equal(final, o1)
            assert r[i] == r1 and te[i] == te1 and tr[i] == tr1
            if info["reset"][i]:
                assert te1 or tr1
                assert not np.array_equal(info["final_obs"][i], obs[i])
                live[i] = False
                seen_reset = True
        if not live.any():
            break
    assert seen_reset


def test_vector_env_is_independent_of_the_rayon_thread_count() -> None:
    """The training path (vector env, oracle context, same-step autoreset) gives the same bytes with
    RAYON_NUM_THREADS=1 and 2 (each a fresh process: rayon reads it once)."""
    import hashlib
    import os
    import subprocess
    import sys

    code = (
        "import hashlib, numpy as np, vlpr_bridge as vb\n"
        "v = vb.VlprVectorEnv(4, 'mixed', context='oracle')\n"
        "o, _ = v.reset(seed=3)\n"
        "h = hashlib.sha256(o.tobytes())\n"
        "rng = np.random.default_rng(1)\n"
        "for _ in range(60):\n"
        "    o, r, te, tr, info = v.step(rng.uniform(-1, 1, (4, 2)))\n"
        "    for a in (o, r, te, tr, info['final_obs'], info['reset'], info['oracle'], info['rule']):\n"
        "        h.update(np.ascontiguousarray(a).tobytes())\n"
        "print(h.hexdigest())\n"
    )
    out = []
    for threads in ("1", "2"):
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600, check=True)
        out.append(res.stdout.strip().splitlines()[-1])
    assert out[0] == out[1] and len(out[0]) == 64
    assert hashlib.sha256(b"").hexdigest() not in out


def test_vector_env_model_context() -> None:
    clf = TinyClassifier()
    v = vb.VlprVectorEnv(2, "mixed", context="model", classifier=clf)
    v.reset(seed=0)
    _, _, _, _, info = v.step(np.zeros((2, 2)))
    assert info["probs"].shape == (2, 4)
    np.testing.assert_allclose(info["probs"].sum(1), 1.0, rtol=1e-6)
    assert clf.calls == 2


def test_model_phase_is_the_argmax_that_weights_the_next_reward() -> None:
    v = vb.VlprVectorEnv(3, "mixed", context="model", classifier=TinyClassifier())
    v.reset(seed=4)
    _, _, _, _, info = v.step(np.zeros((3, 2)))
    for _ in range(5):
        _, _, _, _, nxt = v.step(np.full((3, 2), 0.5))
        np.testing.assert_array_equal(info["model_phase"], np.argmax(nxt["probs"], axis=1))
        info = nxt
    e = vb.VlprEnv("coronary", context="model", classifier=TinyClassifier())
    e.reset(seed=2)
    _, _, _, _, i1 = e.step(np.zeros(2))
    _, _, _, _, i2 = e.step(np.zeros(2))
    assert i1["model_phase"] == int(np.argmax(i2["probs"]))
    o = vb.VlprVectorEnv(1, "mixed", context="oracle")
    o.reset(seed=1)
    assert "model_phase" not in o.step(np.zeros((1, 2)))[4]


def test_sb3_vecenv_adapter() -> None:
    from stable_baselines3.common.vec_env import VecEnv

    from vlpr_bridge.sb3 import VlprSB3VecEnv

    venv = VlprSB3VecEnv(vb.VlprVectorEnv(2, "coronary"))
    assert isinstance(venv, VecEnv)
    venv.seed(4)
    obs = venv.reset()
    assert obs.shape == (2, vb.LOCAL_OBS_DIM)
    done_seen = False
    for _ in range(400):
        obs, rew, dones, infos = venv.step(np.ones((2, 2), np.float32))
        assert rew.dtype == np.float32 and len(infos) == 2
        for d, info in zip(dones, infos):
            if d:
                assert "terminal_observation" in info and "is_success" in info
                done_seen = True
        if done_seen:
            break
    assert done_seen


def test_model_hook_tells_the_classifier_where_episodes_start() -> None:
    seen: list[np.ndarray] = []

    def clf(o: dict[str, np.ndarray]) -> np.ndarray:
        seen.append(np.array(o["reset"], bool))
        n = o["s_pose"].shape[0]
        return np.full((n, 4), 0.25)

    v = vb.VlprVectorEnv(2, "coronary", context="model", classifier=clf)
    v.reset(seed=3)
    assert seen[-1].tolist() == [True, True]
    rng = np.random.default_rng(1)
    any_reset = False
    for _ in range(400):
        _, _, _, _, info = v.step(rng.uniform(-1, 1, (2, 2)))
        np.testing.assert_array_equal(seen[-1], info["reset"])
        any_reset |= bool(info["reset"].any())
        if any_reset:
            break
    assert any_reset
    single = vb.VlprEnv("coronary", context="model", classifier=clf)
    single.reset(seed=0)
    assert seen[-1].tolist() == [True]
    single.step(np.array([0.5, 0.0], np.float32))
    assert seen[-1].tolist() == [False]


def test_make_env_with_an_unknown_id_is_invalid_config() -> None:
    from vlpr_bridge.envs import make_env, make_vector_env

    with pytest.raises(vb.InvalidConfig, match="unknown env id"):
        make_env("vlpr/Liver-v0")
    with pytest.raises(vb.InvalidConfig, match="unknown env id"):
        make_vector_env("vlpr/Liver-v0", 2)


def test_wilson_interval() -> None:
    from vlpr_bridge.evaluate import wilson

    lo, hi = wilson(30, 30)
    assert hi == pytest.approx(1.0) and lo == pytest.approx(0.8865, abs=1e-4)
    lo, hi = wilson(15, 30)
    assert lo == pytest.approx(0.3315, abs=1e-4) and hi == pytest.approx(0.6685, abs=1e-4)
    assert wilson(0, 0) == (0.0, 1.0)


def test_evaluate_random_anatomies_are_checked_against_training(tmp_path: Path) -> None:
    import json

    import torch

    from vlpr_bridge import evaluate, policy_io

    lins = [torch.nn.Linear(vb.OBS_DIM, 8), torch.nn.Linear(8, 2)]
    pol = policy_io.export_policy(tmp_path / "policy.safetensors", lins, activation="relu", output="tanh", algo="sac",
                                  env_id="vlpr/Mixed-v0", context="static", steps=1)
    # no training config: refused, not assumed
    with pytest.raises(vb.InvalidConfig, match="training config"):
        evaluate.run(str(pol), "vlpr/Coronary-v0", 2, 5000)
    cfg = {"args": {"env": "vlpr/Mixed-v0", "seed": 1, "num_envs": 2, "steps": 40, "resume": False}}
    (tmp_path / "config.json").write_text(json.dumps(cfg))
    r = evaluate.run(str(pol), "vlpr/Coronary-v0", 2, 5000)
    assert r["anatomies"] == "random" and r["trials"] == 2 and len(r["success_ci95"]) == 2
    # evaluation seeds that are training episode seeds draw training anatomies: refused
    train_seeds = vb._native.episode_seeds(1, 2, 40 // 2 + 1)
    kinds, aseeds = vb._native.anatomy_draws(list(vb.ANATOMY_KINDS), [train_seeds[0]])
    env_id = {"coronary": "vlpr/Coronary-v0", "carotid": "vlpr/Carotid-v0", "renal": "vlpr/Renal-v0"}[kinds[0]]
    # a Mixed evaluation draws the kind the same way as training
    with pytest.raises(vb.InvalidConfig, match="drawn in training"):
        evaluate.run(str(pol), "vlpr/Mixed-v0", 1, int(train_seeds[0]))
    assert env_id in evaluate.ENV_IDS
    ref = evaluate.run("expert", "vlpr/Coronary-v0", 1, 5000, anatomies="reference")
    assert ref["anatomies"] == "reference"
    with pytest.raises(vb.InvalidConfig, match="no reference"):
        evaluate.run("expert", "vlpr/Mixed-v0", 1, 5000, anatomies="reference")
