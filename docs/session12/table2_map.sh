#!/bin/bash
# Session 12's Table II comparison (docs/RESULTS.md): a classifier on the ten held-out seeds of
# sessions 7-11 and three seeds new this session (5501, 7919, 104729, chosen before any model ran on
# them), simulator state; then perceived state on seeds 1, 2207, 8191.
# Usage: bash docs/session12/table2_map.sh MODEL OUTDIR [SEED...]
set -e
model=$1; out=$2; shift 2
seeds=${@:-1 3141 2718 1618 9091 4649 7727 2207 6173 8191 5501 7919 104729}
bash docs/session10/table2_seeds.sh "$model" "$out" $seeds
for s in 1 2207 8191; do
  PYTHONPATH=py/vlpr_bridge/python .venv/bin/python -m vlpr_bridge.classifier table2 --seed $s --model "$model" \
    --state perception --json 2>/dev/null | tail -1 > "$out/perception-$s.json"
done
