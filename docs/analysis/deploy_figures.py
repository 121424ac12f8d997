"""Figures of the deployed loop (issue 13) from `deploy --json` outputs (one JSONL file per run, the
summary on its last line).

    python docs/analysis/deploy_figures.py out/results/*.jsonl --out docs/figures/deploy.png

Left: frame-to-command latency p50/p99 per stage (the perception-state runs pooled per anatomy);
right: deployed success with perception state against ground-truth state on the same trials.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

STAGES = ["perception", "features", "policy", "filter_gait", "publish", "total"]


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    summaries = []
    for f in a.runs:
        lines = [l for l in f.read_text().splitlines() if l.startswith("{")]
        if lines:
            d = json.loads(lines[-1])
            if "stages_ms" in d:
                summaries.append(d)
    fig, ax = plt.subplots(1, 2, figsize=(13, 4.5))
    perc = [s for s in summaries if s["state"] == "perception"]
    w = 0.8 / max(len(perc), 1)
    x = np.arange(len(STAGES))
    for i, s in enumerate(perc):
        p50 = [s["stages_ms"][k][0] for k in STAGES]
        p99 = [s["stages_ms"][k][1] for k in STAGES]
        ax[0].bar(x + i * w, p99, w, alpha=0.35, label=f"{s['anatomy']} p99")
        ax[0].bar(x + i * w, p50, w, label=f"{s['anatomy']} p50")
    ax[0].axhline(2.0, color="red", ls="--", lw=0.8, label="target p99 2 ms")
    ax[0].set_xticks(x + 0.4 - w / 2, STAGES)
    ax[0].set_yscale("log")
    ax[0].set_ylabel("ms")
    ax[0].set_title("frame-to-command latency per stage (perception state)")
    ax[0].legend(fontsize=7)
    anats = sorted({s["anatomy"] for s in summaries})
    for i, st in enumerate(["ground-truth", "perception"]):
        rates = []
        for an in anats:
            m = [s for s in summaries if s["anatomy"] == an and s["state"] == st]
            rates.append(m[0]["successes"] / m[0]["trials"] if m else 0.0)
        ax[1].bar(np.arange(len(anats)) + i * 0.4, rates, 0.4, label=f"{st} state")
    ax[1].set_xticks(np.arange(len(anats)) + 0.2, anats)
    ax[1].set_ylim(0, 1.05)
    ax[1].set_ylabel("success rate")
    ax[1].set_title("deployed success (twin, shipped Mixed policy)")
    ax[1].legend(fontsize=8)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=110, bbox_inches="tight")
    print(json.dumps({"out": str(a.out), "runs": len(summaries)}))


if __name__ == "__main__":
    main()
