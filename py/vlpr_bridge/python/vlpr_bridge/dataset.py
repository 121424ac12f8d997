"""Procedural-state dataset: ``python -m vlpr_bridge.dataset --episodes N --seed S --out data/NAME``.

Records (o_t, g*_t) pairs, o_t = (I_t, s_pose, g_goal, s_geo) as the env's ``classifier_inputs``
gives them and g*_t the privileged oracle label of the same state, with the rule classifier's label
beside it, from a mix of behaviours over randomised anatomies of all three kinds (each episode's
anatomy and target are drawn from its episode seed, so disjoint seed ranges give disjoint anatomies).

Behaviours (drawn per episode): ``expert`` (the scripted expert with Gaussian action noise),
``detour`` (the expert, but a window of steps with the rotation flipped, a forced push or a pull:
wrong branches, stalls and buckling, then recovery — this is where retraction comes from),
``random`` (uniform actions with a forward bias) and ``policy`` (a trained policy from ``--policy``,
``policy.safetensors`` of :mod:`vlpr_bridge.policy_io`, with action noise).

On-disk format (readable with NumPy alone, see the ``README.md`` card written beside it):
``shard-00000.npz`` … each with the arrays of :data:`FIELDS` (sample axis first) and ``index.json``
with the field list, the shards, counts per class and anatomy, and the generating command. Within a
shard samples of one episode are contiguous and in step order.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vlpr_bridge import _native
from vlpr_bridge import layout as _layout
from vlpr_bridge.atomic import atomic_path, atomic_write_text

FORMAT = "vlpr-procedural-dataset"
FORMAT_VERSION = 1
PHASES = list(_native.PHASES)
KINDS = list(_native.ANATOMY_KINDS)
BEHAVIOURS = ["expert", "detour", "random", "policy"]
CROP = 64
# name -> (dtype, per-sample shape)
FIELDS: dict[str, tuple[str, tuple[int, ...]]] = {
    "image": ("uint8", (CROP, CROP)),
    "s_pose": ("float32", (_native.POSE_DIM,)),
    "g_goal": ("float32", (_native.GOAL_DIM,)),
    "s_geo": ("float32", (_native.GEO_DIM,)),
    "s_map": ("float32", (_native.MAP_DIM,)),
    "oracle": ("int8", ()),
    "rule": ("int8", ()),
    "episode": ("int32", ()),
    "step": ("int32", ()),
    "anatomy": ("int8", ()),
    "behaviour": ("int8", ()),
    "episode_seed": ("int64", ()),
}
INPUTS = ("image", "s_pose", "g_goal", "s_geo", "s_map")
# Fields a dataset written before they existed may lack (s_map: the vessel-map cues, layout
# "classifier_map"); a model that needs one refuses such a dataset by name.
OPTIONAL_FIELDS = ("s_map",)


def episode_seed(seed: int, episode: int) -> int:
    """The simulator seed of ``episode`` of a dataset generated with ``seed`` (anatomy, target, noise)."""
    return (int(seed) * 1_000_003 + int(episode)) % (2**62)


@dataclass
class Dataset:
    """A dataset in memory: one array per field, samples on axis 0."""

    arrays: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.arrays["oracle"].shape[0])

    def __getitem__(self, key: str) -> np.ndarray:
        return self.arrays[key]

    def inputs(self, idx: np.ndarray | slice | None = None) -> dict[str, np.ndarray]:
        """o_t of the selected samples as the env's ``model`` context batches it."""
        sel = slice(None) if idx is None else idx
        return {k: self.arrays[k][sel] for k in INPUTS + ("history", "map_history") if k in self.arrays}

    def with_history(self, k: int) -> Dataset:
        """Adds ``history`` [N, k+1, 24]: (s_pose, g_goal, s_geo) of steps t, t-1, ..., t-k of each
        episode, and ``map_history`` [N, k+1, 3] (s_map of the same steps) where the dataset has s_map."""
        if k > 0:
            from vlpr_bridge.classifier.compact import dataset_history, vec_of

            self.arrays["history"] = dataset_history(self.arrays["episode"], self.arrays["step"], vec_of(self.arrays), k)
            if "s_map" in self.arrays:
                self.arrays["map_history"] = dataset_history(self.arrays["episode"], self.arrays["step"],
                                                             np.asarray(self.arrays["s_map"], np.float32), k)
        return self

    def subset(self, idx: np.ndarray) -> Dataset:
        return Dataset({k: v[idx] for k, v in self.arrays.items()}, dict(self.meta))

    def counts(self) -> dict[str, Any]:
        return counts_of(self.arrays)


def counts_of(a: dict[str, np.ndarray]) -> dict[str, Any]:
    lab, an = a["oracle"].astype(np.int64), a["anatomy"].astype(np.int64)
    per_class = {p: int((lab == i).sum()) for i, p in enumerate(PHASES)}
    per_anatomy = {k: {p: int(((an == j) & (lab == i)).sum()) for i, p in enumerate(PHASES)} for j, k in enumerate(KINDS)}
    beh = a["behaviour"].astype(np.int64)
    per_behaviour = {b: int((beh == i).sum()) for i, b in enumerate(BEHAVIOURS)}
    return {"samples": int(lab.size), "episodes": int(np.unique(a["episode"]).size), "per_class": per_class,
            "per_anatomy": per_anatomy, "per_behaviour": per_behaviour}


class _Policy:
    def __init__(self, path: str | Path) -> None:
        from vlpr_bridge.policy_io import load_policy

        self.net, _ = load_policy(path)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(self.net.act(obs[None]))[0]


def _kind_of(env: _native.Env) -> int:
    anat = env.anatomy
    name = anat.name.lower() if anat is not None else ""
    for j, k in enumerate(KINDS):
        if name.startswith(k):
            return j
    return -1


def record_episodes(
    episodes: range | list[int],
    *,
    seed: int,
    kinds: list[str] | None = None,
    max_steps: int = 200,
    policy: str | Path | None = None,
    mix: dict[str, float] | None = None,
    state: str = "sim",
    render_config: Any = None,
    on_step: Callable[[_native.Env, dict[str, Any]], None] | None = None,
) -> Iterator[dict[str, np.ndarray]]:
    """Yields one dict of field arrays per episode (steps 0..T, the reset state included).

    ``state="sim"`` records the classifier inputs from the simulator's tip (the training data).
    ``state="perception"`` records them as a deployed loop has them: the frame is rendered (with the
    renderer's noise, drift and distractors; ``render_config`` a ``RenderConfig``), perception
    detects and lifts the tip (:class:`vlpr_bridge.perception.Perception`, fed only the frame, the
    inserted length and the commanded rotation), s_pose/g_goal/s_geo come from that estimate and the
    image is the crop cut from the frame around the detected tip. The oracle label stays the
    simulator's (it is what the classifier is scored against); the rule label is then -1, since the
    rule reads the simulator's state.

    ``on_step(env, info)``, if given, is called with the env and its info after the reset and after
    every step, in the order of the recorded rows (one call per row): analyses read the simulator's
    privileged state there (contact, host branch, wire nodes) beside what was recorded."""
    if state not in ("sim", "perception"):
        raise _native.InvalidConfig(f"unknown state {state!r} (expected 'sim' or 'perception')")
    env = _native.Env(kinds=list(kinds or KINDS), **({"render_config": render_config} if render_config is not None else {}))
    perceive = state == "perception"
    pol = _Policy(policy) if policy is not None else None
    weights = dict(mix or {"expert": 0.35, "detour": 0.45, "random": 0.2, "policy": 0.0})
    if pol is not None and weights.get("policy", 0.0) == 0.0:
        weights["policy"] = 0.25
    if pol is None:
        weights["policy"] = 0.0
    names = [b for b in BEHAVIOURS if weights.get(b, 0.0) > 0]
    probs = np.array([weights[b] for b in names], dtype=np.float64)
    probs /= probs.sum()
    for ep in episodes:
        es = episode_seed(seed, ep)
        rng = np.random.default_rng(es ^ 0x5DEECE66D)
        beh = names[int(rng.choice(len(names), p=probs))]
        obs, info = env.reset(es)
        if on_step is not None:
            on_step(env, info)
        kind = _kind_of(env)
        noise = float(rng.choice([0.05, 0.15, 0.3]))
        # detour: a window [t0, t0 + len) with a perturbation mode
        t0 = int(rng.integers(3, 60))
        dlen = int(rng.integers(6, 30))
        mode = int(rng.integers(0, 4))  # 0 flip rotation, 1 push, 2 random, 3 push + rotate
        fwd = float(rng.uniform(0.0, 0.6))
        rows: dict[str, list[Any]] = {k: [] for k in FIELDS}
        perc = _native.Perception(env.anatomy, env.target, **({"render_config": render_config} if render_config is not None else {})) if perceive else None
        rotation_deg, last = 0.0, (0.0, 0.0)

        def inputs(info: dict[str, Any]) -> dict[str, Any]:
            if perc is None:
                return env.classifier_inputs()
            frame = env.render_frame()["pixels"]
            return perc.process(frame, inserted_mm=float(info["inserted_mm"]), rotation_deg=rotation_deg,
                                last_action=last, classifier=True)["classifier"]

        t = 0
        while True:
            ci = inputs(info)
            for k in INPUTS:
                rows[k].append(ci[k])
            rows["oracle"].append(int(info["oracle"]))
            rows["rule"].append(-1 if perceive else int(info["rule"]))
            rows["step"].append(t)
            if t >= max_steps:
                break
            if beh == "random":
                a = rng.uniform(-1.0, 1.0, 2)
                a[0] = np.clip(a[0] + fwd, -1.0, 1.0)
            elif beh == "policy" and pol is not None:
                a = pol(obs) + noise * rng.normal(size=2)
            else:
                a = env.expert_action().astype(np.float64) + noise * rng.normal(size=2)
                if beh == "detour" and t0 <= t < t0 + dlen:
                    if mode == 0:
                        a[1] = -a[1] if abs(a[1]) > 0.05 else rng.choice([-1.0, 1.0])
                        a[0] = max(a[0], 0.5)
                    elif mode == 1:
                        a = np.array([1.0, rng.normal(0.0, 0.2)])
                    elif mode == 2:
                        a = rng.uniform(-1.0, 1.0, 2)
                    else:
                        a = np.array([1.0, rng.choice([-1.0, 1.0])])
            a = np.clip(a, -1.0, 1.0)
            obs, _r, term, trunc, info = env.step(a)
            if on_step is not None:
                on_step(env, info)
            rotation_deg += float(np.degrees(info["rotate_delta_rad"]))
            last = (float(a[0]), float(a[1]))
            t += 1
            if term or trunc:
                ci = inputs(info)
                for k in INPUTS:
                    rows[k].append(ci[k])
                rows["oracle"].append(int(info["oracle"]))
                rows["rule"].append(-1 if perceive else int(info["rule"]))
                rows["step"].append(t)
                break
        n = len(rows["step"])
        out = {k: np.asarray(rows[k], dtype=FIELDS[k][0]) for k in INPUTS + ("oracle", "rule", "step")}
        out["episode"] = np.full(n, ep, np.int32)
        out["anatomy"] = np.full(n, kind, np.int8)
        out["behaviour"] = np.full(n, BEHAVIOURS.index(beh), np.int8)
        out["episode_seed"] = np.full(n, es, np.int64)
        yield out


def concat(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    if not parts:
        return {k: np.zeros((0, *s), dtype=d) for k, (d, s) in FIELDS.items()}
    keys = [k for k in FIELDS if k not in OPTIONAL_FIELDS or all(k in p for p in parts)]
    return {k: np.concatenate([p[k] for p in parts]) for k in keys}


def write(out: str | Path, parts: list[dict[str, np.ndarray]], *, command: str, shard_size: int = 8192,
          extra: dict[str, Any] | None = None) -> Path:
    """Writes episode arrays as npz shards (episodes never split) + ``index.json`` + ``README.md``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    shards: list[dict[str, Any]] = []
    buf: list[dict[str, np.ndarray]] = []
    nbuf = 0

    def flush() -> None:
        nonlocal buf, nbuf
        if not buf:
            return
        a = concat(buf)
        name = f"shard-{len(shards):05d}.npz"
        with atomic_path(out / name, suffix=".npz") as tmp:
            np.savez_compressed(tmp, **a)
        shards.append({"file": name, "samples": int(a["oracle"].size),
                       "episodes": [int(a["episode"].min()), int(a["episode"].max())]})
        buf, nbuf = [], 0

    for p in parts:
        buf.append(p)
        nbuf += p["oracle"].size
        if nbuf >= shard_size:
            flush()
    flush()
    whole = concat(parts)
    allc = counts_of(whole)
    index = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "layout": _layout.CLASSIFIER, "layout_version": _layout.version(_layout.CLASSIFIER),
        **({"map_layout_version": _layout.version(_layout.CLASSIFIER_MAP)} if "s_map" in whole else {}),
        "phases": PHASES, "anatomy_kinds": KINDS, "behaviours": BEHAVIOURS,
        "fields": {k: {"dtype": d, "shape": list(s)} for k, (d, s) in FIELDS.items() if k in whole},
        "shards": shards, "counts": allc, "command": command, **(extra or {}),
    }
    # the shards first, the index last: a reader never sees an index naming a missing shard
    atomic_write_text(out / "README.md", _card(index))
    atomic_write_text(out / "index.json", json.dumps(index, indent=1) + "\n")
    return out


def _card(index: dict[str, Any]) -> str:
    c = index["counts"]
    lines = [
        f"# Procedural-state dataset ({index['format']} v{index['format_version']})", "",
        f"Generated by: `{index['command']}`", "",
        f"{c['samples']} samples from {c['episodes']} episodes, layout version {index['layout_version']}.", "",
        "## Counts (oracle label)", "",
        "| anatomy | " + " | ".join(PHASES) + " | total |", "|---" * (len(PHASES) + 2) + "|",
    ]
    for k in KINDS:
        row = c["per_anatomy"][k]
        lines.append(f"| {k} | " + " | ".join(str(row[p]) for p in PHASES) + f" | {sum(row.values())} |")
    lines.append("| all | " + " | ".join(str(c["per_class"][p]) for p in PHASES) + f" | {c['samples']} |")
    lines += ["", "Behaviours (samples): " + ", ".join(f"{b} {n}" for b, n in c["per_behaviour"].items()), "",
              "## Format", "",
              "`shard-NNNNN.npz` (NumPy `np.load`), arrays with the sample axis first; `index.json` lists the",
              "shards, fields, phase/anatomy/behaviour names (the integer codes index these lists) and counts.",
              "Samples of one episode are contiguous, in step order (`step` 0 is the reset state).", "",
              "| field | dtype | shape | meaning |", "|---|---|---|---|"]
    meaning = {
        "image": "tip crop I_t (fluoroscopy-like, grey)", "s_pose": "tip pose (see vlpr-sim features.rs)",
        "g_goal": "target in the tip frame /50 mm, distance /100 mm", "s_geo": "local geometry cues",
        "s_map": "vessel-map cues, mm: wall clearance, off-path depth, overshoot (layout classifier_map)",
        "oracle": "oracle phase g*_t (index into phases)", "rule": "rule classifier's phase",
        "episode": "episode id", "step": "step index in the episode", "anatomy": "index into anatomy_kinds",
        "behaviour": "index into behaviours", "episode_seed": "simulator seed of the episode (anatomy, target)",
    }
    for k, (d, s) in FIELDS.items():
        if k in index["fields"]:
            lines.append(f"| `{k}` | {d} | {list(s)} | {meaning[k]} |")
    lines += ["", "```python", "import json, numpy as np", "idx = json.load(open('index.json'))",
              "parts = [np.load(s['file']) for s in idx['shards']]",
              "images = np.concatenate([p['image'] for p in parts])", "```", ""]
    return "\n".join(lines)


def load(path: str | Path) -> Dataset:
    """Reads a dataset written by :func:`write` (all shards, in order)."""
    path = Path(path)
    index = json.loads((path / "index.json").read_text())
    if index.get("format") != FORMAT:
        raise _native.InvalidInput(f"{path}: not a {FORMAT} folder")
    _layout.check(index.get("layout_version"), _layout.CLASSIFIER, path=path)
    has_map = "s_map" in index.get("fields", {})
    if has_map:
        _layout.check(index.get("map_layout_version"), _layout.CLASSIFIER_MAP, path=path)
    parts = []
    for s in index["shards"]:
        with np.load(path / s["file"]) as z:
            parts.append({k: z[k] for k in FIELDS if k in z.files or k not in OPTIONAL_FIELDS})
    return Dataset(concat(parts), index)


def _record_chunk(args: tuple[list[int], int, list[str] | None, int, str | None]) -> list[dict[str, np.ndarray]]:
    eps, seed, kinds, max_steps, policy = args
    return list(record_episodes(eps, seed=seed, kinds=kinds, max_steps=max_steps, policy=policy))


def generate(episodes: int, seed: int, *, first_episode: int = 0, kinds: list[str] | None = None, max_steps: int = 200,
             policy: str | Path | None = None, progress: bool = True, workers: int = 1) -> list[dict[str, np.ndarray]]:
    """Records episodes ``first_episode ..`` in order. Each episode depends only on (seed, episode id), so
    ``workers`` > 1 (processes, chunks of 8 episodes) gives the same arrays as one worker."""
    from tqdm import tqdm

    eps = list(range(first_episode, first_episode + episodes))
    if workers <= 1:
        gen = record_episodes(eps, seed=seed, kinds=kinds, max_steps=max_steps, policy=policy)
        return list(tqdm(gen, total=episodes, disable=not progress, unit="ep", dynamic_ncols=True))
    import multiprocessing as mp

    chunks = [eps[i:i + 8] for i in range(0, len(eps), 8)]
    pol = str(policy) if policy is not None else None
    out: list[dict[str, np.ndarray]] = []
    with mp.get_context("spawn").Pool(workers) as pool, \
            tqdm(total=episodes, disable=not progress, unit="ep", dynamic_ncols=True) as bar:
        for part in pool.imap(_record_chunk, [(c, seed, kinds, max_steps, pol) for c in chunks]):
            out.extend(part)
            bar.update(len(part))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m vlpr_bridge.dataset", description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--kinds", default=",".join(KINDS), help="comma-separated anatomy kinds")
    p.add_argument("--max-steps", type=int, default=200, help="steps recorded per episode at most")
    p.add_argument("--policy", type=Path, default=None, help="policy.safetensors of a trained policy to add as a behaviour")
    p.add_argument("--shard-size", type=int, default=8192)
    p.add_argument("--workers", type=int, default=1, help="recording processes (the arrays do not depend on it)")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    argv_s = sys.argv[1:] if argv is None else argv
    command = "python -m vlpr_bridge.dataset " + " ".join(shlex.quote(x) for x in argv_s)
    t0 = time.time()
    parts = generate(a.episodes, a.seed, kinds=a.kinds.split(","), max_steps=a.max_steps, policy=a.policy,
                     progress=not a.no_progress, workers=a.workers)
    out = write(a.out, parts, command=command, shard_size=a.shard_size, extra={"seed": a.seed})
    c = counts_of(concat(parts))
    print(json.dumps({"out": str(out), **{k: c[k] for k in ("samples", "episodes", "per_class")}, "wall_s": round(time.time() - t0, 1)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
