import sys, json, numpy as np, torch
from vlpr_bridge import dataset
from vlpr_bridge.classifier import load_classifier
from vlpr_bridge.classifier.training import split_episodes
torch.set_num_threads(1)
clf = load_classifier("models/phase-compact")
ds = dataset.load("data/sim-v8").with_history(clf.history)
tr, va = split_episodes(ds, 0.1, 0)
lab = ds["oracle"].astype(np.int64)[va]
out=[]
for i in range(0, va.size, 1024):
    out.append(clf.logits(ds.inputs(va[i:i+1024])).double().numpy())
L = np.concatenate(out)
np.savez("/tmp/s8/val_logits.npz", logits=L, labels=lab, episode=ds["episode"][va], anatomy=ds["anatomy"][va] if "anatomy" in ds.arrays else np.zeros(len(va)))
print(L.shape)
