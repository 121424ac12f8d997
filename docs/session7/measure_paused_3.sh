#!/bin/bash
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
out=${OUT:-$PWD/quiet3.out}
pids=$(pgrep -f "classifier train"; pgrep -f "ray::ImplicitFunc"; pgrep -f "vlpr_bridge.table1"; pgrep -f "raylet"; pgrep -f "gcs_server")
echo "pausing: $pids" > $out
cont() { for p in $pids; do kill -CONT $p 2>/dev/null; done; echo "resumed $(date +%T)" >> $out; }
trap cont EXIT
for p in $pids; do kill -STOP $p; done
sleep 5
echo "load $(cat /proc/loadavg) $(date +%T)" >> $out
cd "$ROOT"
for r in 1 2; do
 for b in runs bb; do
  for a in coronary renal; do
  echo "== eval $b $a" >> $out
  /tmp/bin/eval-$b --anatomy $a --episodes 2 --seed 11 --json 2>/dev/null | tail -1 | python3 -c "import json,sys; d=json.loads(sys.stdin.read()); print({k:d.get(k) for k in ['frames','full_frame_ms_median','tracked_ms_median','detection_rate','tip_error_mm_median','tip_error_3d_mm_median','confident_wrong_rate']})" >> $out
  done
 done
done
for r in 1 2; do
 for b in deploy-runs deploy-bb; do
  echo "== $b coronary perception" >> $out
  /tmp/bin/$b --policy policies/sac-oracle-mixed/policy.safetensors --anatomy coronary --target all --trials 2 --seed 1 --state perception --mcap-dir /tmp/q-mcap-$b --json 2>/dev/null | tail -1 | python3 -c "import json,sys; d=json.loads(sys.stdin.read()); print({k:d.get(k) for k in ['successes','trials','steps_mean','latency_ms_p50','latency_ms_p99','daemon_cpu_ms_per_step']}, 'perception', d['stages_ms']['perception'])" >> $out
 done
done
echo "load end $(cat /proc/loadavg) $(date +%T)" >> $out
