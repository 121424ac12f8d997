#!/bin/bash
# The deployed loop before and after the roll filter's offset spread changed (session 14).
# BEFORE_DIR holds deploy, vlpr-daemon and vlpr-twin built with roll_offset_sigma 0.35.
#   bash docs/session14/deploy_roll.sh BEFORE_DIR OUT_DIR [SEED]   (default seed 7)
set -euo pipefail
before=$1; out=$2; seed=${3:-7}
mkdir -p "$out"
P=policies/sac-oracle-mixed/policy.safetensors
for a in renal carotid coronary; do
  for b in after before; do
    bin=$([ $b = after ] && echo target/release/examples/deploy || echo "$before/deploy")
    $bin --policy $P --anatomy $a --target all --trials 3 --seed $seed --state perception --json --mcap-dir "$out/mcap" > "$out/$a-perception-$b.jsonl"
  done
  target/release/examples/deploy --policy $P --anatomy $a --target all --trials 3 --seed $seed --state ground-truth --json --mcap-dir "$out/mcap" > "$out/$a-ground-truth.jsonl"
done
