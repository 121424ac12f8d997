"""The native layer: errors, anatomies, determinism, GIL release, renderer, expert, layout."""

import threading
import time
from pathlib import Path

import numpy as np
import pytest

import vlpr_bridge as vb
from conftest import REPO


def test_layout_constants() -> None:
    assert vb.OBS_DIM == len(vb.OBS_NAMES) == 54
    assert vb.POSE_DIM + vb.ENV_DIM + vb.GOAL_DIM == vb.OBS_DIM
    assert vb.LAYOUT_VERSION.startswith("route-") and vb._native.CLASSIFIER_LAYOUT_VERSION.startswith("classifier-")
    assert vb._native.LAYOUTS["route"]["names"] == list(vb.OBS_NAMES)
    assert len(vb._native.CLASSIFIER_NAMES) == vb.POSE_DIM + vb.GOAL_DIM + vb.GEO_DIM
    assert list(vb.PHASES) == ["cruise", "bifurcation", "retraction", "final_align"]


def test_exception_hierarchy() -> None:
    for cls in (vb.InvalidConfig, vb.InvalidAnatomy, vb.InvalidInput, vb.SimulationError):
        assert issubclass(cls, vb.VlprError)
    assert issubclass(vb.VlprError, Exception)


def test_bad_config_raises_invalid_config() -> None:
    with pytest.raises(vb.InvalidConfig, match="bogus"):
        vb.SimConfig.from_toml("[episode]\nbogus = 1\n")
    with pytest.raises(vb.InvalidConfig, match="max_translate_mm"):
        vb.SimConfig.from_toml("[episode]\nmax_translate_mm = -1.0\n")
    with pytest.raises(vb.InvalidConfig):
        vb.SimConfig.from_file("/nonexistent/sim.toml")
    with pytest.raises(vb.InvalidConfig):
        vb.Env("coronary", context="telepathy")
    with pytest.raises(vb.InvalidConfig):
        vb.Env("liver")
    with pytest.raises(vb.InvalidConfig):
        vb.BatchEnv(0, "coronary")
    with pytest.raises(vb.InvalidConfig):
        vb.RenderConfig.from_json('{"image_size_px": 0}')


def test_bad_anatomy_raises_invalid_anatomy(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "vlpr-anatomy", "version": 1, "branches": []}')
    with pytest.raises(vb.InvalidAnatomy):
        vb.load_anatomy(bad)
    with pytest.raises(vb.InvalidAnatomy):
        vb.load_anatomy(tmp_path / "missing.json")
    with pytest.raises(vb.InvalidAnatomy):
        vb.load_anatomy(tmp_path / "anatomy.stl")
    trunc = tmp_path / "trunc.json"
    trunc.write_text((REPO / "anatomies" / "coronary.json").read_text()[:200])
    with pytest.raises(vb.InvalidAnatomy):
        vb.load_anatomy(trunc)


def test_load_shipped_anatomies() -> None:
    for name in ("coronary", "carotid", "renal"):
        a = vb.load_anatomy(REPO / "anatomies" / f"{name}.json")
        assert a.target_names
        env = vb.Env(a, target=0)
        obs, info = env.reset(1)
        assert obs.shape == (vb.OBS_DIM,) and obs.dtype == np.float32
        assert info["target"] == 0
    slicer = REPO / "anatomies" / "slicer-example"
    if slicer.is_dir():
        a = vb.load_anatomy(slicer)
        assert a.branch_names
    a = vb.Anatomy.generate("renal", seed=3)
    assert vb.Anatomy.from_json(a.to_json()).branch_names == a.branch_names


def test_bad_actions_raise_invalid_input() -> None:
    env = vb.Env("coronary")
    with pytest.raises(vb.StateError, match="reset"):
        env.step([0.0, 0.0])
    with pytest.raises(vb.StateError):
        env.expert_action()
    env.reset(0)
    with pytest.raises(vb.InvalidInput):
        env.step([np.nan, 0.0])
    with pytest.raises(vb.InvalidInput):
        env.step([0.0, 0.0, 0.0])
    b = vb.BatchEnv(2, "coronary")
    b.reset(0)
    with pytest.raises(vb.InvalidInput, match=r"actions must have shape \[2, 2\], got \[3, 2\]") as ex:
        b.step(np.zeros((3, 2)))
    assert ex.value.field == "actions" and ex.value.env_index is None
    with pytest.raises(vb.InvalidInput, match="probs must have shape"):
        b.step(np.zeros((2, 2)), probs=np.zeros((2, 3)))
    e = vb.Env("coronary", context="external")
    e.reset(0)
    with pytest.raises(vb.InvalidInput):
        e.step([1.0, 0.0])
    with pytest.raises(vb.InvalidInput, match="distribution") as ex:
        e.step([1.0, 0.0], probs=[0.9, 0.9, 0.0, 0.0])
    assert ex.value.row == 0
    be = vb.BatchEnv(3, "coronary", context="external")
    be.reset(0)
    p = np.full((3, 4), 0.25)
    p[2] = [0.9, 0.9, 0.0, 0.0]
    with pytest.raises(vb.InvalidInput, match="env 2") as ex:
        be.step(np.zeros((3, 2)), probs=p)
    assert ex.value.env_index == 2
    with pytest.raises(vb.InvalidConfig) as ex2:
        vb.RewardConfig.from_toml("[risk]\nlambda_tau = -1.0\n")
    assert ex2.value.field is not None


def test_stepping_an_ended_episode_is_a_state_error() -> None:
    # scale_limits off: max_steps is then the limit itself, not a floor (issue 11)
    cfg = vb.SimConfig.from_toml("[episode]\nmax_steps = 2\nscale_limits = false\n")
    env = vb.Env("coronary", sim_config=cfg)
    env.reset(0)
    env.step([0.5, 0.0])
    _, _, _, trunc, _ = env.step([0.5, 0.0])
    assert trunc
    with pytest.raises(vb.StateError):
        env.step([0.5, 0.0])


def test_an_injected_divergence_truncates_one_env_and_the_batch_goes_on() -> None:
    b = vb.BatchEnv(3, "coronary", context="oracle")
    ref = vb.BatchEnv(3, "coronary", context="oracle")
    b.reset(4)
    ref.reset(4)
    acts = np.array([[0.6, 0.1], [0.5, 0.0], [0.8, -0.1]])
    for _ in range(3):
        b.step(acts)
        ref.step(acts)
    b.inject_fault(1, "diverge")
    obs, r, te, tr, info = b.step(acts)
    obs_ref, r_ref, *_ = ref.step(acts)
    assert info["diverged"].tolist() == [False, True, False]
    assert tr[1] and not te[1] and info["reset"][1] and vb.END_REASONS[info["end"][1]] == "diverged"
    assert r[1] == 0.0 and b.diverged_episodes == 1
    np.testing.assert_array_equal(obs[[0, 2]], obs_ref[[0, 2]])
    np.testing.assert_array_equal(r[[0, 2]], r_ref[[0, 2]])
    b.step(acts)  # the reset env steps on
    single = vb.Env("coronary")
    single.reset(1)
    single.inject_fault("panic")
    _, rr, term, trunc, inf = single.step([0.5, 0.0])
    assert trunc and not term and inf["end"] == "diverged" and inf["diverged"] and single.diverged_episodes == 1
    with pytest.raises(vb.StateError):
        single.step([0.5, 0.0])
    single.reset(2)
    single.step([0.5, 0.0])


def test_batch_and_single_env_agree_on_none() -> None:
    e = vb.Env("coronary", target=0)
    _, info = e.reset(1)
    b = vb.BatchEnv(1, "coronary", target=0)
    _, binfo = b.reset(1)
    for k in ("next_bifurcation_mm", "since_bifurcation_mm"):
        assert (info[k] is None) == (binfo[k][0] is None), k
    assert set(info) <= set(binfo)
    assert info["since_bifurcation_mm"] is None and binfo["since_bifurcation_mm"][0] is None


def rollout(env: vb.Env, seed: int, steps: int) -> list[np.ndarray]:
    obs, _ = env.reset(seed)
    out = [obs]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 2))
        out.append(np.concatenate([obs, [r, info["xi"]], info["phi"].ravel()]))
        if term or trunc:
            break
    return out


def test_same_seed_same_trajectory() -> None:
    a = rollout(vb.Env(kinds=["coronary", "renal"], context="oracle"), 11, 60)
    b = rollout(vb.Env(kinds=["coronary", "renal"], context="oracle"), 11, 60)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.tobytes() == y.tobytes()
    c = rollout(vb.Env(kinds=["coronary", "renal"], context="oracle"), 12, 60)
    assert any(x.shape != y.shape or x.tobytes() != y.tobytes() for x, y in zip(a, c))


def test_batch_matches_across_runs() -> None:
    def run() -> bytes:
        b = vb.BatchEnv(4, "carotid", context="rule")
        obs, _ = b.reset(5)
        rng = np.random.default_rng(0)
        chunks = [obs.tobytes()]
        for _ in range(30):
            obs, r, te, tr, info = b.step(rng.uniform(-1, 1, (4, 2)))
            chunks += [obs.tobytes(), r.tobytes(), info["final_obs"].tobytes()]
        return b"".join(chunks)

    assert run() == run()


def test_gil_released_during_batch_step() -> None:
    """No timing: with a switch interval far longer than the test, a thread holding the GIL keeps it
    until it blocks or calls code that releases it. The worker passes a barrier with the main thread
    and then yields until the main thread has entered ``step`` (state 1). It can read the state
    only when the main thread lets go of the GIL: inside ``step`` if ``step`` releases it (it sees
    1), else only after ``step`` returned (it sees 2)."""
    import sys

    b = vb.BatchEnv(16, "carotid")
    b.reset(0)
    barrier = threading.Barrier(2)
    state = [0]
    seen: list[int] = []

    def worker() -> None:
        barrier.wait()
        while state[0] == 0:
            time.sleep(0)  # releases the GIL
        seen.append(state[0])

    old = sys.getswitchinterval()
    sys.setswitchinterval(1000.0)
    try:
        t = threading.Thread(target=worker)
        t.start()
        barrier.wait()
        state[0] = 1
        # Several steps: a worker the OS schedules late (a loaded machine) still gets in during one of
        # them if step releases the GIL; between steps the main thread never lets go of it.
        for _ in range(20):
            b.step(np.ones((16, 2)))
        state[0] = 2
        t.join()
    finally:
        sys.setswitchinterval(old)
    assert seen == [1]


def test_reward_in_step_equals_reward_functions() -> None:
    env = vb.Env("coronary", context="oracle")
    env.reset(3)
    cfg = vb.RewardConfig()
    for _ in range(40):
        _, r, term, trunc, info = env.step(env.expert_action())
        shaping = vb.reward.context_reward(info["probs"], info["phi"], info["xi"])
        assert shaping == pytest.approx(info["shaping"], abs=1e-12)
        assert r == pytest.approx(shaping + info["terminal_reward"], abs=1e-12)
        unsafe = info["end"] in ("unsafe_force", "unsafe_penetration")
        want = cfg.success_bonus if info["success"] else (-cfg.failure_penalty if unsafe else 0.0)
        assert info["terminal_reward"] == want
        if term or trunc:
            break


def test_renderer_and_classifier_inputs() -> None:
    env = vb.Env("coronary")
    env.reset(0)
    f = env.render_frame()
    assert f["pixels"].shape == (512, 512) and f["pixels"].dtype == np.uint8
    x = env.classifier_inputs()
    assert x["image"].shape == (64, 64) and x["image"].dtype == np.uint8
    assert x["s_pose"].shape == (12,) and x["g_goal"].shape == (4,) and x["s_geo"].shape == (8,)
    b = vb.BatchEnv(3, "renal")
    b.reset(0)
    xb = b.classifier_inputs()
    assert xb["image"].shape == (3, 64, 64) and xb["s_geo"].shape == (3, 8)
    r = vb.Renderer(vb.Anatomy.generate("coronary"))
    c = r.crop(env.wire_nodes_mm(), wire_radius_mm=0.18, seed=1)
    assert c["pixels"].shape == (64, 64)
    with pytest.raises(vb.SimulationError):
        r.frame(np.zeros((0, 3)), wire_radius_mm=0.18)


def test_expert_reaches_the_target() -> None:
    env = vb.Env("coronary")
    ends = []
    for seed in range(3):
        env.reset(seed)
        for _ in range(400):
            _, _, term, trunc, info = env.step(env.expert_action())
            if term or trunc:
                break
        ends.append(info["end"])
    # the expert is measured at >= 95 % per coronary target (docs/RESULTS.md); 3 of 3 here
    assert ends == ["success"] * 3, ends
