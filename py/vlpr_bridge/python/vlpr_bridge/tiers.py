"""Difficulty tiers, measured: ``python -m vlpr_bridge.tiers --trials 30 --out docs/tiers.json``.

For every difficulty tier (``easy``, ``hard``) and anatomy (coronary, carotid, renal) it runs the
scripted expert (privileged state, the reference where the paper has manual operation) and a naive
push-straight (full advance, no rotation) on ``--trials`` held-out episodes of the tier's env
(``vlpr/{Kind}-{tier}-v0``: a randomised anatomy and a random target per episode), on the same
episode seeds as Table I's final evaluation (:func:`vlpr_bridge.table1.final_seed`). With
``--table1 FILE`` it adds the trained rows of a Table I run (every method's success per anatomy,
mean over its seeds), so that a tier's difficulty reads as expert / push-straight / static SAC at the
budget. Prints one JSON line per cell, then a markdown table; ``--out`` writes the cells as JSON
(atomically).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

from vlpr_bridge.envs import DIFFICULTIES, tier_env_id
from vlpr_bridge.evaluate import run
from vlpr_bridge.table1 import ANATOMIES, final_seed


def measure(trials: int, difficulties: list[str]) -> list[dict[str, Any]]:
    cells = []
    for d in difficulties:
        for a in ANATOMIES:
            env_id = tier_env_id(a, d)
            for pol in ("expert", "push"):
                r = run(pol, env_id, trials, final_seed(a))
                cell = {"difficulty": d, "anatomy": a, "env": env_id, "policy": pol, "seed": final_seed(a)} | {
                    k: r[k] for k in ("successes", "trials", "steps_mean", "steps_std", "contact_fraction", "peak_force_n")}
                print(json.dumps(cell), flush=True)
                cells.append(cell)
    return cells


def trained_rows(table1: Path) -> list[dict[str, Any]]:
    t = json.loads(table1.read_text())
    return [{"difficulty": t["settings"]["difficulty"], "anatomy": r["anatomy"], "policy": r["method"], "seeds": r["seeds"],
             "success_mean": r["success_mean"], "successes": r["successes"], "trials": r["trials"], "budget": t["settings"]["budget"]}
            for r in t["summary"] if r["method"] != "manual"]


def markdown(cells: list[dict[str, Any]], trained: list[dict[str, Any]]) -> str:
    lines = ["| tier | anatomy | scripted expert | push straight | trained (at the budget, mean over seeds) |", "|---|---|---|---|---|"]
    for d in sorted({c["difficulty"] for c in cells}, key=DIFFICULTIES.index):
        for a in ANATOMIES:
            e = next((c for c in cells if c["difficulty"] == d and c["anatomy"] == a and c["policy"] == "expert"), None)
            p = next((c for c in cells if c["difficulty"] == d and c["anatomy"] == a and c["policy"] == "push"), None)
            tr = [f"{r['policy']} {100 * r['success_mean']:.0f}% ({r['seeds']} seeds, {r['budget']} steps)"
                  for r in trained if r["difficulty"] == d and r["anatomy"] == a]
            fmt = (lambda c: "–" if c is None else f"{c['successes']}/{c['trials']}")
            lines.append(f"| {d} | {a} | {fmt(e)} | {fmt(p)} | {'; '.join(tr) or '–'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m vlpr_bridge.tiers", description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=int, default=30)
    p.add_argument("--difficulty", choices=DIFFICULTIES, action="append", help="tiers to measure (default: all)")
    p.add_argument("--table1", type=Path, default=None, help="a table1.json whose trained rows to add")
    p.add_argument("--out", type=Path, default=None)
    a = p.parse_args(argv)
    cells = measure(a.trials, a.difficulty or list(DIFFICULTIES))
    trained = trained_rows(a.table1) if a.table1 else []
    print(markdown(cells, trained))
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=a.out.parent, suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            json.dump({"cells": cells, "trained": trained, "command": " ".join(["python -m vlpr_bridge.tiers", *(argv or sys.argv[1:])])}, f, indent=1)
        os.replace(tmp, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
