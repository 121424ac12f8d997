"""The push/pull limit cycle of a Table I policy and the oracle-context reward of each half
(docs/RESULTS.md "Session 6"). Run from the repository root:

    python docs/session6/limit_cycle.py docs/table1/policies/oracle-s1/policy.safetensors Renal 7320000
"""

import sys

import numpy as np

from vlpr_bridge.envs import make_env
from vlpr_bridge.policy_io import load_policy

policy, _ = load_policy(sys.argv[1])
env = make_env(f"vlpr/{sys.argv[2]}-easy-v0", context="oracle")
obs, info = env.reset(seed=int(sys.argv[3]))
for t in range(60):
    obs, r, term, trunc, info = env.step(policy.act(obs[None])[0])
    if t >= 54:
        print(t, f"inserted {info['inserted_delta_mm']:+.2f} mm", f"progress {info['progress_delta_mm']:+.2f} mm",
              f"oracle phase {info['oracle']}", f"reward {r:+.3f}")
