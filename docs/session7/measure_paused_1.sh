#!/bin/bash
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
# Pause the background jobs (classifier training, Table I trial), measure, resume.
out=${OUT:-$PWD/quiet1.out}
pids=$(pgrep -f "classifier train"; pgrep -f "ray::ImplicitFunc"; pgrep -f "vlpr_bridge.table1"; pgrep -f "raylet"; pgrep -f "gcs_server")
echo "pausing: $pids" > $out
cont() { for p in $pids; do kill -CONT $p 2>/dev/null; done; echo "resumed $(date +%T)" >> $out; }
trap cont EXIT
for p in $pids; do kill -STOP $p; done
sleep 5
echo "load $(cat /proc/loadavg) $(date +%T)" >> $out
cd /tmp
echo "== bench" >> $out
PYTHONPATH=/tmp/pyq /work/main/.venv/bin/python -m vlpr_bridge.bench --envs 16 --steps 5000 2>/dev/null | tail -1 >> $out
cd "$ROOT"
for r in 1 2; do
 for b in cu4 cu1; do
  echo "== eval $b coronary" >> $out
  /tmp/bin/eval-$b --anatomy coronary --episodes 2 --seed 11 --json 2>/dev/null | tail -1 | python3 -c "import json,sys; d=json.loads(sys.stdin.read()); print({k:d.get(k) for k in ['frames','full_frame_ms_median','tracked_ms_median','detection_rate']})" >> $out
 done
done
for r in 1 2; do
 for b in deploy-new deploy-cu1; do
  echo "== $b coronary perception" >> $out
  /tmp/bin/$b --policy policies/sac-oracle-mixed/policy.safetensors --anatomy coronary --target all --trials 2 --seed 1 --state perception --mcap-dir /tmp/q-mcap --json 2>/dev/null | tail -1 | python3 -c "import json,sys; d=json.loads(sys.stdin.read()); print({k:d.get(k) for k in ['successes','trials','latency_ms_p50','latency_ms_p99','stages_ms','daemon_cpu_ms_per_step']})" >> $out
 done
done
echo "load end $(cat /proc/loadavg) $(date +%T)" >> $out
