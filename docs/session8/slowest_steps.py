"""The slowest control steps of a deploy run, from its MCAP logs.

    python docs/session8/slowest_steps.py MCAP_DIR [N]

Prints, for the N (default 14) steps with the largest frame-to-command latency, the episode, the
step, the latency per stage (ms), whether the step held and why, and the perception confidence.
"""
import glob
import json
import sys

from mcap.reader import make_reader

rows = []
for f in sorted(glob.glob(sys.argv[1] + "/*.mcap")):
    with open(f, "rb") as fh:
        for _sch, _ch, msg in make_reader(fh).iter_messages(topics=["/control/step"]):
            d = json.loads(msg.data)
            if "latency_ms" in d:
                rows.append((f.rsplit("-", 1)[-1].removesuffix(".mcap"), d["step"], d["latency_ms"],
                             d.get("held"), d.get("hold_reason"), round(d.get("confidence", 0.0), 2)))
rows.sort(key=lambda r: -r[2].get("total", 0.0))
print(f"{len(rows)} steps")
for ep, step, lat, held, why, conf in rows[: int(sys.argv[2]) if len(sys.argv) > 2 else 14]:
    print(ep, step, {k: round(v, 2) for k, v in lat.items()}, "held" if held else "", why or "", conf)
