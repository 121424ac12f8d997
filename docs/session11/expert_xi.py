"""The risk indicator xi along the scripted expert's runs of the easy tier (docs/RESULTS.md, session 11):
median and 90th percentile of xi and of its exponent lambda_tau*tau + lambda_e*e + lambda_kappa*kappa^2
under a reward file's [risk] table, and each term's share of the exponent.
    PYTHONPATH=py/vlpr_bridge/python python docs/session11/expert_xi.py [REWARD_TOML] [--trials 10] [--seed 6200000]"""
import argparse, json, tomllib
import numpy as np
from vlpr_bridge import _native
from vlpr_bridge.envs import make_env

p = argparse.ArgumentParser()
p.add_argument("reward", nargs="?", default=None)
p.add_argument("--trials", type=int, default=10)
p.add_argument("--seed", type=int, default=6_200_000)
a = p.parse_args()
risk = tomllib.loads(open(a.reward).read() if a.reward else _native.DEFAULT_REWARD_TOML)["risk"]
for anatomy in ("coronary", "carotid", "renal"):
    env = make_env(f"vlpr/{anatomy.capitalize()}-easy-v0", obs="local", context="oracle")
    terms = []
    for k in range(a.trials):
        env.reset(seed=a.seed + k)
        while True:
            _, _, term, trunc, info = env.step(np.asarray(env.expert_action(), np.float32))
            terms.append((risk["lambda_tau"] * info["contact_steps"], risk["lambda_e"] * info["deviation_mm"],
                          risk["lambda_kappa"] * info["curvature_per_mm"] ** 2))
            if term or trunc:
                break
    t = np.array(terms)
    x = t.sum(1)
    xi = 1 - np.exp(-x)
    print(json.dumps({"anatomy": anatomy, "steps": len(x), "xi_median": round(float(np.median(xi)), 3),
                      "xi_p90": round(float(np.percentile(xi, 90)), 3), "exponent_median": round(float(np.median(x)), 3),
                      "share_tau_e_kappa": [round(float(s), 3) for s in t.sum(0) / t.sum()]}))
