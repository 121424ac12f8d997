"""``python -m vlpr_bridge.bench --envs 16 --steps 5000``: batch-env throughput.

``raw_env_steps_per_s``: the Rust ``vlpr_sim::BatchEnv`` stepped in a Rust loop (no Python);
``vector_env_steps_per_s``: the Gymnasium :class:`~vlpr_bridge.envs.VlprVectorEnv` (static context,
random actions drawn in NumPy; ``--obs``, default ``route``, the observation the raw loop computes,
so that the overhead compares like with like; ``--obs local`` shows the local mode's cost).
``--steps`` counts batch steps (each of ``--envs`` env steps).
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
    p.add_argument("--obs", choices=["route", "local"], default="route", help="observation mode of the vector env")
    a = p.parse_args(argv)
    raw = _native.bench_raw(a.envs, a.steps, anatomy=a.anatomy, seed=a.seed)
    v = VlprVectorEnv(a.envs, a.anatomy, obs=a.obs, context="static")
    v.reset(seed=a.seed)
    rng = np.random.default_rng(a.seed)
    t0 = time.perf_counter()
    for _ in range(a.steps):
        v.step(rng.uniform(-1.0, 1.0, (a.envs, 2)))
    vec = a.envs * a.steps / (time.perf_counter() - t0)
    print(json.dumps({"envs": a.envs, "steps": a.steps, "anatomy": a.anatomy, "obs": a.obs, "raw_env_steps_per_s": round(raw, 1),
                      "vector_env_steps_per_s": round(vec, 1), "bridge_overhead": round(1.0 - vec / raw, 4)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
