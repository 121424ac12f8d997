"""Slow regression tests on the shipped artefacts: they fail when a change to the simulator, the
features or the training code breaks what the shipped models are documented to do."""

import pytest

from conftest import REPO


@pytest.mark.slow
def test_table2_on_a_held_out_seed_with_the_shipped_model() -> None:
    """Table II in simulation on held-out seed 1, a regression floor of 93 % per class. The issue's
    target is 95 % per class (check-contracts classifier); the shipped model (trained on data/sim-v7,
    recorded with the scripted expert before session 5's expert change) measures 95.3 / 98.8 / 94.6 /
    99.0 % on this seed (docs/RESULTS.md, session 5), so retraction misses the target by 0.4 points and
    this test guards against falling further, not the target."""
    from vlpr_bridge.classifier import default_model_path, table2

    res = table2.run(1, default_model_path())
    assert res["seen_seed_overlap"] == 0
    for phase, r in res["per_class"].items():
        acc = r["model_correct"] / r["n"]
        assert acc >= 0.93, f"{phase}: {acc:.3f} ({r})"


@pytest.mark.slow
def test_a_shipped_policy_succeeds_on_held_out_random_anatomies() -> None:
    """sac-oracle-mixed on randomised renal anatomies it never saw (checked): 30/30 in docs/RESULTS.md;
    at least 4 of the first 5 trials here."""
    from vlpr_bridge import evaluate

    pol = REPO / "policies" / "sac-oracle-mixed" / "policy.safetensors"
    r = evaluate.run(str(pol), "vlpr/Renal-v0", 5, 5000, anatomies="random")
    assert r["anatomies"] == "random" and r["diverged"] == 0
    assert r["successes"] >= 4, r
