"""Vector-only probe (docs/RESULTS.md, session 12): session 11's probe (`docs/session11/probe_kin.py`, an MLP
on the compact model's history features with the kinematic cues) against the same with a wall clearance
from the vessel map: the least clearance of the tip and two points straight behind it (one and two distal
segments along the tip direction) in the union of the anatomy's tubes, less the wire's radius, in mm; and
the stalled-contact margin and run recomputed with it. Everything it reads (tip position and direction in
s_pose, the anatomy) a deployed loop has. Scored per class on every sample of held-out seeds.
    PYTHONPATH=py/vlpr_bridge/python python docs/session12/probe_clear.py SEED... [--variants kin,kin+clearance,kin+cues]
kin+cues adds vessel_cues.py's off_path (history) and overshoot too."""
import json
import sys
import time

import numpy as np
import torch

sys.path.insert(0, "docs/session11")
sys.path.insert(0, "docs/session12")
sys.path.insert(0, "docs/analysis")
from vessel_cues import cues_of  # noqa: E402
from classifier_errors import retraction_reasons  # noqa: E402
from probe_kin import K, feats, held_out  # noqa: E402
from vlpr_bridge import _native, dataset  # noqa: E402
from vlpr_bridge.classifier import compact  # noqa: E402

torch.set_num_threads(1)
SEG = {"0.014": 2.0, "0.035": 3.0}  # sim.toml's distal segment_mm of each wire
CONTACT_MM = 0.05  # clearance under which a point counts as touching (contact_bound.py: best agreement)


def cached_cues(path, episode_seed, s_pose):
    import os
    if os.path.exists(path):
        return np.load(path)
    c = cues_of(episode_seed, s_pose)
    np.save(path, c)
    return c


def clear_feats(episode, step, arrays, cues, path_cues=False):
    c = cues[:, 0]
    x = feats(episode, step, arrays, True)
    h = compact.dataset_history(episode, step, compact.vec_of(arrays), K)
    ch = compact.dataset_history(episode, step, c[:, None], K)[:, :, 0]
    from probe_kin import L, RM
    rem = L.raw(L.CLASSIFIER, "geo_remaining", h[:, :, RM])
    prog = rem[:, 1:] - rem[:, :-1]
    stall = np.minimum(CONTACT_MM - ch[:, :-1], 0.2 - prog)
    run = np.cumprod(stall > 0, axis=1).sum(1, keepdims=True)
    parts = [x, np.clip(ch, -3, 3), np.clip(stall, -3, 3), run]
    if path_cues:
        oh = compact.dataset_history(episode, step, cues[:, 1:2], K)[:, :, 0]
        parts += [np.clip(oh, 0, 5), cues[:, 2:3] / 10.0]
    return np.concatenate(parts, 1).astype(np.float32)


def main() -> None:
    t0 = time.time()
    ds = dataset.load("data/sim-v8")
    c_tr = cached_cues("/tmp/vessel_cues_sim-v8.npy", ds["episode_seed"], ds["s_pose"])
    print(f"train clearance {time.time() - t0:.0f}s", flush=True)
    evals = []
    seeds = [int(x) for x in sys.argv[1:sys.argv.index("--variants")]] if "--variants" in sys.argv else [int(x) for x in sys.argv[1:]]
    for s in seeds:
        f, infos = held_out(s)
        C = np.array([bool(i["tip_contact"]) for i in infos])
        c = cues_of(f["episode_seed"], f["s_pose"])
        W = np.array([bool(i["wrong_branch"]) for i in infos])
        print(json.dumps({"seed": s, "contact_agreement": round(float(((c[:, 0] < CONTACT_MM) == C).mean()), 4),
                          "wrong_branch_agreement": round(float((((c[:, 1] > 0.5) | (c[:, 2] > 4.0)) == W).mean()), 4)}), flush=True)
        evals.append((s, f, infos, c))
    variants = sys.argv[sys.argv.index("--variants") + 1].split(",") if "--variants" in sys.argv else ["kin", "kin+clearance", "kin+cues"]
    for variant in variants:
        torch.manual_seed(0)
        rng = np.random.default_rng(0)
        use_c, pc = variant != "kin", variant == "kin+cues"
        X = torch.as_tensor(clear_feats(ds["episode"], ds["step"], ds.arrays, c_tr, pc) if use_c else feats(ds["episode"], ds["step"], ds.arrays, True))
        y = torch.as_tensor(ds["oracle"].astype(np.int64))
        mu, sd = X.mean(0), X.std(0) + 1e-6
        net = torch.nn.Sequential(torch.nn.Linear(X.shape[1], 128), torch.nn.ReLU(), torch.nn.Linear(128, 128), torch.nn.ReLU(), torch.nn.Linear(128, 4))
        cnt = np.bincount(y.numpy(), minlength=4)
        w = (1.0 / cnt * np.array([1, 1, 2, 1]))[y.numpy()]
        w /= w.sum()
        steps = 6000
        opt = torch.optim.AdamW(net.parameters(), lr=2e-3, weight_decay=1e-4)
        sch = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=2e-3, total_steps=steps)
        for it in range(steps):
            i = torch.as_tensor(rng.choice(len(y), 1024, p=w))
            loss = torch.nn.functional.cross_entropy(net((X[i] - mu) / sd), y[i])
            opt.zero_grad()
            loss.backward()
            opt.step()
            sch.step()
        for s, f, infos, c in evals:
            Xe = torch.as_tensor(clear_feats(f["episode"], f["step"], f.arrays, c, pc) if use_c else feats(f["episode"], f["step"], f.arrays, True))
            ye = f["oracle"].astype(int)
            with torch.no_grad():
                p = net((Xe - mu) / sd).argmax(1).numpy()
            print(json.dumps({"variant": variant, "seed": s, "per_class_all_samples": {c_: round(float((p[ye == c_] == c_).mean()), 4) for c_ in range(4)},
                              "retraction_by_reason": {k: v for k, v in sorted(retraction_reasons(infos, ye, p).items())}}), flush=True)


if __name__ == "__main__":
    main()
