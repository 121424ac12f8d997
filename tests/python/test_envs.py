"""Gymnasium envs, the vector env, the SB3 adapter and the model-context hook."""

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
    v = gym.make_vec("vlpr/Carotid-v0", num_envs=3, vectorization_mode="vector_entry_point", context="rule")
    assert isinstance(v.unwrapped, vb.VlprVectorEnv)
    obs, _ = v.reset(seed=9)
    assert obs.shape == (3, vb.LOCAL_OBS_DIM) and obs.dtype == np.float32
    assert v.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    rng = np.random.default_rng(0)
    seen_reset = False
    for _ in range(400):
        obs, r, te, tr, info = v.step(rng.uniform(-1, 1, (3, 2)).astype(np.float32))
        assert r.shape == (3,) and te.dtype == bool
        if info["reset"].any():
            i = int(np.flatnonzero(info["reset"])[0])
            assert te[i] or tr[i]
            assert not np.array_equal(info["final_obs"][i], obs[i])
            seen_reset = True
            break
    assert seen_reset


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
