#!/bin/bash
# check-contracts robot's deploy command (coronary, perception state), binaries before and after
# (BIN/deploy-base, BIN/deploy-new), alternating, three times; then carotid and renal once each.
BIN=${BIN:-/tmp/bin}
cd "$(dirname "$0")/../.."
run() {  # binary anatomy trials
  $BIN/deploy-$1 --policy policies/sac-oracle-mixed/policy.safetensors --anatomy $2 --target all --trials $3 --seed 1 --state perception --mcap-dir /tmp/s8mcap-$1-$2 --json 2>/dev/null | tail -1 | python3 -c "import json,sys; d=json.loads(sys.stdin.read()); print('$2 $1', {k:d.get(k) for k in ['successes','trials','steps_mean','latency_ms_p50','latency_ms_p99']}, 'perception', d['stages_ms']['perception'])"
}
for r in 1 2 3; do for b in base new; do run $b coronary 2; done; done
for a in carotid renal; do for b in base new; do run $b $a 1; done; done
