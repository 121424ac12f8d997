"""The risk indicator xi along the scripted expert's runs of the easy tier (docs/RESULTS.md, session 11):
median and 90th percentile of the env's xi (info["xi"], from the previous step's Phi) and of its exponent
lambda_tau*tau + lambda_e*e + lambda_kappa*kappa^2 under a reward file's [risk] table, and each term's share
of the exponent.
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
cfg = {"reward_config": _native.RewardConfig.from_file(a.reward)} if a.reward else {}
for anatomy in ("coronary", "carotid", "renal"):
    env = make_env(f"vlpr/{anatomy.capitalize()}-easy-v0", obs="local", context="oracle", **cfg)
    terms, xis = [], []
    for k in range(a.trials):
        env.reset(seed=a.seed + k)
        prev = None
        while True:
            _, _, term, trunc, info = env.step(np.asarray(env.expert_action(), np.float32))
            if prev is not None:  # xi_t is the risk of the state before step t: Phi's tau, e, kappa^2 of step t-1
                terms.append((risk["lambda_tau"] * -prev[0][1], risk["lambda_e"] * -prev[1][0], risk["lambda_kappa"] * -prev[1][1]))
                xis.append(float(info["xi"]))
            prev = np.asarray(info["phi"])
            if term or trunc:
                break
    t = np.array(terms)
    xi = np.array(xis)
    assert np.allclose(xi, 1 - np.exp(-t.sum(1)), atol=1e-9), "xi does not follow from the previous step's Phi"
    print(json.dumps({"anatomy": anatomy, "steps": len(xi), "xi_median": round(float(np.median(xi)), 3),
                      "xi_p90": round(float(np.percentile(xi, 90)), 3), "exponent_median": round(float(np.median(t.sum(1))), 3),
                      "share_tau_e_kappa": [round(float(s), 3) for s in t.sum(0) / t.sum()]}))
