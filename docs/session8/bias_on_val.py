import numpy as np, itertools
d=np.load("/tmp/s8/val_logits.npz"); L=d["logits"]; y=d["labels"]
def rec(b):
    p=(L+b).argmax(1); return np.array([(p[y==g]==g).mean() for g in range(4)])
print("base", rec(np.zeros(4)).round(4))
best=None
for b1 in np.arange(-1,1.01,0.25):
  for b2 in np.arange(-0.5,2.01,0.125):
    b=np.array([0,b1,b2,0.0]); r=rec(b)
    if best is None or r.min()>best[0]: best=(r.min(),b,r)
print(best)
for b2 in np.arange(0,2.01,0.25):
    print(b2, rec(np.array([0,0,b2,0])).round(4))
