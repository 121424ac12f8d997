#!/bin/bash
# Perception's eval before and after the roll filter's offset spread changed (session 14):
# BEFORE_DIR holds `eval` built with roll_offset_sigma 0.35. From the repository root:
#   bash docs/session14/roll_offset.sh BEFORE_DIR [SEEDS...]   (default seeds 1 7)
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
keys=('frames','detection_rate','confident_wrong_rate','tip_error_mm_median','tip_error_mm_p95','tip_error_3d_mm_median','tip_error_3d_depth_mm_median','tip_dir_error_deg_median','bend_dir_error_deg_median_all','wire_f1')
print(json.dumps({'seed': $s, 'anatomy': '$a', 'roll_offset_sigma': 0.35 if '$tag' == 'before' else 0.7, **{k: round(d[k], 4) if isinstance(d[k], float) else d[k] for k in keys}}))"
    done
  done
done
