"""Classification metrics: per-class accuracy, confusion matrix, expected calibration error."""

from __future__ import annotations

from typing import Any

import numpy as np

from vlpr_bridge import _native

PHASES = list(_native.PHASES)


def confusion(labels: np.ndarray, pred: np.ndarray, n: int = 4) -> np.ndarray:
    """[true, predicted] counts."""
    m = np.zeros((n, n), np.int64)
    np.add.at(m, (np.asarray(labels, np.int64), np.asarray(pred, np.int64)), 1)
    return m


def ece(probs: np.ndarray, labels: np.ndarray, bins: int = 15) -> float:
    """Expected calibration error of the top-1 confidence, equal-width bins (Guo et al. 2017)."""
    probs = np.asarray(probs, np.float64)
    conf = probs.max(axis=1)
    correct = (probs.argmax(axis=1) == np.asarray(labels)).astype(np.float64)
    edges = np.linspace(0.0, 1.0, bins + 1)
    idx = np.clip(np.digitize(conf, edges[1:-1], right=True), 0, bins - 1)
    total = 0.0
    for b in range(bins):
        sel = idx == b
        if sel.any():
            total += sel.mean() * abs(correct[sel].mean() - conf[sel].mean())
    return float(total)


def report(probs: np.ndarray, labels: np.ndarray) -> dict[str, Any]:
    pred = np.asarray(probs).argmax(axis=1)
    cm = confusion(labels, pred)
    per = {p: {"correct": int(cm[i, i]), "n": int(cm[i].sum()), "acc": float(cm[i, i] / max(cm[i].sum(), 1))}
           for i, p in enumerate(PHASES)}
    return {"accuracy": float((pred == labels).mean()) if len(labels) else 0.0, "per_class": per,
            "confusion": cm.tolist(), "ece": ece(probs, labels) if len(labels) else 0.0}


def format_report(r: dict[str, Any]) -> str:
    lines = [f"accuracy {r['accuracy']:.4f}   ECE {r['ece']:.4f}", "per class:"]
    for p, v in r["per_class"].items():
        lines.append(f"  {p:<12} {v['correct']}/{v['n']} ({100 * v['acc']:.1f}%)")
    lines.append("confusion (rows true, columns predicted: " + ", ".join(PHASES) + "):")
    for p, row in zip(PHASES, r["confusion"]):
        lines.append(f"  {p:<12} " + " ".join(f"{x:7d}" for x in row))
    return "\n".join(lines)
