#!/bin/bash
# Perception on frames rendered with the wire's passes added (session 13) against the previous
# renderer: BEFORE_DIR holds `eval` built at the commit before the change. From the repository root:
#   bash docs/session13/render_passes.sh BEFORE_DIR [SEEDS...]   (default seeds 1 7)
set -euo pipefail
before=$1; shift
seeds=${*:-1 7}
export RUST_BACKTRACE=0
for s in $seeds; do
  for a in coronary carotid renal; do
    for b in "$before/eval" target/release/examples/eval; do
      tag=$([ "$b" = target/release/examples/eval ] && echo after || echo before)
      $b --anatomy $a --episodes 4 --seed $s --json 2>/dev/null | tail -1 | python3 -c "
import json,sys; d=json.loads(sys.stdin.read())
keys=('frames','detection_rate','confident_wrong_rate','tip_error_mm_median','tip_error_mm_p95','tip_error_3d_mm_median','wire_f1','system_detection_rate','system_confident_wrong_rate')
print(json.dumps({'seed': $s, 'anatomy': '$a', 'renderer': '$tag', **{k: round(d[k], 4) if isinstance(d[k], float) else d[k] for k in keys}}))"
    done
  done
done
