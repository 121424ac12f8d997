import sys, numpy as np, torch
from vlpr_bridge.classifier import load_classifier, table2
from vlpr_bridge.classifier.training import predict
torch.set_num_threads(1)
clf = load_classifier("models/phase-compact")
seeds=[int(s) for s in sys.argv[1:]]
for seed in seeds:
    full, sel = table2.held_out_episodes(seed, exclude_seeds=table2.training_seeds("models/phase-compact"), history=clf.history)
    L=[]
    for i in range(0, len(full), 1024):
        L.append(clf.logits(full.inputs(np.arange(i, min(i+1024, len(full))))).double().numpy())
    L=np.concatenate(L)
    np.savez(f"/tmp/s8/held_{seed}.npz", logits=L, labels=full["oracle"].astype(np.int64), sel=sel)
    print(seed, len(full), flush=True)
