"""The classifier's errors on Table II's held-out set, with the privileged step info behind each label.

    .venv/bin/python docs/analysis/classifier_errors.py --seed 1 [--model models/phase-compact]

Rebuilds the held-out set exactly as ``vlpr_bridge.classifier table2`` draws it (same episodes, same
subsample), while keeping every step's info, then prints the confusion matrix, one line per error
(label, prediction, behaviour, anatomy, wrong_branch, tip contact, progress and insertion deltas,
distances), the retraction samples of every step of those episodes broken down by the oracle's reason
(wrong branch, stuck: tip contact with stalled progress for k steps, buckling) with the model's hits
and misses, and, as the last line, a JSON summary: errors, the errors that involve retraction, how
many of those lie more than 75 mm from the target, and the retraction breakdown. It uses only APIs that every committed version
since 2026-12-14 has, so it also runs on an older checkout (docs/RESULTS.md names the commit behind
each figure).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np

from vlpr_bridge import _native, dataset
from vlpr_bridge.classifier import load_classifier, table2
from vlpr_bridge.classifier.training import predict


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--model", default="models/phase-compact")
    a = p.parse_args()
    infos: list[dict[str, Any]] = []
    clf = load_classifier(a.model)
    phases = table2.PHASES
    need = {phases.index(k): int(np.ceil(2 * n)) for k, n in table2.QUOTA.items()}
    have = np.zeros(4, np.int64)
    parts, ep = [], 0
    exclude = table2.training_seeds(a.model)
    while any(have[c] < n for c, n in need.items()):
        if dataset.episode_seed(a.seed, ep) not in exclude:
            part = next(dataset.record_episodes([ep], seed=a.seed, on_step=lambda _e, i: infos.append(i)))
            parts.append(part)
            have += np.bincount(part["oracle"].astype(np.int64), minlength=4)
        ep += 1
    arr = dataset.Dataset(dataset.concat(parts)).with_history(int(getattr(clf, "history", 0))).arrays
    assert len(infos) == arr["oracle"].size
    rng = np.random.default_rng(a.seed)
    sel = np.concatenate([np.sort(rng.choice(np.nonzero(arr["oracle"] == phases.index(k))[0], size=n, replace=False))
                          for k, n in table2.QUOTA.items()])
    ds = dataset.Dataset({k: v[sel] for k, v in arr.items()})
    probs = predict(clf, ds, np.arange(len(ds)))
    pred, lab = probs.argmax(1), ds["oracle"].astype(int)
    cm = np.zeros((4, 4), int)
    np.add.at(cm, (lab, pred), 1)
    print(f"{len(parts)} episodes; confusion (rows oracle, columns model, order {phases}):\n{cm}")
    retr = phases.index("retraction")
    errors = np.nonzero(pred != lab)[0]
    involved = [j for j in errors if retr in (lab[j], pred[j])]
    far = [j for j in involved if infos[sel[j]]["remaining_mm"] > 75.0]
    for j in errors:
        i = infos[sel[j]]
        print(f"oracle {phases[lab[j]]:12s} model {phases[pred[j]]:12s} p={np.round(probs[j], 2)} "
              f"{dataset.BEHAVIOURS[ds['behaviour'][j]]:7s} {dataset.KINDS[ds['anatomy'][j]]:8s} ep {ds['episode'][j]} "
              f"step {ds['step'][j]} wrong_branch={i['wrong_branch']} tip_contact={i['tip_contact']} "
              f"d_progress={i['progress_delta_mm']:.2f} d_inserted={i['inserted_delta_mm']:.2f} "
              f"next_bif={i['next_bifurcation_mm']} since_bif={i['since_bifurcation_mm']} remaining={i['remaining_mm']:.1f}")
    reasons = retraction_reasons(infos, arr["oracle"].astype(int), predict(clf, dataset.Dataset(arr), np.arange(arr["oracle"].size)).argmax(1))
    print("retraction samples of every step, by the oracle's reason (hits / samples):")
    for k, (hit, n) in sorted(reasons.items()):
        print(f"  {k:28s} {hit:5d} / {n:5d}")
    print(json.dumps({"seed": a.seed, "model": a.model, "errors": int(errors.size), "retraction_involved": len(involved),
                      "retraction_involved_beyond_75mm": len(far), "retraction_by_reason": reasons}))


def retraction_reasons(infos: list[dict[str, Any]], lab: np.ndarray, pred: np.ndarray) -> dict[str, tuple[int, int]]:
    """{reason: (model hits, samples)} over the retraction-labelled steps, the reason recomputed from the
    step infos with the shipped oracle's thresholds (the [oracle] table of crates/reward/reward.toml; the
    rules are crates/reward/src/oracle.rs): "+"-joined of wrong_branch, stuck and buckling."""
    import tomllib

    o = tomllib.loads(_native.DEFAULT_REWARD_TOML)["oracle"]
    k_stuck, stall = max(1, int(o["stuck_contact_steps"])), float(o["stall_progress_mm"])
    b_ins, b_frac = float(o["buckle_insert_mm"]), float(o["buckle_advance_fraction"])
    retr = table2.PHASES.index("retraction")
    out: dict[str, list[int]] = {}
    stuck = 0
    for i, y, p in zip(infos, lab, pred):
        stuck = 0 if i["step"] == 0 else stuck
        stuck = stuck + 1 if (i["tip_contact"] and i["progress_delta_mm"] < stall) else 0
        if y != retr:
            continue
        why = [w for w, on in (("wrong_branch", i["wrong_branch"]), ("stuck", stuck >= k_stuck),
                               ("buckling", i["inserted_delta_mm"] > b_ins and i["progress_delta_mm"] < b_frac * i["inserted_delta_mm"])) if on]
        c = out.setdefault("+".join(why) or "none", [0, 0])
        c[0] += int(p == retr)
        c[1] += 1
    return {k: (v[0], v[1]) for k, v in out.items()}


if __name__ == "__main__":
    main()
