"""Per-episode hold reasons and perceived progress of deploy MCAP logs (session 15, issue 13).

    python docs/session15/mcap_holds.py DIR     # DIR: a deploy --mcap-dir
"""
import collections
import glob
import json
import sys

from mcap.reader import make_reader

for f in sorted(glob.glob(f"{sys.argv[1]}/*.mcap")):
    with open(f, "rb") as fh:
        rows = [json.loads(m.data) for _s, _c, m in make_reader(fh).iter_messages(topics=["/control/step"])]
    holds = collections.Counter(r.get("hold_reason") for r in rows if r.get("held"))
    prog = [r["progress_mm"] for r in rows if isinstance(r.get("progress_mm"), (int, float))]
    print(json.dumps({"mcap": f.rsplit("/", 1)[-1], "steps": len(rows), "holds": dict(holds),
                      "progress_mm_max": max(prog) if prog else None, "progress_mm_last": prog[-1] if prog else None}))
