"""Vector-only probe (docs/RESULTS.md session 11): an MLP on the compact model's history features (no image),
trained on data/sim-v8, with and without per-step kinematic cues (progress, insertion, wall gap, and the
buckling and stalled-contact margins of the oracle's rules, all from the classifier's own inputs); scored
per class on every sample of held-out seeds, retraction broken down by the oracle's reason.
PYTHONPATH=py/vlpr_bridge/python python docs/session11/probe_kin.py SEED..."""
import sys, time, numpy as np, torch
sys.path.insert(0, "docs/analysis")
from vlpr_bridge import dataset
from vlpr_bridge.classifier import compact
from classifier_errors import retraction_reasons
torch.set_num_threads(1)
K = 3
L = compact._layout
RM = L.indices(L.CLASSIFIER, ["geo_remaining"])[0]
INS = L.indices(L.CLASSIFIER, ["inserted"])[0] if "inserted" in L.names(L.CLASSIFIER) else None

def kin(h):
    rem = L.raw(L.CLASSIFIER, "geo_remaining", h[:, :, RM])
    ins = L.raw(L.CLASSIFIER, L.names(L.CLASSIFIER)[INS], h[:, :, INS])
    prog = rem[:, 1:] - rem[:, :-1]           # progress of each of the k steps, mm
    dins = ins[:, :-1] - ins[:, 1:]           # insertion of each step, mm
    gap = compact.wall_gap_mm(h)               # k+1
    buck = np.minimum(dins - 0.5, 0.25 * dins - prog)   # > 0: the buckling rule holds
    stall = np.minimum(0.6 - gap[:, :-1], 0.2 - prog)     # > 0: contact with stalled progress (gap proxy)
    run = np.cumprod(stall > 0, axis=1).sum(1, keepdims=True)  # consecutive stalled-contact steps, newest first
    return np.concatenate([np.clip(prog, -5, 5), np.clip(dins, -5, 5), gap, np.clip(buck, -3, 3), np.clip(stall, -3, 3), run], 1)

def feats(episode, step, arrays, use_kin):
    h = compact.dataset_history(episode, step, compact.vec_of(arrays), K)
    x = compact.history_features(h, K, 25.0, True)
    if use_kin:
        x = np.concatenate([x, kin(h)], 1)
    return x.astype(np.float32)

def held_out(seed):
    infos = []
    from vlpr_bridge.classifier.table2 import held_out_episodes
    f, _ = held_out_episodes(seed, exclude_seeds=set(), history=0, on_step=lambda _e, i: infos.append(i))
    assert len(infos) == f["oracle"].size
    return f, infos

def main() -> None:
    ds = dataset.load("data/sim-v8")
    evals = [(s,) + held_out(s) for s in map(int, sys.argv[1:])]
    for use_kin in (False, True):
        torch.manual_seed(0); rng = np.random.default_rng(0)
        X = torch.as_tensor(feats(ds["episode"], ds["step"], ds.arrays, use_kin)); y = torch.as_tensor(ds["oracle"].astype(np.int64))
        mu, sd = X.mean(0), X.std(0) + 1e-6
        net = torch.nn.Sequential(torch.nn.Linear(X.shape[1], 128), torch.nn.ReLU(), torch.nn.Linear(128, 128), torch.nn.ReLU(), torch.nn.Linear(128, 4))
        cnt = np.bincount(y.numpy(), minlength=4); w = (1.0 / cnt * np.array([1, 1, 2, 1]))[y.numpy()]; w /= w.sum()
        steps = 6000
        opt = torch.optim.AdamW(net.parameters(), lr=2e-3, weight_decay=1e-4)
        sch = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=2e-3, total_steps=steps)
        t0 = time.time()
        for it in range(steps):
            i = torch.as_tensor(rng.choice(len(y), 1024, p=w))
            loss = torch.nn.functional.cross_entropy(net((X[i] - mu) / sd), y[i]); opt.zero_grad(); loss.backward(); opt.step(); sch.step()
        for s, f, infos in evals:
            Xe = torch.as_tensor(feats(f["episode"], f["step"], f.arrays, use_kin)); ye = f["oracle"].astype(int)
            with torch.no_grad(): p = net((Xe - mu) / sd).argmax(1).numpy()
            print(f"kin={use_kin} seed={s}", " ".join(f"{c}:{(p[ye==c]==c).mean():.4f}" for c in range(4)), f"{time.time()-t0:.0f}s", flush=True)
            print("   ", {k: v for k, v in sorted(retraction_reasons(infos, ye, p).items())}, flush=True)


if __name__ == "__main__":
    main()
