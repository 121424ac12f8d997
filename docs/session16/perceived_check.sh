#!/bin/bash
# The shipped Mixed policy on perceived state, default twin, one deploy at a time (so that it can
# run beside other jobs), after a perception change: one JSON line per anatomy and seed.
#   [DEPLOY_BIN=path/to/deploy] bash docs/session16/perceived_check.sh "renal:7 renal:31 carotid:7 coronary:43"
set -euo pipefail
d=$(mktemp -d /tmp/vlpr-perceived-XXXXXX)
trap 'rm -rf "$d"' EXIT
for as in $1; do
  a=${as%:*}; s=${as#*:}
  ${DEPLOY_BIN:-target/release/examples/deploy} --policy policies/sac-oracle-mixed/policy.safetensors --anatomy "$a" --target all \
    --trials 3 --seed "$s" --state perception --mcap-dir "$d/$a-$s" --log-frames-every 1000000 --json 2>/dev/null | tail -1 |
    python3 -c "
import json,sys; d=json.loads(sys.stdin.read())
print(json.dumps({'anatomy': '$a', 'seed': $s, **{k: d.get(k) for k in ('state','trials','successes','steps_mean','latency_ms_p50','latency_ms_p99')}}))"
done
