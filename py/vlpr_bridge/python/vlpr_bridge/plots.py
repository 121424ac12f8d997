"""Figures: ``python -m vlpr_bridge.plots {curves,trajectory,run}``.

- ``curves --run runs/A [--run runs/B ...] --out FILE.png``: learning curves (mean episode return and
  success rate against env steps) from each run's ``progress.csv``, one line per run.
- ``trajectory --policy runs/A/policy.safetensors|expert --env vlpr/Coronary-v0 --seed S --out FILE.png``:
  one episode's tip trajectory drawn over the rendered fluoroscopy frame of its last step, coloured by
  the oracle phase of each step.
- ``run --mcap FILE.mcap [--out FILE.png]``: one deployed episode from the daemon's MCAP log: the
  estimated tip trajectory (world x/y), the phases (classifier probabilities when the log has them,
  else the risk ξ, the perception confidence and the holds), and the actions (policy, filtered,
  executed) per step. A log cut by a killed daemon is read up to its last complete chunk.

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


def read_mcap_json(path: Path) -> dict[str, list[dict[str, Any]]]:
    """The JSON messages of an MCAP log, by topic, read linearly up to the first damaged record."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    out: dict[str, list[dict[str, Any]]] = {}
    channels: dict[int, Channel] = {}
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is not None and ch.message_encoding == "json":
                        out.setdefault(ch.topic, []).append(json.loads(rec.data))
        except (McapError, EOFError, ValueError, OSError):
            pass  # truncated file: keep what was read
    return out


def run(mcap: Path, out: Path) -> dict[str, Any]:
    """Draws one deployed episode from its MCAP log."""
    topics = read_mcap_json(mcap)
    steps = topics.get("/control/step", [])
    if not steps:
        raise ValueError(f"{mcap}: no /control/step messages")
    k = np.array([s["step"] for s in steps])

    def col(key: str, j: int | None = None) -> np.ndarray:
        # A step the daemon held before it had an estimate (no frame yet, grip slip, a rejected
        # frame) is logged without the estimate's and the policy's fields: NaN there, a gap in the plot.
        return np.array([float(s[key] if j is None else s[key][j]) if key in s else np.nan for s in steps])

    est = [s for s in steps if "tip_mm" in s]
    if not est:
        raise ValueError(f"{mcap}: no /control/step message carries a tip estimate")
    tip = np.array([s["tip_mm"] for s in est])
    fig, ax = plt.subplots(1, 3, figsize=(16, 4.5))
    sc = ax[0].scatter(tip[:, 0], tip[:, 1], c=[s["step"] for s in est], s=10, cmap="viridis")
    ax[0].plot(tip[:, 0], tip[:, 1], lw=0.6, color="0.5")
    ax[0].set_aspect("equal")
    ax[0].set_title("estimated tip (world x/y, mm)")
    fig.colorbar(sc, ax=ax[0], label="step")
    if all("phase_probs" in s for s in est):
        probs = np.array([s["phase_probs"] for s in est])
        ax[1].stackplot([s["step"] for s in est], probs.T, labels=PHASES, colors=[PHASE_COLOURS[p] for p in PHASES])
        ax[1].set_title("phase probabilities")
    else:
        ax[1].plot(k, col("xi"), label="risk ξ")
        ax[1].plot(k, col("confidence"), label="perception confidence")
        held = [s["step"] for s in steps if s.get("held")]
        if held:
            ax[1].scatter(held, [0.0] * len(held), marker="x", color="red", label="hold")
        ax[1].set_title("risk, confidence, holds (no classifier in the loop)")
    ax[1].set_xlabel("step")
    ax[1].legend(fontsize=8)
    for j, name in enumerate(("translate", "rotate")):
        ax[2].plot(k, col("action", j), lw=0.8, label=f"{name} policy")
        ax[2].plot(k, col("executed_action", j), lw=0.8, ls="--", label=f"{name} executed (prev. step)")
    ax[2].set_ylim(-1.1, 1.1)
    ax[2].set_title("actions")
    ax[2].set_xlabel("step")
    ax[2].legend(fontsize=7)
    fig.suptitle(mcap.name)
    _save(fig, out)
    plt.close(fig)
    lat = [s["latency_ms"]["total"] for s in steps if "latency_ms" in s] or [float("nan")]
    return {"out": str(out), "mcap": str(mcap), "steps": len(steps), "held_without_estimate": len(steps) - len(est), "latency_ms_p50": float(np.percentile(lat, 50)),
            "latency_ms_p99": float(np.percentile(lat, 99)), "robot_states": len(topics.get("/robot/state", []))}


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
    r = sub.add_parser("run", help="one deployed episode from its MCAP log")
    r.add_argument("--mcap", type=Path, required=True)
    r.add_argument("--out", type=Path, default=None)
    a = p.parse_args(argv)
    if a.cmd == "run":
        print(json.dumps(run(a.mcap, a.out or a.mcap.with_suffix(".png"))))
    elif a.cmd == "curves":
        curves(a.run, a.out)
        print(json.dumps({"out": str(a.out), "runs": [str(r) for r in a.run]}))
    else:
        print(json.dumps(trajectory(a.policy, a.env, a.seed, a.out)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
