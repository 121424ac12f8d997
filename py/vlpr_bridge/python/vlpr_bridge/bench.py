"""``python -m vlpr_bridge.bench --envs 16 --steps 5000``: batch-env throughput.

``raw_env_steps_per_s``: ``vlpr_reward::ContextBatch`` (static context, same-step autoreset) stepped
in a Rust loop, no Python; ``vector_env_steps_per_s``: the Gymnasium
:class:`~vlpr_bridge.envs.VlprVectorEnv` (static context, random actions drawn in NumPy), which steps
the very same ``ContextBatch``: the difference is the Python side alone (argument conversion, the info
dict, NumPy). ``--obs`` (default ``route``) is the observation mode of both halves, so that the overhead
compares like with like; ``--obs local`` shows the local mode's cost. ``--steps`` counts batch steps
(each of ``--envs`` env steps).
The last line printed is the JSON object; ``bridge_overhead`` = 1 − vector/raw.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from vlpr_bridge import _native
from vlpr_bridge.envs import VlprVectorEnv


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m vlpr_bridge.bench")
    p.add_argument("--envs", type=int, default=16)
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--anatomy", default="coronary")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--obs", choices=["route", "local"], default="route", help="observation mode of both halves")
    p.add_argument("--rounds", type=int, default=10, help="alternate raw and vector in this many rounds")
    a = p.parse_args(argv)
    # The same actions and seeds: both halves run the same episodes through the same ContextBatch.
    # They alternate in --rounds rounds (each from a fresh reset), so that a load that changes while
    # the benchmark runs (a shared machine) weighs on both alike.
    actions = np.random.default_rng(a.seed).uniform(-1.0, 1.0, (a.steps, a.envs, 2))
    rounds = max(1, min(a.rounds, a.steps))
    bounds = np.linspace(0, a.steps, rounds + 1).astype(int)
    raw_s = vec_s = 0.0
    for k in range(rounds):
        acts = actions[bounds[k]:bounds[k + 1]]
        n = len(acts)
        if n == 0:
            continue
        rate = _native.bench_raw(a.envs, n, anatomy=a.anatomy, seed=a.seed + k, actions=acts, obs=a.obs)
        raw_s += n * a.envs / rate
        v = VlprVectorEnv(a.envs, a.anatomy, obs=a.obs, context="static")
        v.reset(seed=a.seed + k)
        t0 = time.perf_counter()
        for t in range(n):
            v.step(acts[t])
        vec_s += time.perf_counter() - t0
    raw = a.envs * a.steps / max(raw_s, 1e-9)
    vec = a.envs * a.steps / max(vec_s, 1e-9)
    print(json.dumps({"envs": a.envs, "steps": a.steps, "anatomy": a.anatomy, "obs": a.obs, "raw_env_steps_per_s": round(raw, 1),
                      "vector_env_steps_per_s": round(vec, 1), "bridge_overhead": round(1.0 - vec / raw, 4), "rounds": rounds}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
