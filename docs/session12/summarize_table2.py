"""Prints Table II JSON lines (`classifier table2 --json`) of a folder as one row per seed: per-class
accuracy on the paper's N, ECE, and retraction over every sample of the episodes.
    python docs/session12/summarize_table2.py DIR [DIR...]"""
import glob
import json
import sys

for d in sys.argv[1:]:
    for f in sorted(glob.glob(f"{d}/*.json"), key=lambda x: (x.split("/")[-1].split("-")[0], int(x.rsplit("-", 1)[1][:-5]))):
        t = open(f).read().strip()
        if not t:
            print(f"{f}: empty")
            continue
        r = json.loads(t)
        pc = r["per_class"]
        print(f"{d.split('/')[-1]:8s} {r.get('state', 'sim'):10s} {r['seed']:>6} " + " ".join(f"{p[:5]}:{100 * pc[p]['model']:5.1f}" for p in pc)
              + f"  ece {r['ece']:.3f}  retraction, all samples {100 * r['all_samples']['retraction']['model']:.1f}")
