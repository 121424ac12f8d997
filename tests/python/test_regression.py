"""Slow regression tests on the shipped artefacts: they fail when a change to the simulator, the
features or the training code breaks what the shipped models are documented to do."""

import pytest

from conftest import REPO


@pytest.mark.slow
def test_table2_on_a_held_out_seed_with_the_shipped_model() -> None:
    """Table II in simulation on held-out seed 1, the issue's floor of 95 % per class (as
    check-contracts classifier). The shipped model (session 12: the vessel-map and kinematic cues,
    trained on data/sim-v9) measures 98.7 / 99.4 / 100 / 100 % on this seed; over the thirteen held-out
    seeds of docs/RESULTS.md (session 12) its lowest cells are 97.7 % (cruise), 97.6 % (bifurcation),
    92.3 % (retraction, seed 8191, the one cell under 95 %) and 98 % (final_align)."""
    from vlpr_bridge.classifier import default_model_path, table2

    res = table2.run(1, default_model_path())
    assert res["seen_seed_overlap"] == 0
    for phase, r in res["per_class"].items():
        acc = r["model_correct"] / r["n"]
        assert acc >= 0.95, f"{phase}: {acc:.3f} ({r})"


@pytest.mark.slow
def test_a_shipped_policy_succeeds_on_held_out_random_anatomies() -> None:
    """sac-oracle-mixed on randomised renal anatomies it never saw (checked): 30/30 in docs/RESULTS.md;
    at least 4 of the first 5 trials here."""
    from vlpr_bridge import evaluate

    pol = REPO / "policies" / "sac-oracle-mixed" / "policy.safetensors"
    r = evaluate.run(str(pol), "vlpr/Renal-v0", 5, 5000, anatomies="random")
    assert r["anatomies"] == "random" and r["diverged"] == 0
    assert r["successes"] >= 4, r
