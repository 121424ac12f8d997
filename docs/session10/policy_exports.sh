#!/bin/bash
# A policy (or 'expert') on realistic Slicer exports of every generator kind, per target.
# Usage: bash docs/session10/policy_exports.sh POLICY TRIALS SEED EXPORT_DIR... ; one JSON line per
# (export, target) and a total. Exports come from
#   target/release/examples/anatomy export KIND OUT --seed 11               (the reference instance)
#   target/release/examples/anatomy export KIND OUT --instance N --seed 20+N (fresh instances)
set -e
pol=$1; trials=$2; seed=$3; shift 3
tot=0; ok=0
for d in "$@"; do
  for t in $(grep -A1 '^\[\[targets\]\]' "$d/anatomy.toml" | sed -n 's/^name = "\(.*\)"/\1/p'); do
    j=$(PYTHONPATH=py/vlpr_bridge/python .venv/bin/python -m vlpr_bridge.evaluate --policy "$pol" --anatomy "$d" --target "$t" \
        --trials "$trials" --seed "$seed" --json 2>/dev/null | tail -1)
    s=$(echo "$j" | python3 -c 'import json,sys; d=json.loads(sys.stdin.read()); print(d["successes"], d["trials"])')
    echo "{\"export\": \"$(basename $d)\", \"target\": \"$t\", \"successes\": ${s% *}, \"trials\": ${s#* }}"
    ok=$((ok + ${s% *})); tot=$((tot + ${s#* }))
  done
done
echo "{\"policy\": \"$pol\", \"successes\": $ok, \"trials\": $tot}"
