"""Figures: ``python -m vlpr_bridge.plots {curves,trajectory}``.

- ``curves --run runs/A [--run runs/B ...] --out FILE.png``: learning curves (mean episode return and
  success rate against env steps) from each run's ``progress.csv``, one line per run.
- ``trajectory --policy runs/A/policy.safetensors|expert --env vlpr/Coronary-v0 --seed S --out FILE.png``:
  one episode's tip trajectory drawn over the rendered fluoroscopy frame of its last step, coloured by
  the oracle phase of each step.

PNG files are written atomically (temporary file in the same folder, then renamed).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vlpr_bridge import PHASES  # noqa: E402
from vlpr_bridge.envs import ENV_IDS, make_env  # noqa: E402

PHASE_COLOURS = {"cruise": "#2b8cbe", "bifurcation": "#f4a582", "retraction": "#d6604d", "final_align": "#1a9850"}


def _save(fig: Any, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".png", dir=out.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=120, bbox_inches="tight")
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    plt.close(fig)


def read_progress(run: Path) -> dict[str, np.ndarray]:
    """Columns of ``run/progress.csv`` as float arrays."""
    path = run / "progress.csv"
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise SystemExit(f"{path}: no rows")
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def curves(runs: list[Path], out: Path) -> None:
    fig, (ax_r, ax_s) = plt.subplots(1, 2, figsize=(10, 3.6))
    for run in runs:
        p = read_progress(run)
        label = run.name
        ax_r.plot(p["env_steps"], p["return_mean"], label=label)
        ax_s.plot(p["env_steps"], p["success_rate"], label=label)
    ax_r.set_xlabel("env steps")
    ax_r.set_ylabel("mean episode return")
    ax_s.set_xlabel("env steps")
    ax_s.set_ylabel("success rate")
    ax_s.set_ylim(-0.02, 1.02)
    from matplotlib.ticker import FuncFormatter

    for ax in (ax_r, ax_s):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _pos: f"{x / 1000:g}k" if x else "0"))
    _save(fig, out)


def trajectory(policy: str, env_id: str, seed: int, out: Path) -> dict[str, Any]:
    env = make_env(env_id, context="oracle", render_mode="rgb_array")
    if policy == "expert":
        act = lambda _obs: env.expert_action()  # noqa: E731
    else:
        from vlpr_bridge.policy_io import load_policy

        pol, _ = load_policy(policy)
        act = pol.act
    obs, info = env.reset(seed=seed)
    tips = [env._env.render_frame()["tip_px"]]
    phases = [int(info.get("oracle", 0))]
    steps = 0
    while True:
        obs, _, term, trunc, info = env.step(act(obs))
        steps += 1
        tips.append(env._env.render_frame()["tip_px"])
        phases.append(int(info["oracle"]))
        if term or trunc:
            break
    frame = env._env.render_frame()["pixels"]
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.imshow(frame, cmap="gray", vmin=0, vmax=255)
    xy = np.asarray(tips)
    for k in range(1, len(xy)):
        name = PHASES[phases[k]]
        ax.plot(xy[k - 1 : k + 1, 0], xy[k - 1 : k + 1, 1], color=PHASE_COLOURS[name], lw=2)
    for name, colour in PHASE_COLOURS.items():
        ax.plot([], [], color=colour, lw=2, label=name)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_axis_off()
    ax.set_title(f"{env_id}, {Path(policy).parent.name if policy != 'expert' else 'expert'}, seed {seed}: "
                 f"{'success' if info['success'] else info['end']} in {steps} steps", fontsize=9)
    _save(fig, out)
    return {"out": str(out), "steps": steps, "success": bool(info["success"])}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m vlpr_bridge.plots", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("curves", help="learning curves from runs' progress.csv")
    c.add_argument("--run", type=Path, action="append", required=True)
    c.add_argument("--out", type=Path, required=True)
    t = sub.add_parser("trajectory", help="one episode's tip trajectory over the rendered anatomy")
    t.add_argument("--policy", required=True)
    t.add_argument("--env", choices=ENV_IDS, default="vlpr/Coronary-v0")
    t.add_argument("--seed", type=int, default=5000)
    t.add_argument("--out", type=Path, required=True)
    a = p.parse_args(argv)
    if a.cmd == "curves":
        curves(a.run, a.out)
        print(json.dumps({"out": str(a.out), "runs": [str(r) for r in a.run]}))
    else:
        print(json.dumps(trajectory(a.policy, a.env, a.seed, a.out)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
