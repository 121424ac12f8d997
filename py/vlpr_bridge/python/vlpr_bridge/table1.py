"""Table I as a Ray Tune experiment: ``python -m vlpr_bridge.table1 --budget N --seeds K --out docs/table1``.

Each Tune trial is one (method, seed): it trains on the difficulty tier's Mixed env (``--difficulty``,
default ``hard``; ``--obs`` default ``local``, the paper's state) for ``--budget`` env steps, in
chunks of ``--eval-every`` env steps; after each chunk the exported policy is evaluated on
``--eval-trials`` held-out Mixed episodes (the periodic evaluation behind "env steps to 90%"), and at
the end on ``--trials`` held-out episodes per anatomy (coronary, carotid, renal) of the tier. Method
keys (the paper's rows):

- ``proposed``: SAC, success replay 0.3, the shipped classifier in the loop (``context=model``)
- ``wo_mllm``: the same with the rule classifier (``context=rule``)
- ``sac_standard``: SAC, static reward, no success replay
- ``td3``, ``ppo``, ``ddpg``: Stable-Baselines3, static reward
- ``manual``: the scripted expert (no training; one run, its ``seed`` is 0)
- ``oracle``: SAC, success replay 0.3, the oracle's context (an upper reference)
- ``sac_replay``: SAC, static reward, success replay 0.3. Not a row of the paper: the diagnostic
  between ``sac_standard`` and ``wo_mllm``/``proposed``, which differ from it in the reward only, so
  that the effect of the context-aware reward is not confounded with that of success replay
- ``proposed_w0``, ``oracle_w0``: ``proposed`` and ``oracle`` with the shared base weights of
  ``crates/reward/reward-shared-w0.toml`` (every phase's w0 equal to the static reward's W, progress
  0 in retraction): the context-aware reward that differs from the static one only by the paper's
  (1 ± xi) factors and the suppressed progress in retraction. Diagnostic rows of the base weights,
  which the paper leaves to empirical tuning per phase
- ``proposed_w0_xi0``: ``proposed_w0`` with the risk indicator off (every lambda 0, so xi = 0:
  ``crates/reward/reward-shared-w0-xi0.toml``): the static reward but for the suppressed progress in
  retraction
- ``proposed_w0_lowxi``: ``proposed_w0`` with every lambda a quarter of the shipped one
  (``crates/reward/reward-shared-w0-lowxi.toml``): xi's median on the scripted expert's runs about
  0.1 instead of 0.25-0.40

``--methods`` defaults to the paper's eight rows (:data:`PAPER_ROWS`); the diagnostic rows run when named.

Resumable at every level: a finished trial leaves ``runs/METHOD-sSEED/result.json`` and is not run
again; an unfinished one continues from its last finished chunk (training checkpoints are written
only at chunk ends, so the continuation equals an uninterrupted run of the same chunks). A trial
run alone (``--trial METHOD:SEED``, no Ray) gives the same result as in the sweep. Ray runs
locally by default (``--max-concurrent`` trials at a time, one CPU each); ``--address`` sends the
trials to a running Ray cluster (``ray start --head`` there; the output folder must be shared).

Held-out seeds: the periodic evaluation uses episode seeds ``6_100_000 + k``, the final one
``7_300_000 + 10_000 * anatomy_index + k``; training episodes use 64-bit hashes of the training seed
(``vlpr_sim::batch::episode_seed``), and no development run looked at these ranges.

Outputs under ``--out``: ``table1.json`` (``cells``: one per method, anatomy and seed, with
``method, anatomy, tier, difficulty, env, seed, successes, trials, steps_mean, steps_std,
contact_fraction, peak_force_n, steps_to_90, policy``; ``summary`` per method and anatomy; the run
settings), ``table1.md``, ``learning_curves.png`` (periodic success against env steps, mean over
seeds with the min–max band), ``success_by_anatomy.png``, and ``policies/METHOD-sSEED/policy.safetensors``
with its run's ``config.json`` (the policy of each cell, small enough to commit). ``evaluate --policy P --env ENV --trials T
--seed 7300000+10000*i`` re-runs a cell. ``--smoke`` shrinks everything for a test run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

METHODS: dict[str, dict[str, Any]] = {
    "proposed": {"algo": "sac", "context": "model", "success_replay": 0.3},
    "wo_mllm": {"algo": "sac", "context": "rule", "success_replay": 0.3},
    "sac_standard": {"algo": "sac", "context": "static", "success_replay": 0.0},
    "td3": {"algo": "td3", "context": "static"},
    "ppo": {"algo": "ppo", "context": "static"},
    "ddpg": {"algo": "ddpg", "context": "static"},
    "manual": {"algo": "expert"},
    "oracle": {"algo": "sac", "context": "oracle", "success_replay": 0.3},
    "sac_replay": {"algo": "sac", "context": "static", "success_replay": 0.3},
    "proposed_w0": {"algo": "sac", "context": "model", "success_replay": 0.3, "reward_config": "reward-shared-w0.toml"},
    "oracle_w0": {"algo": "sac", "context": "oracle", "success_replay": 0.3, "reward_config": "reward-shared-w0.toml"},
    "proposed_w0_xi0": {"algo": "sac", "context": "model", "success_replay": 0.3, "reward_config": "reward-shared-w0-xi0.toml"},
    "proposed_w0_lowxi": {"algo": "sac", "context": "model", "success_replay": 0.3, "reward_config": "reward-shared-w0-lowxi.toml"},
}
# The paper's rows (issue 15's method keys): the default of ``--methods``; the others are diagnostics, run by name.
PAPER_ROWS = ("proposed", "wo_mllm", "sac_standard", "td3", "ppo", "ddpg", "manual", "oracle")
# A method's ``reward_config`` names a file in crates/reward/ (the repository's, not the working directory's).
REWARD_DIR = Path(__file__).resolve().parents[4] / "crates" / "reward"
ANATOMIES = ("coronary", "carotid", "renal")
TIERS = ("sim", "deployed")
CLASSIFIER = "vlpr_bridge.classifier:default_classifier"
PERIODIC_SEED = 6_100_000
FINAL_SEED = 7_300_000


def final_seed(anatomy: str) -> int:
    """Base episode seed of the final evaluation on one anatomy."""
    return FINAL_SEED + 10_000 * ANATOMIES.index(anatomy)


def trial_name(method: str, seed: int) -> str:
    return f"{method}-s{seed}"


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def _train_chunk(cfg: dict[str, Any], spec: dict[str, Any], run: Path, steps: int) -> None:
    from vlpr_bridge import train

    argv = ["--algo", spec["algo"], "--context", spec["context"], "--env", cfg["train_env"], "--obs", cfg["obs"],
            "--steps", str(steps), "--seed", str(cfg["seed"]), "--out", str(run), "--num-envs", str(cfg["num_envs"]),
            "--learning-starts", str(cfg["learning_starts"]), "--updates-per-step", str(cfg["updates_per_step"]),
            "--batch-size", str(cfg["batch_size"]), "--buffer-size", str(cfg["buffer_size"]),
            "--checkpoint-every", str(10**12), "--torch-threads", "1", "--no-progress"]
    if (run / "config.json").is_file():
        argv.append("--resume")  # train refuses --resume without the run's config (the first chunk has none)
    if spec["algo"] == "sac":
        argv += ["--success-replay", str(spec["success_replay"])]
    if spec["context"] == "model":
        argv += ["--classifier", CLASSIFIER]
    if spec.get("reward_config"):
        reward = REWARD_DIR / spec["reward_config"]
        if not reward.is_file():
            raise FileNotFoundError(f"{run.name}: the method's reward config {reward} does not exist (run from a checkout)")
        argv += ["--reward-config", str(reward)]
    if train.main(argv) != 0:
        raise RuntimeError(f"training {run.name} to {steps} steps failed")


def _evaluate(policy: str, env_id: str, trials: int, seed: int, obs: str) -> dict[str, Any]:
    from vlpr_bridge.evaluate import run

    return run(policy, env_id, trials, seed, obs=None if policy not in ("expert", "push") else obs)


def classifier_provenance() -> dict[str, Any]:
    """Which classifier the ``proposed`` row has in its loop: the shipped default's folder and the
    SHA-256 of its weights (so a row trained before the classifier was retrained is recognisable)."""
    import hashlib

    from vlpr_bridge.classifier import default_model_path

    p = default_model_path()
    w = p / "model.safetensors"
    shown = os.path.relpath(p, Path.cwd()) if Path.cwd() in p.resolve().parents else str(p)
    return {"path": shown, "sha256": hashlib.sha256(w.read_bytes()).hexdigest() if w.is_file() else None}


def steps_to_threshold(curve: list[dict[str, Any]], threshold: float = 0.9) -> int | None:
    """The first periodic-evaluation point whose success rate reaches ``threshold`` (None if none)."""
    for p in curve:
        if p["success_rate"] >= threshold:
            return int(p["env_steps"])
    return None


def run_trial(cfg: dict[str, Any]) -> dict[str, Any]:
    """One (method, seed): train in chunks with periodic evaluation, then the final evaluation.
    Idempotent and resumable (see the module docs). Returns the trial's result."""
    import torch

    from vlpr_bridge.envs import tier_env_id

    torch.set_num_threads(1)
    out = Path(cfg["out"])
    method, seed = cfg["method"], int(cfg["seed"])
    spec = METHODS[method]
    name = trial_name(method, seed)
    run = out / "runs" / name
    done = run / "result.json"
    if done.exists():
        return json.loads(done.read_text())
    run.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    cfg = dict(cfg) | {"train_env": tier_env_id("mixed", cfg["difficulty"])}
    curve_path = run / "curve.json"
    curve: list[dict[str, Any]] = json.loads(curve_path.read_text()) if curve_path.exists() else []
    if not any((run / f).exists() for f in ("checkpoint.pt", "checkpoint_sb3.zip")):
        curve = []  # evaluation points without the training state they came from: start the trial over
    if spec["algo"] == "expert":
        policy = "expert"
    else:
        budget, every = int(cfg["budget"]), int(cfg["eval_every"])
        points = list(range(every, budget, every)) + [budget]
        for target in points:
            if any(p["env_steps"] == target for p in curve):
                continue
            _train_chunk(cfg, spec, run, target)
            r = _evaluate(str(run / "policy.safetensors"), cfg["train_env"], int(cfg["eval_trials"]), PERIODIC_SEED, cfg["obs"])
            curve.append({"env_steps": target, "success_rate": r["success_rate"], "successes": r["successes"], "trials": r["trials"]})
            _atomic_write(curve_path, json.dumps(curve, indent=1))
        policy = str(run / "policy.safetensors")
    cells = []
    for anatomy in ANATOMIES:
        env_id = tier_env_id(anatomy, cfg["difficulty"])
        r = _evaluate(policy, env_id, int(cfg["trials"]), final_seed(anatomy), cfg["obs"])
        cells.append({"anatomy": anatomy, "env": env_id, "eval_seed": final_seed(anatomy)} |
                     {k: r[k] for k in ("successes", "trials", "steps_mean", "steps_std", "contact_fraction", "peak_force_n", "obs")})
    result = {"method": method, "seed": seed, "difficulty": cfg["difficulty"], "budget": int(cfg["budget"]), "obs": cfg["obs"],
              "curve": curve, "steps_to_90": steps_to_threshold(curve), "cells": cells, "policy": policy,
              "wall_s": round(time.time() - t0, 1)}
    if spec.get("context") == "model":
        result["classifier"] = classifier_provenance()
    _atomic_write(done, json.dumps(result, indent=1))
    return result


DEPLOY_BIN = Path("target/release/examples/deploy")
TWIN_CONFIG = Path("crates/robot/twin-gap.toml")


#: Attempts at an episode that ends in ``Timeout`` before the sweep stops on it.
TIMEOUT_ATTEMPTS = 3


def _deploy_episode(policy: str, anatomy_json: Path, target: str, seed: int, twin_config: Path, deploy_bin: Path,
                    timeout_s: float) -> dict[str, Any]:
    """One held-out episode through the deployed loop: the twin (with the reality gap of
    ``twin_config``) and the daemon (perception state) as separate processes over iceoryx2.

    An episode that ends in ``Timeout`` (the twin received no command for its
    ``command_timeout_s``: the daemon stalled, as on a machine too loaded for ten real-time
    deploys) says nothing about the policy. It is run again, up to :data:`TIMEOUT_ATTEMPTS` times in
    all, and a sweep that cannot get past it stops with an error instead of counting a failure."""
    import subprocess

    cmd = [str(deploy_bin), "--policy", policy, "--anatomy", str(anatomy_json), "--target", target, "--trials", "1",
           "--seed", str(seed), "--state", "perception", "--twin-config", str(twin_config), "--mcap-dir",
           str(anatomy_json.parent / "mcap"), "--log-frames-every", "1000000", "--json"]
    for attempt in range(TIMEOUT_ATTEMPTS):
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
        lines = [json.loads(x) for x in p.stdout.splitlines() if x.startswith("{")]
        if p.returncode != 0 or not lines:
            raise RuntimeError(f"deploy failed ({p.returncode}): {' '.join(cmd)}\n{p.stderr[-2000:]}")
        summary, episodes = lines[-1], lines[:-1]
        ep = episodes[0] if episodes else {}
        if ep.get("end") != "Timeout":
            break
    else:
        raise RuntimeError(f"deploy ended in Timeout {TIMEOUT_ATTEMPTS} times (the daemon sent no command within the "
                           f"twin's command_timeout_s; is the machine overloaded?): {' '.join(cmd)}")
    return {"success": bool(summary["successes"] == 1), "steps": summary["steps_mean"] if summary["successes"] else None,
            "peak_force_n": float(ep.get("peak_force_n", float("nan"))), "end": ep.get("end"),
            "contact_fraction": (float(ep["contact_steps"]) / max(1.0, float(ep["steps"]))) if ep.get("steps") and "contact_steps" in ep else None,
            "latency_ms_p99": summary.get("latency_ms_p99")}


def run_deployed(cfg: dict[str, Any], result: dict[str, Any]) -> list[dict[str, Any]]:
    """The ``deployed`` tier of one finished trial: the same held-out episodes as its ``sim`` cells
    (the tier's env draws the anatomy and the target from each episode seed), each run through the
    daemon and the twin (``--deploy-bin``, ``--twin-config``: perception state, the twin's reality gap,
    the camera's rate and latency). Resumable: ``runs/NAME/deployed.json`` holds the episodes done."""
    import concurrent.futures as cf

    from vlpr_bridge.envs import make_env, tier_env_id

    out = Path(cfg["out"])
    name = trial_name(result["method"], result["seed"])
    run = out / "runs" / name
    done_path = run / "deployed.json"
    done: dict[str, Any] = json.loads(done_path.read_text()) if done_path.exists() else {}
    # Episodes recorded as Timeout before the retry existed are run again.
    done = {k: v for k, v in done.items() if v.get("end") != "Timeout"}
    policy = str(trial_policy(out, result))
    work = Path(tempfile.mkdtemp(prefix=f"vlpr-deployed-{name}-"))
    cells = []
    try:
        for anatomy in ANATOMIES:
            env_id = tier_env_id(anatomy, result["difficulty"])
            env = make_env(env_id)
            jobs = []
            for k in range(int(cfg["trials"])):
                seed = final_seed(anatomy) + k
                if f"{anatomy}:{seed}" in done:
                    continue
                env.reset(seed=seed)
                a, t = env.unwrapped.native.anatomy, env.unwrapped.native.target
                if a is None or t is None:
                    raise RuntimeError(f"{env_id} has no world after reset({seed})")
                f = work / f"{anatomy}-{seed}" / "anatomy.json"
                f.parent.mkdir(parents=True, exist_ok=True)
                f.write_text(a.to_json())
                jobs.append((f"{anatomy}:{seed}", f, a.target_names[t], seed))
            with cf.ThreadPoolExecutor(max_workers=int(cfg["deploy_jobs"])) as pool:
                futs = {pool.submit(_deploy_episode, policy, f, tname, seed, Path(cfg["twin_config"]), Path(cfg["deploy_bin"]),
                                    float(cfg["deploy_timeout_s"])): key for key, f, tname, seed in jobs}
                for fut in cf.as_completed(futs):
                    done[futs[fut]] = fut.result()
                    _atomic_write(done_path, json.dumps(done, indent=1))
            eps = [done[f"{anatomy}:{final_seed(anatomy) + k}"] for k in range(int(cfg["trials"]))]
            steps = [e["steps"] for e in eps if e["success"] and e["steps"] is not None]
            peaks = [e["peak_force_n"] for e in eps if math.isfinite(e["peak_force_n"])]
            cells.append({"anatomy": anatomy, "env": env_id, "eval_seed": final_seed(anatomy), "successes": sum(e["success"] for e in eps),
                          "trials": len(eps), "steps_mean": float(np.mean(steps)) if steps else None,
                          "steps_std": float(np.std(steps)) if steps else None,
                          "contact_fraction": _mean_or_none([e.get("contact_fraction") for e in eps]),
                          "peak_force_n": float(np.mean(peaks)) if peaks else float("nan"), "obs": result["obs"]})
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return cells


def _tune_summary(r: dict[str, Any]) -> dict[str, Any]:
    """The scalars Tune records for a trial (the full result is the trial's result.json)."""
    d: dict[str, Any] = {"wall_s": r["wall_s"], "steps_to_90": -1 if r["steps_to_90"] is None else r["steps_to_90"]}
    for c in r["cells"]:
        d[f"success_{c['anatomy']}"] = c["successes"] / max(1, c["trials"])
    return d


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of k successes in n trials."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, c - h), min(1.0, c + h))


def _mean_or_none(v: list[Any]) -> float | None:
    x = [float(a) for a in v if a is not None and math.isfinite(float(a))]
    return float(np.mean(x)) if x else None


def trial_policy(out: Path, r: dict[str, Any]) -> Path:
    """The policy file of a finished trial: the run's own while its folder is there, else the copy
    committed under ``out/policies/NAME`` (a clean clone has only ``runs/NAME/result.json``)."""
    src = Path(r["policy"])
    if src.is_file():
        return src
    kept = out / "policies" / trial_name(r["method"], r["seed"]) / "policy.safetensors"
    if kept.is_file():
        return kept
    raise FileNotFoundError(f"{trial_name(r['method'], r['seed'])}: neither {src} nor {kept} exists")


def aggregate(out: Path, results: list[dict[str, Any]], settings: dict[str, Any]) -> dict[str, Any]:
    """table1.json's object from the finished trials; copies each trained policy under out/policies."""
    cells = []
    pol_dir = out / "policies"
    for r in sorted(results, key=lambda r: (list(METHODS).index(r["method"]), r["seed"])):
        name = trial_name(r["method"], r["seed"])
        if r["policy"] == "expert":
            rel = "expert"
        else:
            # policies/NAME/policy.safetensors with the run's config.json beside it: evaluate reads it to
            # check that its held-out draws were never trained on, so the cell re-runs from the copy.
            (pol_dir / name).mkdir(parents=True, exist_ok=True)
            dst = pol_dir / name / "policy.safetensors"
            src = trial_policy(out, r)
            if src.resolve() != dst.resolve():
                shutil.copyfile(src, dst)
                if (src.parent / "config.json").is_file():
                    shutil.copyfile(src.parent / "config.json", pol_dir / name / "config.json")
            # Relative to the working directory (the repository root for the documented command).
            rel = os.path.relpath(dst, Path.cwd()) if Path.cwd() in dst.parents else str(dst)
        for tier, c in [("sim", c) for c in r["cells"]] + [("deployed", c) for c in r.get("deployed_cells", [])]:
            cells.append({"method": r["method"], "anatomy": c["anatomy"], "tier": tier, "difficulty": r["difficulty"], "env": c["env"],
                          "seed": r["seed"], "successes": c["successes"], "trials": c["trials"], "steps_mean": c["steps_mean"],
                          "steps_std": c["steps_std"], "contact_fraction": c["contact_fraction"], "peak_force_n": c["peak_force_n"],
                          "eval_seed": c["eval_seed"], "obs": c["obs"], "budget": r["budget"], "steps_to_90": r["steps_to_90"], "policy": rel})
    summary = []
    for tier, m, a in [(t, m, a) for t in TIERS for m in METHODS for a in ANATOMIES]:
            cs = [c for c in cells if c["method"] == m and c["anatomy"] == a and c["tier"] == tier]
            if not cs:
                continue
            rates = [c["successes"] / c["trials"] for c in cs]
            k, n = sum(c["successes"] for c in cs), sum(c["trials"] for c in cs)
            steps = [c["steps_mean"] for c in cs if c["steps_mean"] is not None]
            s90 = [c["steps_to_90"] for c in cs]
            summary.append({"tier": tier, "method": m, "anatomy": a, "seeds": len(cs), "success_mean": float(np.mean(rates)),
                            "success_std": float(np.std(rates)), "successes": k, "trials": n, "wilson95": list(wilson(k, n)),
                            "steps_mean": float(np.mean(steps)) if steps else None,
                            "contact_fraction": _mean_or_none([c["contact_fraction"] for c in cs]),
                            "peak_force_n": _mean_or_none([c["peak_force_n"] for c in cs]),
                            "steps_to_90": s90})
    return {"settings": settings, "cells": cells, "summary": summary,
            "ordering": {tier: ordering(cells, tier) for tier in TIERS},
            "curves": {trial_name(r["method"], r["seed"]): r["curve"] for r in results if r["curve"]}}


BOOTSTRAP = 10_000


def ordering(cells: list[dict[str, Any]], tier: str, *, reference: str = "proposed", draws: int = BOOTSTRAP,
             seed: int = 0) -> dict[str, Any]:
    """The methods of one tier ranked by success over the three anatomies, with 95% intervals.

    A method's score is its mean success over the anatomies (each anatomy the pooled rate over its seeds).
    The interval is a two-level bootstrap: the training seeds of the method are resampled with
    replacement (seed-to-seed spread, the larger part here), then each resampled cell's episodes
    (binomial with the cell's rate). ``reference − X`` is bootstrapped the same way, independently per
    method; ``p_greater`` is the share of draws where the reference scores above X. Only methods with
    every anatomy are ranked. Deterministic for a given ``seed``."""
    rng = np.random.default_rng(seed)
    per: dict[str, dict[int, dict[str, tuple[int, int]]]] = {}
    for c in cells:
        if c["tier"] != tier:
            continue
        per.setdefault(c["method"], {}).setdefault(int(c["seed"]), {})[c["anatomy"]] = (int(c["successes"]), int(c["trials"]))
    methods = [m for m in METHODS if m in per and all(all(a in v for a in ANATOMIES) for v in per[m].values())]
    boot: dict[str, np.ndarray] = {}
    rows = []
    for m in methods:
        seeds = sorted(per[m])
        k = np.array([[per[m][s][a][0] for a in ANATOMIES] for s in seeds], np.float64)
        n = np.array([[per[m][s][a][1] for a in ANATOMIES] for s in seeds], np.float64)
        point = float(np.mean(k.sum(0) / n.sum(0)))
        pick = rng.integers(0, len(seeds), size=(draws, len(seeds)))
        kk = rng.binomial(n[pick].astype(np.int64), k[pick] / n[pick])
        draw = np.mean(kk.sum(1) / n[pick].sum(1), axis=1)
        boot[m] = draw
        lo, hi = np.quantile(draw, [0.025, 0.975])
        rows.append({"method": m, "seeds": len(seeds), "success": point, "ci95": [float(lo), float(hi)],
                     "per_anatomy": {a: float(k[:, j].sum() / n[:, j].sum()) for j, a in enumerate(ANATOMIES)}})
    rows.sort(key=lambda r: -r["success"])
    for i, r in enumerate(rows):
        r["rank"] = i + 1
    diffs = []
    if reference in boot:
        for m in methods:
            if m == reference:
                continue
            d = boot[reference] - boot[m]
            lo, hi = np.quantile(d, [0.025, 0.975])
            ref_pt = next(r["success"] for r in rows if r["method"] == reference)
            m_pt = next(r["success"] for r in rows if r["method"] == m)
            diffs.append({"method": m, "difference": ref_pt - m_pt, "ci95": [float(lo), float(hi)],
                          "p_greater": float(np.mean(d > 0))})
    return {"tier": tier, "reference": reference, "draws": draws, "ranking": rows, "differences": diffs}


def _ordering_markdown(o: dict[str, Any]) -> list[str]:
    if not o["ranking"]:
        return []
    lines = ["", f"### Ordering, tier `{o['tier']}`", "",
             "Mean success over coronary, carotid and renal (each pooled over its seeds); 95% interval from a "
             f"bootstrap over training seeds and then episodes ({o['draws']} draws). A row with one seed (`manual`, "
             "which has one run, and rows whose other seeds have not run) has an interval from its episodes only, "
             "narrower than the seed-to-seed spread of the trained rows.", "",
             "| rank | method | seeds | success | 95% interval |", "|---|---|---|---|---|"]
    for r in o["ranking"]:
        lo, hi = r["ci95"]
        lines.append(f"| {r['rank']} | {r['method']} | {r['seeds']} | {100 * r['success']:.1f}% | {100 * lo:.1f}–{100 * hi:.1f}% |")
    if o["differences"]:
        lines += ["", f"`{o['reference']}` minus each other row (points of success; 95% interval; share of draws "
                      f"where `{o['reference']}` is higher):", "",
                  "| method | difference | 95% interval | P(reference higher) |", "|---|---|---|---|"]
        for d in o["differences"]:
            lo, hi = d["ci95"]
            lines.append(f"| {d['method']} | {100 * d['difference']:+.1f} | {100 * lo:+.1f} to {100 * hi:+.1f} | {d['p_greater']:.2f} |")
    return lines


def markdown(t: dict[str, Any]) -> str:
    s = t["settings"]
    lines = [f"# Table I (difficulty `{s['difficulty']}`, obs `{s['obs']}`)", "",
             f"Budget {s['budget']} env steps per training run, seeds {s['seeds']}, {s['trials']} held-out trials per anatomy and seed "
             f"(final evaluation seeds {FINAL_SEED} + 10000·anatomy + k). Success: mean ± std over seeds, pooled k/n with its 95% Wilson "
             "interval; steps over successful episodes (mean over seeds); env steps to 90% success in the periodic evaluation "
             f"({s['eval_trials']} Mixed episodes every {s['eval_every']} env steps; '–' where never reached).", "",
             "Tier `sim`: ground-truth state. Tier `deployed`: the same held-out episodes through the daemon and the twin "
             "(perception state, the twin's reality gap and camera timing; `--tier deployed`); the scripted expert reads "
             "privileged state, so `manual` has no deployed row.", ""]
    cls = s.get("classifier") or {}
    stale = sorted(k for k, v in (s.get("classifier_of_trials") or {}).items() if v != cls.get("sha256"))
    if stale:
        lines += [f"The `proposed` trials {', '.join(stale)} ran with another classifier than today's default "
                  f"(`{cls.get('path')}`, SHA-256 {str(cls.get('sha256'))[:12]}…): each result.json names its own.", ""]
    lines += ["| tier | method | anatomy | seeds | success (mean ± std) | pooled (95% CI) | steps | contact fraction | peak force (N) | env steps to 90% |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in t["summary"]:
        lo, hi = r["wilson95"]
        steps = "–" if r["steps_mean"] is None else f"{r['steps_mean']:.1f}"
        s90 = ", ".join("–" if v is None else str(v) for v in r["steps_to_90"]) if r["method"] != "manual" else "n/a"
        cf = "–" if r["contact_fraction"] is None else f"{r['contact_fraction']:.2f}"
        pk = "–" if r["peak_force_n"] is None else f"{r['peak_force_n']:.3f}"
        lines.append(f"| {r.get('tier', 'sim')} | {r['method']} | {r['anatomy']} | {r['seeds']} | {100 * r['success_mean']:.1f} ± "
                     f"{100 * r['success_std']:.1f}% | {r['successes']}/{r['trials']} ({100 * lo:.0f}–{100 * hi:.0f}%) | {steps} | {cf} | "
                     f"{pk} | {s90} |")
    for tier in TIERS:
        lines += _ordering_markdown(t.get("ordering", {}).get(tier, {"ranking": []}))
    missing = s.get("missing", [])
    if missing:
        lines += ["", f"Not yet run ({len(missing)} trials): " + ", ".join(missing) + "."]
    return "\n".join(lines) + "\n"


def figures(t: dict[str, Any], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vlpr_bridge.plots import _save

    fig, ax = plt.subplots(figsize=(6.5, 4))
    for m in METHODS:
        cs = [v for k, v in t["curves"].items() if k.startswith(m + "-s")]
        if not cs:
            continue
        xs = sorted({p["env_steps"] for c in cs for p in c})
        ys = np.array([[next((p["success_rate"] for p in c if p["env_steps"] == x), np.nan) for x in xs] for c in cs])
        mean = np.nanmean(ys, axis=0)
        (line,) = ax.plot(xs, mean, label=f"{m} ({len(cs)} seeds)")
        if len(cs) > 1:
            ax.fill_between(xs, np.nanmin(ys, axis=0), np.nanmax(ys, axis=0), color=line.get_color(), alpha=0.2)
    ax.set_xlabel("env steps")
    ax.set_ylabel("success (periodic held-out evaluation)")
    ax.set_ylim(-0.02, 1.02)
    ax.axhline(0.9, color="grey", lw=0.5, ls="--")
    if t["curves"]:
        ax.legend(fontsize=7)
    _save(fig, out / "learning_curves.png")
    for tier, fname in (("sim", "success_by_anatomy.png"), ("deployed", "success_deployed.png")):
        rows = [r for r in t["summary"] if r.get("tier", "sim") == tier]
        if rows:
            _bars(plt, rows, out / fname, tier)


def _bars(plt: Any, summary: list[dict[str, Any]], path: Path, tier: str) -> None:
    from vlpr_bridge.plots import _save

    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    methods = [m for m in METHODS if any(r["method"] == m for r in summary)]
    w = 0.8 / max(1, len(ANATOMIES))
    for j, a in enumerate(ANATOMIES):
        vals, errs = [], []
        for m in methods:
            r = next((r for r in summary if r["method"] == m and r["anatomy"] == a), None)
            vals.append(r["success_mean"] if r else np.nan)
            errs.append(r["success_std"] if r else 0.0)
        ax.bar(np.arange(len(methods)) + (j - 1) * w, vals, w, yerr=errs, label=a, capsize=2)
    ax.set_xticks(np.arange(len(methods)), methods, rotation=20, fontsize=8)
    ax.set_ylabel(f"success, tier {tier} (held-out, mean ± std)")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=7)
    _save(fig, path)


def _sweep_command(argv: list[str]) -> str:
    """The sweep's command line: ``argv`` without ``--aggregate-only`` and ``--trial X``."""
    out, skip = [], False
    for x in argv:
        if skip:
            skip = False
        elif x == "--trial":
            skip = True
        elif x != "--aggregate-only" and not x.startswith("--trial="):
            out.append(x)
    return " ".join(["python -m vlpr_bridge.table1", *out])


def trials_of(methods: list[str], seeds: list[int]) -> list[tuple[str, int]]:
    """Trials in run order: every method's first seed before any second seed (so a partial sweep
    has a row per method); ``manual`` once, with seed 0."""
    order: list[tuple[str, int]] = []
    if "manual" in methods:
        order.append(("manual", 0))
    for s in seeds:
        order += [(m, s) for m in methods if m != "manual"]
    return order


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m vlpr_bridge.table1", description=__doc__.split("\n\n")[0])
    p.add_argument("--budget", type=int, default=100_000, help="env steps per training run")
    p.add_argument("--seeds", type=int, default=3, help="training seeds 1..K")
    p.add_argument("--out", type=Path, default=Path("docs/table1"))
    p.add_argument("--methods", default=",".join(PAPER_ROWS),
                   help="comma-separated method keys (default: the paper's rows; diagnostic rows such as sac_replay by name)")
    p.add_argument("--difficulty", choices=["easy", "hard"], default="hard")
    p.add_argument("--obs", choices=["local", "route"], default="local")
    p.add_argument("--trials", type=int, default=30, help="final held-out trials per anatomy and seed")
    p.add_argument("--eval-every", type=int, default=None, help="env steps between periodic evaluations (default budget/10)")
    p.add_argument("--eval-trials", type=int, default=20, help="held-out Mixed episodes per periodic evaluation")
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--learning-starts", type=int, default=5000)
    p.add_argument("--updates-per-step", type=float, default=0.5)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--buffer-size", type=int, default=1_000_000)
    p.add_argument("--max-concurrent", type=int, default=1, help="trials at a time (local Ray)")
    p.add_argument("--address", default=None, help="a Ray cluster address (default: a local Ray)")
    p.add_argument("--trial", default=None, help="METHOD:SEED: run one trial alone, without Ray, then aggregate")
    p.add_argument("--aggregate-only", action="store_true", help="only rebuild table1.* from the finished trials")
    p.add_argument("--smoke", action="store_true", help="tiny budgets (a test run)")
    p.add_argument("--tier", choices=list(TIERS), default="sim",
                   help="sim: train and evaluate on ground-truth state; deployed: evaluate the finished trials' policies "
                        "through the daemon and the twin (no training)")
    p.add_argument("--deploy-bin", type=Path, default=DEPLOY_BIN, help="the deploy example (cargo build --release --example deploy)")
    p.add_argument("--twin-config", type=Path, default=TWIN_CONFIG, help="the twin's TOML: reality gap, camera, robot")
    p.add_argument("--deploy-jobs", type=int, default=2, help="deployed episodes at a time")
    p.add_argument("--deploy-timeout-s", type=float, default=600.0)
    a = p.parse_args(argv)
    if a.smoke:
        a.budget, a.seeds, a.trials, a.eval_trials, a.eval_every = 64, min(a.seeds, 2), 1, 1, 32
        a.num_envs, a.learning_starts, a.batch_size, a.buffer_size = 4, 48, 16, 2000
    if a.eval_every is None:
        a.eval_every = a.budget // 10
    # Chunks end on whole vector-env steps, so that each evaluation point is the steps trained.
    a.eval_every = max(a.num_envs, -(-a.eval_every // a.num_envs) * a.num_envs)
    a.budget = -(-a.budget // a.num_envs) * a.num_envs
    bad = [m for m in a.methods.split(",") if m not in METHODS]
    if bad:
        p.error(f"unknown methods {bad} (expected {list(METHODS)})")
    return a


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    out = a.out.resolve()
    methods = a.methods.split(",")
    seeds = list(range(1, a.seeds + 1))
    base = {"out": str(out), "budget": a.budget, "difficulty": a.difficulty, "obs": a.obs, "trials": a.trials,
            "eval_every": a.eval_every, "eval_trials": a.eval_trials, "num_envs": a.num_envs, "learning_starts": a.learning_starts,
            "updates_per_step": a.updates_per_step, "batch_size": a.batch_size, "buffer_size": a.buffer_size}
    dep = {"deploy_bin": str(a.deploy_bin.resolve()), "twin_config": str(a.twin_config.resolve()), "deploy_jobs": a.deploy_jobs,
           "deploy_timeout_s": a.deploy_timeout_s}
    order = trials_of(methods, seeds)
    if a.trial is not None:
        m, _, s = a.trial.partition(":")
        if m not in METHODS or not s.isdigit():
            print(f"--trial wants METHOD:SEED, got {a.trial!r}", file=sys.stderr)
            return 2
        print(json.dumps(run_trial(base | {"method": m, "seed": int(s)})))
    elif a.tier == "deployed" and not a.aggregate_only:
        if not a.deploy_bin.is_file():
            print(f"--tier deployed needs {a.deploy_bin} (cargo build --release -p vlpr-robot --example deploy)", file=sys.stderr)
            return 2
        for m, s in order:
            p = out / "runs" / trial_name(m, s) / "result.json"
            if m == "manual" or not p.exists():
                continue
            r = json.loads(p.read_text())
            if "deployed_cells" not in r:
                r["deployed_cells"] = run_deployed(base | dep, r)
                _atomic_write(p, json.dumps(r, indent=1))
    elif not a.aggregate_only:
        import ray
        from ray import tune

        todo = [(m, s) for m, s in order if not (out / "runs" / trial_name(m, s) / "result.json").exists()]
        if todo:
            if a.address:
                ray.init(address=a.address)
            else:
                # address="local": always a new local instance, never another sweep's running one
                ray.init(address="local", num_cpus=a.max_concurrent, include_dashboard=False, log_to_driver=False,
                         configure_logging=False)
            trainable = tune.with_resources(lambda c: _tune_summary(run_trial(base | {"method": c["trial"][0], "seed": c["trial"][1]})),
                                            {"cpu": 1})
            tuner = tune.Tuner(
                trainable,
                param_space={"trial": tune.grid_search([list(t) for t in todo])},
                tune_config=tune.TuneConfig(max_concurrent_trials=a.max_concurrent),
                run_config=tune.RunConfig(name="table1", storage_path=str(out / "ray"), verbose=0),
            )
            grid = tuner.fit()
            errors = [str(r.error) for r in grid if r.error is not None]
            ray.shutdown()
            if errors:
                print(f"{len(errors)} trials failed: {errors}", file=sys.stderr)
    results = [json.loads(p.read_text()) for m, s in order if (p := out / "runs" / trial_name(m, s) / "result.json").exists()]
    missing = [trial_name(m, s) for m, s in order if not (out / "runs" / trial_name(m, s) / "result.json").exists()]
    settings = {k: v for k, v in base.items() if k != "out"} | {"seeds": seeds, "methods": methods, "missing": missing,
                                                                 "command": _sweep_command(argv or sys.argv[1:])}
    if "proposed" in methods:
        settings["classifier"] = classifier_provenance()
        # the classifier each finished `proposed` trial ran with (its result.json): a row trained before
        # the shipped classifier was retrained shows here as another SHA-256 than the default's
        settings["classifier_of_trials"] = {trial_name(r["method"], r["seed"]): (r.get("classifier") or {}).get("sha256")
                                            for r in results if r["method"] == "proposed"}
    t = aggregate(out, results, settings)
    _atomic_write(out / "table1.json", json.dumps(t, indent=1))
    _atomic_write(out / "table1.md", markdown(t))
    if results:
        figures(t, out)
    print(json.dumps({"out": str(out), "finished": len(results), "missing": missing}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
