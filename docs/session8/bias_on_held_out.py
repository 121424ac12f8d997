import numpy as np, json
QUOTA=[300,170,130,100]
seeds=[1,3141,2718,1618,9091,4649,7727]
def evalb(b):
    res={}
    for s in seeds:
        d=np.load(f"/tmp/s8/held_{s}.npz"); L=d["logits"][d["sel"]]; y=d["labels"][d["sel"]]
        p=(L+b).argmax(1); res[s]=[int((p[y==g]==g).sum()) for g in range(4)]
    return res
for b2 in [0, 0.5, 1.0, 1.375]:
    r=evalb(np.array([0,0,b2,0]))
    miss=sum(1 for s in seeds for g in range(4) if r[s][g]/QUOTA[g] < 0.95)
    print(b2, miss, {s:[round(100*c/q,1) for c,q in zip(r[s],QUOTA)] for s in seeds})
