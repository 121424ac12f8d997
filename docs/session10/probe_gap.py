"""Vector-only probe behind docs/RESULTS.md session 10 ("a wall-gap input"): an MLP on the compact model's
history features (no image), trained on data/sim-v8 without and with the wall gap, scored per class on every
sample of held-out seeds 1, 1618 and 7727.  PYTHONPATH=py/vlpr_bridge/python python docs/session10/probe_gap.py"""
import sys, time, numpy as np, torch
from vlpr_bridge import dataset
from vlpr_bridge.classifier import compact
from vlpr_bridge.classifier.table2 import held_out_episodes
torch.set_num_threads(1)
K=3
ds=dataset.load('data/sim-v8')
def feats(episode, step, arrays, gap):
    h=compact.dataset_history(episode, step, compact.vec_of(arrays), K)
    x=compact.history_features(h,K,25.0,True)
    if gap:
        g=compact.wall_gap_mm(h)
        x=np.concatenate([x,g],1)
    return x.astype(np.float32)
full,_=held_out_episodes(1, exclude_seeds=set(), history=0)
seeds=[]
for s in (1,1618,7727):
    f,_=held_out_episodes(s, exclude_seeds=set(), history=0); seeds.append((s,f))
for gap in (False, True):
    torch.manual_seed(0); rng=np.random.default_rng(0)
    X=torch.as_tensor(feats(ds["episode"],ds["step"],ds.arrays,gap)); y=torch.as_tensor(ds["oracle"].astype(np.int64))
    mu,sd=X.mean(0),X.std(0)+1e-6
    net=torch.nn.Sequential(torch.nn.Linear(X.shape[1],128),torch.nn.ReLU(),torch.nn.Linear(128,128),torch.nn.ReLU(),torch.nn.Linear(128,4))
    cnt=np.bincount(y.numpy(),minlength=4); w=(1.0/cnt*np.array([1,1,2,1]))[y.numpy()]; w/=w.sum()
    opt=torch.optim.AdamW(net.parameters(),lr=2e-3,weight_decay=1e-4); steps=6000
    sch=torch.optim.lr_scheduler.OneCycleLR(opt,max_lr=2e-3,total_steps=steps)
    t0=time.time()
    for it in range(steps):
        i=torch.as_tensor(rng.choice(len(y),1024,p=w))
        loss=torch.nn.functional.cross_entropy(net((X[i]-mu)/sd),y[i]); opt.zero_grad(); loss.backward(); opt.step(); sch.step()
    for s,f in seeds:
        Xe=torch.as_tensor(feats(f["episode"],f["step"],f.arrays,gap)); ye=f["oracle"].astype(int)
        with torch.no_grad(): p=net((Xe-mu)/sd).argmax(1).numpy()
        print(f"gap={gap} seed={s}", " ".join(f"{c}:{(p[ye==c]==c).mean():.4f}" for c in range(4)), f"{time.time()-t0:.0f}s", flush=True)
