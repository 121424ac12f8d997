"""Which behaviour each reward prefers, without training (docs/RESULTS.md, session 11).

For the easy tier's coronary, carotid and renal envs, runs four fixed behaviours: the scripted expert,
push straight (full advance, no rotation), stand still (zero action) and dither (alternate full advance
and full withdrawal), on the same held-out episode seeds, and prints each one's mean return under the
static reward and under the oracle's context with the shipped phase tables, the shared base weights
(crates/reward/reward-shared-w0.toml) and the shared base weights without xi (reward-shared-w0-xi0.toml).
A reward under which standing still or dithering returns more than the expert's successful runs leads
SAC to the behaviour seen in the Table I context rows.

    PYTHONPATH=py/vlpr_bridge/python python docs/session11/reward_alignment.py [--trials 10] [--seed 6200000]
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from vlpr_bridge import _native
from vlpr_bridge.envs import make_env

CONFIGS = [("static", None), ("oracle", None), ("oracle", "crates/reward/reward-shared-w0.toml"),
           ("oracle", "crates/reward/reward-shared-w0-xi0.toml")]


def behaviour(name: str, env, t: int) -> np.ndarray:
    if name == "expert":
        return np.asarray(env.expert_action(), np.float32)
    if name == "push":
        return np.array([1.0, 0.0], np.float32)
    if name == "still":
        return np.array([0.0, 0.0], np.float32)
    return np.array([1.0 if t % 2 == 0 else -1.0, 0.0], np.float32)  # dither


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--seed", type=int, default=6_200_000)
    a = p.parse_args()
    rows = []
    for anatomy in ("coronary", "carotid", "renal"):
        env_id = f"vlpr/{anatomy.capitalize()}-easy-v0"
        for context, reward in CONFIGS:
            kw = {"reward_config": _native.RewardConfig.from_file(reward)} if reward else {}
            env = make_env(env_id, obs="local", context=context, **kw)
            for name in ("expert", "push", "still", "dither"):
                rets, succ, steps = [], 0, []
                for k in range(a.trials):
                    env.reset(seed=a.seed + k)
                    ret, t = 0.0, 0
                    while True:
                        _, r, term, trunc, info = env.step(behaviour(name, env, t))
                        ret += float(r)
                        t += 1
                        if term or trunc:
                            break
                    rets.append(ret)
                    succ += int(info["success"])
                    steps.append(t)
                row = {"anatomy": anatomy, "context": context, "reward": reward or "shipped", "behaviour": name,
                       "return_mean": round(float(np.mean(rets)), 2), "successes": succ, "trials": a.trials,
                       "steps_mean": round(float(np.mean(steps)), 1)}
                rows.append(row)
                print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
