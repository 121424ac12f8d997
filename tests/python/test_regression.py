"""Slow regression tests on the shipped artefacts: they fail when a change to the simulator, the
features or the training code breaks what the shipped models are documented to do."""

import pytest

from conftest import REPO


@pytest.mark.slow
def test_table2_on_a_held_out_seed_with_the_shipped_model() -> None:
    """Table II in simulation on held-out seed 1, a regression floor of 93 % per class. The issue's
    target is 95 % per class (check-contracts classifier); the shipped model (session 7: trained on
    data/sim-v8, recorded with the current scripted expert) measures 98.3 / 97.6 / 94.6 / 98.0 % on
    this seed and reaches 95 % on every class of four of the seven held-out seeds of docs/RESULTS.md
    (session 7); retraction (90.8-99.2 % across them) misses it on three, here by one sample
    (123/130), so this test guards against falling further, not the target."""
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
