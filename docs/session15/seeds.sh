#!/bin/bash
# Deployed success on perceived state against ground truth, shipped Mixed policy, default twin, new
# seeds (issue 13's >= 90% target). From the repository root, after the workspace build:
#   [ANATOMIES="coronary carotid renal"] bash docs/session15/seeds.sh SEED [SEED...]   (default carotid renal; one JSON line per anatomy, seed and state)
set -euo pipefail
d=$(mktemp -d /tmp/vlpr-seeds-XXXXXX)
trap 'rm -rf "$d"' EXIT
for s in "$@"; do
  for a in ${ANATOMIES:-carotid renal}; do
    for st in perception ground-truth; do
      (target/release/examples/deploy --policy policies/sac-oracle-mixed/policy.safetensors --anatomy $a --target all \
        --trials 3 --seed "$s" --state $st --mcap-dir "$d/$a-$s-$st" --log-frames-every 1000000 --json 2>/dev/null | tail -1 |
        python3 -c "
import json,sys; d=json.loads(sys.stdin.read())
print(json.dumps({'anatomy': '$a', 'seed': $s, **{k: d.get(k) for k in ('state','trials','successes','steps_mean','latency_ms_p50','latency_ms_p99')}}))") &
    done
  done
done
wait
