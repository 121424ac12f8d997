"""The shipped default classifier: loads, classifies a stored observation deterministically, plugs into
the `model` context, and the compact backend's save → load keeps its probabilities."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from vlpr_bridge import dataset
from vlpr_bridge.classifier import compact, default_classifier, default_model_path, load_classifier
from vlpr_bridge.envs import VlprVectorEnv


def test_default_classifies_the_stored_example() -> None:
    clf = default_classifier()
    ex = np.load(default_model_path() / "example.npz")
    o = {k: ex[k] for k in ex.files if k not in ("probs", "oracle")}
    assert {"image", "s_pose", "g_goal", "s_geo", "history"} <= set(o)
    p1, p2 = clf(o), clf(o)
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_allclose(p1, ex["probs"], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(p1.argmax(axis=1), ex["oracle"])
    assert p1.dtype == np.float64 and np.allclose(p1.sum(axis=1), 1.0)


def test_default_runs_in_the_model_context() -> None:
    venv = VlprVectorEnv(3, "coronary", context="model", classifier=default_classifier())
    venv.reset(seed=5)
    for _ in range(4):
        _, _, _, _, info = venv.step(venv.expert_actions())
        assert info["probs"].shape == (3, 4) and np.allclose(info["probs"].sum(axis=1), 1.0)


def test_stateful_history_matches_dataset_history() -> None:
    clf = default_classifier()
    if clf.history == 0:
        pytest.skip("the classifier has no temporal history")
    parts = list(dataset.record_episodes(range(1), seed=21, max_steps=8))
    ds = dataset.Dataset(dataset.concat(parts)).with_history(clf.history)
    clf.reset_state()
    online = np.concatenate([clf({k: ds[k][t:t + 1] for k in dataset.INPUTS}) for t in range(len(ds))])
    offline = clf(ds.inputs())
    np.testing.assert_allclose(online, offline, atol=1e-9)


def test_compact_save_load_same_probs(tmp_path: Path) -> None:
    net = compact.CompactNet(compact.CompactConfig(history=2))
    a = dataset.Dataset(dataset.concat(list(dataset.record_episodes(range(1), seed=2, max_steps=5)))).with_history(2)
    p = compact.CompactClassifier(net)(a.inputs())
    q = load_classifier(compact.save(net, tmp_path / "m"))(a.inputs())
    np.testing.assert_array_equal(p, q)


def test_train_command_spec_loads_the_default() -> None:
    from vlpr_bridge.train import load_classifier as load_spec

    clf = load_spec("vlpr_bridge.classifier:default_classifier")
    ex = np.load(default_model_path() / "example.npz")
    o = {k: ex[k] for k in ex.files if k not in ("probs", "oracle")}
    np.testing.assert_allclose(clf(o), ex["probs"], atol=1e-6)


def test_the_package_imports_outside_the_checkout(tmp_path: Path) -> None:
    """A copy of the package away from the repository (as a wheel in site-packages) imports, and its
    default model is looked up under the working directory."""
    import shutil
    import subprocess
    import sys

    import vlpr_bridge

    shutil.copytree(Path(vlpr_bridge.__file__).parent, tmp_path / "pkg" / "vlpr_bridge")
    env = {k: v for k, v in os.environ.items() if k != "VLPR_CLASSIFIER"} | {"PYTHONPATH": str(tmp_path / "pkg")}
    out = subprocess.run([sys.executable, "-c", "import vlpr_bridge.classifier as c; print(c.DEFAULT_MODEL)"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, check=True)
    assert Path(out.stdout.strip()) == tmp_path / "models" / "phase-compact"


def test_non_finite_inputs_are_typed_errors_and_keep_the_history() -> None:
    import pytest

    from vlpr_bridge import _native

    clf = default_classifier()
    ex = np.load(default_model_path() / "example.npz")
    o = {k: ex[k][:3].copy() for k in dataset.INPUTS if k in ex.files}
    o["reset"] = np.ones(3, bool)
    clf.inner.reset_state()
    clf(o)
    before = clf.inner._hist.copy()
    o["s_geo"][1, 4] = np.nan
    o["reset"] = np.zeros(3, bool)
    with pytest.raises(_native.InvalidInput, match=r"s_geo.*rows \[1\]"):
        clf(o)
    np.testing.assert_array_equal(clf.inner._hist, before)
