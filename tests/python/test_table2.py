"""Table II's held-out set: exact per-class quotas, no training seeds, counts that add up."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vlpr_bridge import InvalidConfig, dataset
from vlpr_bridge.classifier import default_model_path, table2

QUOTA = {"cruise": 6, "bifurcation": 5, "retraction": 4, "final_align": 3}


def test_held_out_set_has_the_quota_and_skips_training_seeds() -> None:
    banned = {dataset.episode_seed(3, k) for k in (0, 2)}
    full, sel = table2.held_out_episodes(3, exclude_seeds=banned, quota=QUOTA, max_episodes=200)
    seeds = set(np.unique(full["episode_seed"]).tolist())
    assert not seeds & banned and len(seeds) == full.meta["episodes"]
    sub = full["oracle"][sel].astype(int)
    assert [int((sub == i).sum()) for i in range(4)] == list(QUOTA.values())
    assert np.unique(sel).size == sel.size


def test_run_reports_subsample_and_all_samples(tmp_path: Path) -> None:
    res = table2.run(5, default_model_path(), quota=QUOTA, max_episodes=200)
    assert {p: v["n"] for p, v in res["per_class"].items()} == QUOTA
    assert res["seen_seed_overlap"] == 0
    for p, v in res["all_samples"].items():
        assert v["n"] >= QUOTA[p] and 0 <= v["model_correct"] <= v["n"] and 0 <= v["rule_correct"] <= v["n"]
    j = json.loads(json.dumps(table2.json_of(res)))
    assert set(j) >= {"per_class", "n", "ece", "all_samples"}
    assert all(0.0 <= v["model"] <= 1.0 and 0.0 <= v["rule"] <= 1.0 for v in j["per_class"].values())
    assert "every sample of those episodes" in table2.format_table(res)


def test_perception_state_records_the_classifier_inputs_from_the_frames() -> None:
    """--state perception: the same episodes (same seeds, same actions, same oracle labels) with the
    inputs taken from the perception estimate; the rule (simulator state) is absent."""
    sim = next(dataset.record_episodes([0], seed=11, max_steps=25))
    per = next(dataset.record_episodes([0], seed=11, max_steps=25, state="perception"))
    assert np.array_equal(sim["oracle"], per["oracle"]) and np.array_equal(sim["step"], per["step"])
    assert (per["rule"] == -1).all() and (sim["rule"] >= 0).all()
    for k in dataset.INPUTS:
        assert per[k].shape == sim[k].shape and per[k].dtype == sim[k].dtype, k
    for k in ("s_pose", "g_goal", "s_geo"):
        assert np.isfinite(per[k]).all(), k
    # Perceived, not copied: the estimate differs from the simulator's state somewhere, but stays close
    # on average (the tip position in s_pose is /100 mm).
    assert not np.array_equal(sim["s_pose"], per["s_pose"])
    assert float(np.median(np.abs(sim["s_pose"][:, :3] - per["s_pose"][:, :3]))) < 0.05
    assert not np.array_equal(sim["image"], per["image"])
    with pytest.raises(InvalidConfig, match="unknown state"):
        next(dataset.record_episodes([0], seed=11, max_steps=5, state="xray"))


def test_table2_under_perception_has_no_rule_column() -> None:
    res = table2.run(5, default_model_path(), quota=QUOTA, max_episodes=200, state="perception")
    assert res["state"] == "perception" and {p: v["n"] for p, v in res["per_class"].items()} == QUOTA
    assert all(v["rule_correct"] is None and 0 <= v["model_correct"] <= v["n"] for v in res["per_class"].values())
    j = json.loads(json.dumps(table2.json_of(res)))
    assert j["state"] == "perception" and all(v["rule"] is None for v in j["per_class"].values())
    assert "n/a" in table2.format_table(res)
