"""Per-frame reading of `eval --verbose` logs (session 15, issue 12). For each log: the frames under
0.5 confidence grouped by (confidence, folded, right/wrong tip), and the frames the hole test lowered
(a hole of 4-286 px within 3 px of the tip) with a right or wrong tip. Right: within 2 mm.

    eval --anatomy A --episodes 4 --seed S --verbose > OUT.json 2> OUT.err
    python docs/session15/eval_frames.py OUT.err [...]     (OUT.json beside each, for mm_per_px)
"""
import collections
import json
import re
import sys

TIP = re.compile(r"tip (?:Some\(\[)?([\d.e-]+),\s*([\d.e-]+)\]?\)? gt ([\d.]+),([\d.]+)")
for f in sys.argv[1:]:
    js = json.load(open(f.rsplit(".", 1)[0] + ".json"))
    mpp = js["mm_per_px"]
    misses, fired = collections.Counter(), collections.Counter()
    for line in open(f):
        t = TIP.search(line)
        c = re.search(r"conf ([\d.]+)", line)
        if not t or not c:
            continue
        e = ((float(t[1]) - float(t[3])) ** 2 + (float(t[2]) - float(t[4])) ** 2) ** 0.5 * mpp
        ok = "right" if e <= 2 else "wrong"
        if line.startswith("MISS"):
            fold = re.search(r"folded (\w+)", line)
            misses[(round(float(c[1]), 2), fold[1] if fold else "?", ok)] += 1
        h = re.search(r"hole (\d+) near ([\d.inf]+)", line)
        if h and 4 <= int(h[1]) <= 286 and float(h[2]) <= 3.0:
            fired[ok] += 1
    print(json.dumps({"log": f, "frames": js["frames_tip_in_view"], "detection_rate": js["detection_rate"],
                      "misses": {str(k): v for k, v in misses.most_common()}, "hole_test_fired": dict(fired)}))
