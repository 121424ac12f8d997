"""3D tip error of perception along held-out renal episodes (docs/RESULTS.md "Session 6"): the
sac_standard-s1 policy acting on perceived state (`state="perception"`), the error between the
perceived and the simulator's tip at every step. Run from the repository root:

    python docs/session6/perception_error.py 7320000 7320001 ...
"""

import sys

import numpy as np

from vlpr_bridge.envs import make_env
from vlpr_bridge.policy_io import load_policy

policy, _ = load_policy("docs/table1/policies/sac_standard-s1/policy.safetensors")
for seed in map(int, sys.argv[1:]):
    env = make_env("vlpr/Renal-easy-v0", state="perception")
    obs, info = env.reset(seed=seed)
    errs = []
    for _ in range(300):
        obs, _, term, trunc, info = env.step(policy.act(obs[None])[0])
        errs.append(float(np.linalg.norm(np.array(info["perception"]["tip_mm"]) - np.array(info["tip_mm"]))))
        if term or trunc:
            break
    print(seed, info["end"], f"median {np.median(errs):.2f} mm", f"p90 {np.percentile(errs, 90):.2f} mm")
