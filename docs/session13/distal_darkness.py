"""The distal-darkness probe of session 13 (docs/RESULTS.md; tried, not kept). Apply
docs/session13/distal_darkness.patch (a `Detection.distal_darkness` field and a `dark` column in
`eval --frames-csv`), build, run
    for s in 1 7; do for a in coronary carotid renal; do
      target/release/examples/eval --anatomy $a --episodes 4 --seed $s --json --frames-csv /tmp/dk_${a}_$s.csv
    done; done
then `python docs/session13/distal_darkness.py /tmp/dk_*.csv`."""
import sys

import numpy as np
import pandas as pd

d = pd.concat([pd.read_csv(f) for f in sys.argv[1:]])
d["det"] = d.conf >= 0.5
d["cw"] = d.det & (d.err2 > 2)
ok, cw = d[d.det & ~d.cw], d[d.cw]
print("detected frames", int(d.det.sum()), "confident-wrong", len(cw))
print("correct frames, quantiles 0.5/0.9/0.99/0.999:", [round(ok.dark.quantile(q), 3) for q in (0.5, 0.9, 0.99, 0.999)])
print("confident-wrong frames:", np.round(np.sort(cw.dark.values), 2).tolist())
for t in (1.3, 1.4, 1.5, 1.6):
    print(f"threshold {t}: correct flagged {(ok.dark > t).sum()}, confident-wrong flagged {(cw.dark > t).sum()}")
