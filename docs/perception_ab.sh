#!/bin/bash
# Perception's eval with two binaries on the same episodes: BEFORE_DIR/eval (built at the commit
# before a change) against this tree's target/release/examples/eval. One JSON line per seed, anatomy
# and binary ("binary": "before" | "after") with the figures of issue 12. From the repository root:
#   bash docs/perception_ab.sh BEFORE_DIR [SEEDS...]        (default seeds 1 7)
# Extra eval arguments may be given in EVAL_ARGS (e.g. EVAL_ARGS="--look hard").
set -euo pipefail
before=$1; shift
seeds=${*:-1 7}
export RUST_BACKTRACE=0
for s in $seeds; do
  for a in coronary carotid renal; do
    for b in "$before/eval" target/release/examples/eval; do
      tag=$([ "$b" = target/release/examples/eval ] && echo after || echo before)
      # shellcheck disable=SC2086
      $b --anatomy $a --episodes 4 --seed "$s" ${EVAL_ARGS:-} --json 2>/dev/null | tail -1 | python3 -c "
import json,sys; d=json.loads(sys.stdin.read())
keys=('frames','detection_rate','confident_wrong_rate','tip_error_mm_median','tip_error_mm_p95','tip_error_3d_mm_median','tip_error_3d_depth_mm_median','tip_dir_error_deg_median','bend_dir_error_deg_median_all','wire_f1','system_detection_rate','system_confident_wrong_rate','full_frame_ms_median','tracked_ms_median')
print(json.dumps({'seed': $s, 'anatomy': '$a', 'binary': '$tag', **{k: round(d[k], 4) if isinstance(d[k], float) else d[k] for k in keys if k in d}}))"
    done
  done
done
