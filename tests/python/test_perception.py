"""vlpr_bridge.perception and the env's state="perception"."""

from __future__ import annotations

import numpy as np
import pytest

import vlpr_bridge
from vlpr_bridge import _native
from vlpr_bridge.envs import make_env
from vlpr_bridge.evaluate import run
from vlpr_bridge.perception import Perception, preprocess_rgb


def test_perception_on_a_rendered_frame() -> None:
    env = _native.Env("coronary", target=0)
    env.reset(3)
    for _ in range(4):
        env.step(np.array([1.0, 0.0]))
    frame = env.render_frame()
    anatomy, target = env.anatomy, env.target
    assert anatomy is not None and target is not None
    p = Perception(anatomy, target)
    out = p.process(frame["pixels"], inserted_mm=30.0)
    assert out["detected"] and out["confidence"] > 0.5
    tip = np.array(out["tip_px"])
    assert np.linalg.norm(tip - np.array(frame["tip_px"])) < 3.0
    assert out["obs"].shape == (_native.OBS_DIM,) and out["obs"].dtype == np.float32
    assert np.isfinite(out["obs"]).all()
    assert out["mask"].shape == frame["pixels"].shape
    assert out["mode"] == "full_frame"
    out = p.process(frame["pixels"], inserted_mm=30.0, rotation_deg=0.0, last_action=(0.5, 0.0))
    assert out["mode"] == "tracked"
    # The same estimate in the local layout (the default env mode); an unknown mode is refused.
    out_l = p.process(frame["pixels"], inserted_mm=30.0, rotation_deg=0.0, last_action=(0.5, 0.0), obs="local")
    assert out_l["obs"].shape == (_native.LOCAL_OBS_DIM,) and np.isfinite(out_l["obs"]).all()
    with pytest.raises(_native.InvalidConfig):
        p.process(frame["pixels"], inserted_mm=30.0, obs="panorama")


def test_observation_for_a_tip_state_and_the_registration_config() -> None:
    env = _native.Env("renal", target=1)
    _obs, info = env.reset(5)
    for _ in range(6):
        _obs, _r, _t, _tr, info = env.step(np.array([1.0, 0.0]))
    anatomy, target = env.anatomy, env.target
    assert anatomy is not None and target is not None
    p = Perception(anatomy, target)
    out = p.process(env.render_frame()["pixels"], inserted_mm=float(info["inserted_mm"]), obs="local")
    # The lift's own tip state gives the lift's observation.
    again = p.observation_for(out["tip_mm"], out["tip_dir"], out["bend_dir"], inserted_mm=float(info["inserted_mm"]),
                              obs="local", progress_hint_mm=out["progress_mm"])
    assert again.dtype == np.float32 and again.shape == (_native.LOCAL_OBS_DIM,)
    np.testing.assert_allclose(again, out["obs"], atol=1e-6)
    # The simulator's tip state gives the simulator's observation (what a diagnostic swaps in).
    mode = "route" if len(_obs) == _native.OBS_DIM else "local"
    truth = p.observation_for(info["tip_mm"], info["tip_dir"], info["bend_dir"], inserted_mm=float(info["inserted_mm"]),
                              last_action=(1.0, 0.0), obs=mode)
    np.testing.assert_allclose(truth, _obs, atol=1e-4)
    v = np.array(p.view_dir)
    assert v.shape == (3,) and abs(np.linalg.norm(v) - 1.0) < 1e-9
    with pytest.raises(_native.InvalidInput, match="tip_dir"):
        p.observation_for(out["tip_mm"], (0.0, 0.0, 0.0), out["bend_dir"], inserted_mm=10.0)
    with pytest.raises(_native.InvalidInput, match="tip_mm"):
        p.observation_for((float("nan"), 0.0, 0.0), out["tip_dir"], out["bend_dir"], inserted_mm=10.0)
    # The lift's constants from TOML, closed to unknown keys and range-checked by name.
    q = Perception(anatomy, target, registration_toml="roll_offset_sigma = 1.0\nroll_bend_side_cost = 2.0\n")
    assert q.process(env.render_frame()["pixels"], inserted_mm=float(info["inserted_mm"]))["detected"]
    with pytest.raises(_native.InvalidConfig, match="roll_offset_sigmaa"):
        Perception(anatomy, target, registration_toml="roll_offset_sigmaa = 1.0")
    with pytest.raises(_native.InvalidConfig, match="roll_bend_side_cost"):
        Perception(anatomy, target, registration_toml="roll_bend_side_cost = -1.0")


def test_bad_frames_raise_typed_errors() -> None:
    p = Perception(_native.Anatomy.generate("coronary"), 0)
    with pytest.raises(_native.InvalidInput, match="registered view"):
        p.process(np.zeros((64, 64), dtype=np.uint8), inserted_mm=10.0)
    with pytest.raises(_native.InvalidInput, match="not finite"):
        p.process(np.zeros((512, 512), dtype=np.uint8), inserted_mm=float("nan"))
    with pytest.raises(_native.InvalidConfig):
        Perception(_native.Anatomy.generate("coronary"), 99)
    with pytest.raises(_native.InvalidInput, match="channels"):
        preprocess_rgb(np.zeros((8, 8, 4), dtype=np.uint8))


def test_a_frame_without_a_wire_has_confidence_zero() -> None:
    p = Perception(_native.Anatomy.generate("coronary"), 0)
    out = p.process(np.full((512, 512), 200, dtype=np.uint8), inserted_mm=10.0)
    assert out["confidence"] == 0.0 and not out["detected"] and out["tip_px"] is None
    assert not out["measured"]
    assert np.isfinite(out["obs"]).all()


def test_preprocess_rgb_inverts_and_stretches() -> None:
    rgb = np.zeros((32, 32, 3), dtype=np.uint8)
    rgb[..., 2] = 90
    rgb[10:12, 4:28] = (240, 220, 40)
    g = preprocess_rgb(rgb)
    assert g.shape == (32, 32) and g.dtype == np.uint8
    assert g[0, 0] > 200 and g[10, 10] < 20


def test_env_state_perception_gives_observations_from_the_estimate() -> None:
    env = make_env("vlpr/Coronary-v0", state="perception", target=0)
    obs, _ = env.reset(seed=4)
    # the env's observation mode (local by default) is the one perception computes
    assert obs.shape == (_native.LOCAL_OBS_DIM,) and np.isfinite(obs).all()
    route = make_env("vlpr/Coronary-v0", state="perception", target=0, obs="route")
    obs_r, _ = route.reset(seed=4)
    assert obs_r.shape == (_native.OBS_DIM,) and np.isfinite(obs_r).all()
    sim = make_env("vlpr/Coronary-v0", target=0)
    obs_sim, _ = sim.reset(seed=4)
    for _ in range(5):
        a = env.expert_action()
        obs, _, term, trunc, info = env.step(a)
        obs_sim, *_ = sim.step(a)
        assert np.isfinite(obs).all()
        assert 0.0 <= info["perception"]["confidence"] <= 1.0
        if term or trunc:
            break
    # Close to the simulator's observation (the estimate is good), but not the same numbers.
    assert not np.array_equal(obs, obs_sim)
    assert np.abs(obs[:3] - obs_sim[:3]).max() < 0.1  # tip position /100 mm: within 10 mm
    with pytest.raises(_native.InvalidConfig, match="state"):
        make_env("vlpr/Coronary-v0", state="oracle")


def test_evaluate_under_perceived_state() -> None:
    r = run("expert", "vlpr/Coronary-v0", 1, 5000, state="perception")
    assert r["trials"] == 1 and r["state"] == "perception"
    assert vlpr_bridge is not None


def test_render_config_from_toml(tmp_path) -> None:  # type: ignore[no-untyped-def]
    f = tmp_path / "render.toml"
    f.write_text("noise_sigma = 6.0\nblur_radius_px = 2\n")
    cfg = _native.RenderConfig.from_file(str(f))
    assert cfg.image_size_px == 512
    env = make_env("vlpr/Coronary-v0", state="perception", target=0, render_config=cfg)
    obs, _ = env.reset(seed=1)
    assert np.isfinite(obs).all()
    f.write_text("noise_sigmaa = 6.0\n")
    with pytest.raises(_native.InvalidConfig, match="noise_sigmaa"):
        _native.RenderConfig.from_file(str(f))
