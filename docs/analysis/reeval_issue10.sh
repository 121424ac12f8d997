#!/usr/bin/env bash
# Issue 10, item 6: the shipped policies on held-out randomised anatomies and on the reference ones,
# 30 trials each (seed 5000). One JSON line per (policy, env, anatomies) into docs/runs/issue10-eval.jsonl.
# Usage (from the repository root, after the native module is built): bash docs/analysis/reeval_issue10.sh
set -euo pipefail
py=${PY:-.venv/bin/python}
out=docs/runs/issue10-eval.jsonl
: > "$out.tmp"
run() { # policy env anatomies
  nice -n 10 "$py" -m vlpr_bridge.evaluate --policy "$1" --env "$2" --anatomies "$3" --trials 30 --seed 5000 --json | tail -n 1 >> "$out.tmp"
}
for a in random reference; do
  for p in sac-oracle-coronary sac-static-coronary; do run policies/$p/policy.safetensors vlpr/Coronary-v0 $a; done
  for p in sac-oracle-mixed sac-static-mixed; do
    for e in Coronary Carotid Renal; do run policies/$p/policy.safetensors vlpr/$e-v0 $a; done
  done
  for e in Coronary Carotid Renal; do run expert vlpr/$e-v0 $a; done
done
mv "$out.tmp" "$out"
