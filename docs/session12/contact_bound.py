"""How well the vessel map alone tells the oracle's tip contact (docs/RESULTS.md, session 12): on every
step of a seed's held-out Table II episodes, the clearance of the wire's first three nodes in the union of
the anatomy's tubes (the largest r(s) - |x - c(s)| over every centreline segment, less the wire's radius)
against the simulator's tip_contact; with the simulator's nodes, and with nodes 2-3 placed straight behind
the tip along its direction (what a deployed loop could know: the tip and its direction).
    PYTHONPATH=py/vlpr_bridge/python python docs/session12/contact_bound.py SEED [SEED...]"""
import json
import sys

import numpy as np


WIRE_R = {"0.014": 0.1778, "0.035": 0.4445}


def tubes(anatomy):
    d = json.loads(anatomy.to_json())
    a, b, ra, rb = [], [], [], []
    for br in d["branches"]:
        p = np.asarray(br["points_mm"], float)
        r = np.asarray(br["radii_mm"], float)
        a.append(p[:-1]); b.append(p[1:]); ra.append(r[:-1]); rb.append(r[1:])
    return np.concatenate(a), np.concatenate(b), np.concatenate(ra), np.concatenate(rb)


def clearance(t, x):
    a, b, ra, rb = t
    ab = b - a
    L2 = np.maximum((ab * ab).sum(1), 1e-12)
    s = np.clip(((x[None, :] - a) * ab).sum(1) / L2, 0, 1)
    c = a + s[:, None] * ab
    return float(np.max(ra + s * (rb - ra) - np.linalg.norm(x[None, :] - c, axis=1)))


def main() -> None:
    for seed in map(int, sys.argv[1:]):
        rows = []

        def log(env, info):
            n = np.asarray(env.wire_nodes_mm())
            rows.append((tubes(env.anatomy), n[:3].copy(), info, WIRE_R[env.anatomy.wire]))

        from vlpr_bridge.classifier.table2 import held_out_episodes
        held_out_episodes(seed, exclude_seeds=set(), history=0, on_step=log)
        C = np.array([bool(i["tip_contact"]) for _, _, i, _ in rows])
        sim, straight = [], []
        for t, n, i, w in rows:
            sim.append(min(clearance(t, n[k]) for k in range(len(n))) - w)
            d = n[0] - n[1]
            seg = np.linalg.norm(d)
            u = d / max(seg, 1e-9)
            straight.append(min(clearance(t, n[0] - k * seg * u) for k in range(3)) - w)
        out = {"seed": seed, "steps": int(C.size), "contact_steps": int(C.sum())}
        for name, g in (("sim_nodes", np.array(sim)), ("tip_and_direction", np.array(straight))):
            out[name] = {str(m): round(float(((g < m) == C).mean()), 4) for m in (-0.05, 0.0, 0.05, 0.1, 0.15, 0.2, 0.3)}
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
