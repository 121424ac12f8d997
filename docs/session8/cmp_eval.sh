#!/bin/bash
# Perception eval, binary before (BIN/eval-base) and after (BIN/eval-new) on the three reference
# anatomies: every output key but the timings must be equal; prints the timings.
BIN=${BIN:-/tmp/bin}
for a in coronary carotid renal; do
 for b in base new; do
  $BIN/eval-$b --anatomy $a --episodes 2 --seed 11 --json 2>/dev/null | tail -1 > /tmp/s8-eval-$b-$a.json
 done
 python3 - $a <<'PY'
import json,sys
a=sys.argv[1]
b=json.load(open(f"/tmp/s8-eval-base-{a}.json")); n=json.load(open(f"/tmp/s8-eval-new-{a}.json"))
diff=[k for k in b if "ms" not in k and b[k]!=n.get(k)]
print(a, "frames", b["frames"], "differ:", diff, "full ms", b["full_frame_ms_median"], "->", n["full_frame_ms_median"], "p95", b.get("full_frame_ms_p95"), "->", n.get("full_frame_ms_p95"), "tracked", b["tracked_ms_median"], "->", n["tracked_ms_median"])
PY
done
