#!/bin/bash
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
# Pipelining check: old binary (a7e83ca, /tmp/bin/deploy) vs new (1307a54), 15 and 30 fps, 40 ms latency
cd "$ROOT"
for bin in /tmp/bin/deploy /tmp/bin/deploy-new; do
 for tc in crates/robot/twin-gap.toml /tmp/tw30.toml; do
  for st in ground-truth perception; do
   echo "== $bin $tc $st"
   timeout 900 nice -n 3 $bin --policy docs/table1/policies/sac_standard-s1/policy.safetensors --anatomy renal --target all --trials 2 --seed 7300021 --state $st --twin-config $tc --mcap-dir /tmp/pipe-mcap --json 2>&1 | tail -1 | python3 -c "import json,sys; d=json.loads(sys.stdin.read()); print(json.dumps({k:d.get(k) for k in ['camera_rate_hz','successes','trials','steps_mean','frames_skipped','holds','control_rate_hz','latency_ms_p50','latency_ms_p99']}))"
  done
 done
done
