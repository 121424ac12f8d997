"""One deterministic rollout of a policy with the shipped classifier in the loop (docs/RESULTS.md, session 11):
every tenth step's action, reward, progress, insertion, contact, the oracle's phase and the classifier's
probabilities. PYTHONPATH=py/vlpr_bridge/python python docs/session11/rollout.py POLICY ENV_ID [SEED]"""
import sys
import numpy as np
from vlpr_bridge.classifier import default_classifier
from vlpr_bridge.envs import make_env
from vlpr_bridge.policy_io import load_policy
from vlpr_bridge import _native

pol, meta = load_policy(sys.argv[1])
env = make_env(sys.argv[2], obs=meta["obs_mode"], context="model", classifier=default_classifier())
obs, _ = env.reset(seed=int(sys.argv[3]) if len(sys.argv) > 3 else 7_320_000)
phases = list(_native.PHASES)
retr = []
for t in range(400):
    a = pol.act(obs)
    obs, r, term, trunc, info = env.step(a)
    retr.append(float(info["probs"][2]))
    if t % 10 == 0 or term or trunc:
        print(t, np.round(a, 2), round(float(r), 2), f"progress {info['progress_mm']:.1f} inserted {info['inserted_mm']:.1f}",
              f"contact {info['contact']} oracle {phases[int(info['oracle'])]} p {np.round(info['probs'], 2)}")
    if term or trunc:
        break
print(f"end {info['end']} after {t + 1} steps; classifier p(retraction) mean {np.mean(retr):.2f}")
