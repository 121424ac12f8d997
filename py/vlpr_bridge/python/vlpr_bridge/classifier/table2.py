"""Table II in simulation: rule classifier vs model, per procedural state, on unseen anatomies.

The held-out set is recorded like the training data (:mod:`vlpr_bridge.dataset`, same behaviour mix)
but from episode seeds ``episode_seed(seed, k)`` that the model's training data never used (checked
against the seeds stored in the model's ``config.json``); each episode seed draws its own randomised
anatomy and target, so the anatomies are unseen. Episodes are recorded until every class has at least
``oversample`` × its quota, then each class is subsampled without replacement to exactly the paper's
N (cruise 300, bifurcation 170, retraction 130, final_align 100). The accuracies on every sample of
those episodes (a few thousand, steadier than the subsample) are reported beside (``all_samples``). The rule column is the env's rule
label (observable features only), the model column the classifier's argmax; both are scored against
the oracle label.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from vlpr_bridge import _native, dataset
from vlpr_bridge.classifier.metrics import ece

PHASES = list(_native.PHASES)
QUOTA = {"cruise": 300, "bifurcation": 170, "retraction": 130, "final_align": 100}
PAPER = {"rule": {"cruise": (80, 300), "bifurcation": (42, 170), "retraction": (36, 130), "final_align": (22, 100)},
         "model": {"cruise": (277, 300), "bifurcation": (155, 170), "retraction": (121, 130), "final_align": (94, 100)}}


def held_out(seed: int, *, exclude_seeds: set[int] | None = None, quota: dict[str, int] | None = None,
             oversample: float = 2.0, max_episodes: int = 3000, progress: bool = False, history: int = 0) -> dataset.Dataset:
    """The subsampled held-out set (exactly ``quota`` per class)."""
    full, sel = held_out_episodes(seed, exclude_seeds=exclude_seeds, quota=quota, oversample=oversample,
                                  max_episodes=max_episodes, progress=progress, history=history)
    return full.subset(sel)


def held_out_episodes(seed: int, *, exclude_seeds: set[int] | None = None, quota: dict[str, int] | None = None,
                      oversample: float = 2.0, max_episodes: int = 3000, progress: bool = False,
                      history: int = 0, state: str = "sim", render_config: Any = None,
                      on_step: Any = None) -> tuple[dataset.Dataset, np.ndarray]:
    """Every sample of the held-out episodes, and the indices of the subsampled set (exactly ``quota``
    per class) in it. ``on_step`` is passed to :func:`dataset.record_episodes`."""
    quota = dict(quota or QUOTA)
    exclude = exclude_seeds or set()
    need = {PHASES.index(p): int(np.ceil(oversample * n)) for p, n in quota.items()}
    have = np.zeros(4, np.int64)
    parts = []
    used = 0
    from tqdm import tqdm

    bar = tqdm(total=None, disable=not progress, unit="ep", desc="held-out episodes")
    ep = 0
    while used < max_episodes and any(have[c] < n for c, n in need.items()):
        if dataset.episode_seed(seed, ep) in exclude:
            ep += 1
            continue
        part = next(dataset.record_episodes([ep], seed=seed, state=state, render_config=render_config,
                                                on_step=on_step))
        parts.append(part)
        have += np.bincount(part["oracle"].astype(np.int64), minlength=4)
        ep += 1
        used += 1
        bar.update(1)
    bar.close()
    a = dataset.Dataset(dataset.concat(parts)).with_history(history).arrays
    rng = np.random.default_rng(seed)
    idx = []
    for p, n in quota.items():
        c = np.nonzero(a["oracle"] == PHASES.index(p))[0]
        if c.size < n:
            raise _native.SimulationError(f"only {c.size} {p} samples after {used} episodes (need {n}); raise --max-episodes")
        idx.append(np.sort(rng.choice(c, size=n, replace=False)))
    return dataset.Dataset(a, {"episodes": used, "seed": seed}), np.concatenate(idx)


def training_seeds(model: str | Path) -> set[int]:
    cfg_file = Path(model) / "config.json"
    if not cfg_file.exists():
        return set()
    cfg = json.loads(cfg_file.read_text())
    return {int(s) for s in cfg.get("training", {}).get("episode_seeds", [])}


def run(seed: int, model: str | Path, *, max_episodes: int = 3000, progress: bool = False, classifier: Any = None,
        quota: dict[str, int] | None = None, state: str = "sim", render_config: Any = None) -> dict[str, Any]:
    """Table II on held-out episodes of ``seed``. ``state="perception"``: the classifier's inputs come
    from the perception estimate on the rendered frames (:func:`vlpr_bridge.dataset.record_episodes`),
    and the rule column is absent (``rule_correct`` None: the rule reads the simulator's state)."""
    from vlpr_bridge.classifier import load_classifier
    from vlpr_bridge.classifier.training import predict

    train_seeds = training_seeds(model)
    clf = classifier if classifier is not None else load_classifier(model)
    full, sel = held_out_episodes(seed, exclude_seeds=train_seeds, max_episodes=max_episodes, progress=progress,
                                  history=int(getattr(clf, "history", 0)), quota=quota, state=state,
                                  render_config=render_config)
    probs_all = predict(clf, full, np.arange(len(full)))
    ds = full.subset(sel)
    probs = probs_all[sel]
    lab = ds["oracle"].astype(np.int64)
    pred = probs.argmax(axis=1)
    rule = ds["rule"].astype(np.int64)
    lab_all, pred_all, rule_all = full["oracle"].astype(np.int64), probs_all.argmax(axis=1), full["rule"].astype(np.int64)
    per = {}
    every = {}
    for i, p in enumerate(PHASES):
        m = lab == i
        sim = state == "sim"
        per[p] = {"n": int(m.sum()), "rule_correct": int((rule[m] == i).sum()) if sim else None,
                  "model_correct": int((pred[m] == i).sum())}
        m = lab_all == i
        every[p] = {"n": int(m.sum()), "rule_correct": int((rule_all[m] == i).sum()) if sim else None,
                    "model_correct": int((pred_all[m] == i).sum())}
    overlap = train_seeds & {int(s) for s in np.unique(ds["episode_seed"])}
    return {"per_class": per, "all_samples": every, "ece": ece(probs, lab), "seed": seed, "episodes": ds.meta["episodes"], "model": str(model),
            "anatomies": {k: int((ds["anatomy"] == j).sum()) for j, k in enumerate(dataset.KINDS)},
            "seen_seed_overlap": len(overlap), "state": state}


def _cell(k: int | None, n: int) -> str:
    return "n/a" if k is None else f"{k}/{n} ({100.0 * k / max(n, 1):.1f}%)"


def _rate(k: int | None, n: int) -> float | None:
    return None if k is None else k / max(n, 1)


def format_table(res: dict[str, Any]) -> str:
    per = res["per_class"]
    head = ["Method"] + [f"{p.capitalize()} (N={per[p]['n']})" for p in PHASES]
    rows = [head,
            ["Rule-based"] + [_cell(per[p]["rule_correct"], per[p]["n"]) for p in PHASES],
            ["Model"] + [_cell(per[p]["model_correct"], per[p]["n"]) for p in PHASES],
            ["Paper rule-based"] + [_cell(*PAPER["rule"][p]) for p in PHASES],
            ["Paper MLLM"] + [_cell(*PAPER["model"][p]) for p in PHASES]]
    w = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = [" | ".join(c.ljust(w[i]) for i, c in enumerate(r)) for r in rows]
    lines.insert(1, "-+-".join("-" * x for x in w))
    every = res["all_samples"]
    lines.append("every sample of those episodes, model: " + ", ".join(
        f"{p} {_cell(every[p]['model_correct'], every[p]['n'])}" for p in PHASES))
    lines.append(f"model ECE {res['ece']:.4f}; held-out: {res['episodes']} episodes from seed {res['seed']} "
                 f"(samples per anatomy {res['anatomies']}), overlap with training seeds: {res['seen_seed_overlap']}")
    return "\n".join(lines)


def json_of(res: dict[str, Any]) -> dict[str, Any]:
    per = res["per_class"]
    return {"per_class": {p: {"rule": _rate(v["rule_correct"], v["n"]), "model": v["model_correct"] / max(v["n"], 1), "n": v["n"]}
                          for p, v in per.items()},
            "n": {p: v["n"] for p, v in per.items()},
            "all_samples": {p: {"rule": _rate(v["rule_correct"], v["n"]), "model": v["model_correct"] / max(v["n"], 1),
                                "n": v["n"]} for p, v in res["all_samples"].items()},
            "ece": res["ece"], "seed": res["seed"], "episodes": res["episodes"],
            "model": res["model"], "state": res.get("state", "sim")}
