"""``python -m vlpr_bridge.bench --envs 16 --steps 5000``: batch-env throughput.

``raw_env_steps_per_s``: ``vlpr_reward::ContextBatch`` (static context, same-step autoreset) stepped
in a Rust loop, no Python; ``vector_env_steps_per_s``: the Gymnasium
:class:`~vlpr_bridge.envs.VlprVectorEnv` (static context, random actions drawn in NumPy), which steps
the very same ``ContextBatch``: the difference is the Python side alone (argument conversion, the info
dict, NumPy). ``--steps`` counts batch steps (each of ``--envs`` env steps).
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
    a = p.parse_args(argv)
    raw = _native.bench_raw(a.envs, a.steps, anatomy=a.anatomy, seed=a.seed)
    v = VlprVectorEnv(a.envs, a.anatomy, context="static")
    v.reset(seed=a.seed)
    rng = np.random.default_rng(a.seed)
    t0 = time.perf_counter()
    for _ in range(a.steps):
        v.step(rng.uniform(-1.0, 1.0, (a.envs, 2)))
    vec = a.envs * a.steps / (time.perf_counter() - t0)
    print(json.dumps({"envs": a.envs, "steps": a.steps, "anatomy": a.anatomy, "raw_env_steps_per_s": round(raw, 1),
                      "vector_env_steps_per_s": round(vec, 1), "bridge_overhead": round(1.0 - vec / raw, 4)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
