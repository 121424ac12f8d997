"""Observation layouts: names, versions, the check on load, the audited migration."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

import vlpr_bridge as vb
from conftest import REPO
from vlpr_bridge import layout, policy_io
from vlpr_bridge.classifier import compact


def test_every_entry_is_named_and_reachable_by_name() -> None:
    for name, lay in vb._native.LAYOUTS.items():
        assert lay["version"] == layout.version(name)
        assert len(set(lay["names"])) == len(lay["names"]) == len(lay["entries"])
        flat = [n for b in lay["blocks"].values() for n in b]
        assert flat == lay["names"]
        for e in lay["entries"]:
            assert e["raw"] and e["scale"][0] in ("identity", "div", "mul")
    assert layout.names("route", "s_pose") == list(vb.OBS_NAMES[: vb.POSE_DIM])
    assert layout.index("route", "goal_dist") == vb.OBS_DIM - 1
    assert len(layout.names("classifier", "s_geo")) == vb.GEO_DIM
    with pytest.raises(vb.InvalidConfig, match="no entry"):
        layout.index("route", "geo_remaining")
    with pytest.raises(vb.InvalidConfig, match="unknown layout"):
        layout.version("local-typo")


def test_named_entries_read_what_the_env_computes() -> None:
    """Reading s_geo by name gives the quantity the name says, on a real state."""
    env = vb.Env("coronary", target=0)
    env.reset(3)
    for _ in range(12):
        _, _, _, _, info = env.step(np.array([0.8, 0.0]))
    x = env.classifier_inputs()
    vec = compact.vec_of({k: x[k][None] for k in ("s_pose", "g_goal", "s_geo")})[0]
    rem = vec[layout.index("classifier", "geo_remaining")]
    assert rem == pytest.approx(min(info["remaining_mm"] / 15.0, 20.0), rel=1e-5)
    nb = vec[compact.EDGE_INDEX[0]]
    want = 3.0 if info["next_bifurcation_mm"] is None else min(info["next_bifurcation_mm"] / 10.0, 3.0)
    assert nb == pytest.approx(want, rel=1e-5)
    assert compact.LAST_ACTION_INDEX == [10, 11]


def _tiny_policy(tmp_path: Path) -> Path:
    lins = [torch.nn.Linear(vb.OBS_DIM, 8), torch.nn.Linear(8, 2)]
    return policy_io.export_policy(tmp_path / "p.safetensors", lins, activation="relu", output="tanh", algo="sac",
                                   env_id="vlpr/Coronary-v0", context="static", steps=1)


def _rewrite_meta(path: Path, **changes: str) -> None:
    from safetensors import safe_open
    from safetensors.torch import save_file

    with safe_open(str(path), framework="pt") as f:
        meta = dict(f.metadata() or {})
        t = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
    meta.update(changes)
    save_file(t, str(path), metadata=meta)


def test_policy_with_another_layout_version_is_refused_naming_both(tmp_path: Path) -> None:
    p = _tiny_policy(tmp_path)
    policy_io.load_policy(p)
    _rewrite_meta(p, layout_version="route-00000000")
    with pytest.raises(layout.LayoutMismatch) as e:
        policy_io.load_policy(p)
    assert e.value.found == "route-00000000" and e.value.expected == vb.LAYOUT_VERSION
    assert "route-00000000" in str(e.value) and vb.LAYOUT_VERSION in str(e.value)
    assert isinstance(e.value, vb.InvalidConfig)


def test_policy_with_other_names_is_refused(tmp_path: Path) -> None:
    p = _tiny_policy(tmp_path)
    names = list(vb.OBS_NAMES)
    names[0], names[1] = names[1], names[0]
    _rewrite_meta(p, obs_names=json.dumps(names))
    with pytest.raises(layout.LayoutMismatch):
        policy_io.load_policy(p)


def test_classifier_and_dataset_check_the_version(tmp_path: Path) -> None:
    net = compact.CompactNet(compact.CompactConfig())
    out = compact.save(net, tmp_path / "clf")
    compact.load(out)
    cfg = json.loads((out / "config.json").read_text())
    cfg["layout_version"] = 1
    (out / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(layout.LayoutMismatch, match=vb._native.CLASSIFIER_LAYOUT_VERSION):
        compact.load(out)
    from vlpr_bridge import dataset

    parts = list(dataset.record_episodes(range(1), seed=1, max_steps=3))
    d = dataset.write(tmp_path / "ds", parts, command="test")
    assert len(dataset.load(d)) == parts[0]["oracle"].size
    idx = json.loads((d / "index.json").read_text())
    idx["layout_version"] = 1
    (d / "index.json").write_text(json.dumps(idx))
    with pytest.raises(layout.LayoutMismatch) as e:
        dataset.load(d)
    assert e.value.found == 1 and e.value.expected == vb._native.CLASSIFIER_LAYOUT_VERSION


def test_migration_accepts_only_audited_legacy_files(tmp_path: Path) -> None:
    p = _tiny_policy(tmp_path)
    assert layout.migrate(p)["action"] == "current"
    _rewrite_meta(p, layout_version="1")
    with pytest.raises(layout.LayoutMismatch):
        policy_io.load_policy(p)
    r = layout.migrate(p)
    assert r["action"] == "migrated" and r["to"] == vb.LAYOUT_VERSION
    policy_io.load_policy(p)
    # legacy but other names: refused
    names = list(vb.OBS_NAMES)
    names[-1] = "goal_distance"
    _rewrite_meta(p, layout_version="1", obs_names=json.dumps(names))
    with pytest.raises(layout.LayoutMismatch):
        layout.migrate(p)
    # a legacy classifier whose weights are not the audited ones: refused
    out = compact.save(compact.CompactNet(compact.CompactConfig()), tmp_path / "clf")
    cfg = json.loads((out / "config.json").read_text())
    cfg["layout_version"] = 1
    (out / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(layout.LayoutMismatch, match="not audited"):
        layout.migrate(out)


def test_shipped_artefacts_carry_the_current_versions() -> None:
    for p in sorted((REPO / "policies").glob("*/policy.safetensors")):
        meta = policy_io.read_metadata(p)
        assert meta["layout_version"] == vb.LAYOUT_VERSION, p
        policy_io.load_policy(p)
    cfg = json.loads((REPO / "models" / "phase-compact" / "config.json").read_text())
    assert cfg["layout_version"] == vb._native.CLASSIFIER_LAYOUT_VERSION
