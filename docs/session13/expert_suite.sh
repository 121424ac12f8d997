#!/bin/bash
# The scripted expert on realistic exports, fresh randomised episodes and Table I's tier seeds
# (docs/RESULTS.md, session 13). Usage, from the repository root after
# `cargo build --release --workspace --examples`:
#   bash docs/session13/expert_suite.sh [EXPERT_BIN] [WORKDIR]  > LINES.txt
# EXPERT_BIN defaults to target/release/examples/expert (build another commit's for a before/after).
# One line per cell: NAME successes trials {target: (successes, trials) where below all} steps_mean
set -euo pipefail
bin=${1:-target/release/examples/expert}
work=${2:-$(mktemp -d)}
anatomy=target/release/examples/anatomy
py=${PYTHON:-.venv/bin/python}
export RUST_BACKTRACE=0
summ() { "$py" -c "import json,sys; d=json.loads(sys.stdin.read().strip().splitlines()[-1]); print(d['successes'], d['trials'], {k:(v['successes'],v['trials']) for k,v in d['per_target'].items() if v['successes']<v['trials']}, round(d['steps_mean'],1))"; }
# Realistic Slicer exports: each kind's reference instance (--seed 11) and fresh instances 11-14.
for k in coronary carotid renal; do
  $anatomy export $k "$work/$k-ref" --seed 11 > /dev/null
  for n in 11 12 13 14; do $anatomy export $k "$work/$k-$n" --instance $n --seed $((20 + n)) > /dev/null; done
done
for k in coronary carotid renal; do
  for e in ref 11 12 13 14; do
    echo "export $k-$e $($bin --anatomy "$work/$k-$e" --target all --trials 10 --seed 1000 2>/dev/null | summ)"
  done
done
# Fresh randomised easy episodes (two seed ranges) and Table I's tier seeds (easy and hard).
for k in coronary carotid renal; do
  for s in 9400000 9600000; do echo "random-easy $k seed $s $($bin --random $k --difficulty easy --trials 60 --seed $s 2>/dev/null | summ)"; done
done
i=0
for k in coronary carotid renal; do
  for t in easy hard; do echo "tier $k-$t $($bin --random $k --difficulty $t --trials 30 --seed $((7300000 + 10000 * i)) 2>/dev/null | summ)"; done
  i=$((i + 1))
done
# D1 of the left coronary trees among instances 1-20 (instances without a D1 target are skipped).
for n in $(seq 1 20); do
  $anatomy json coronary "$work/cor$n.json" --instance $n > /dev/null
  grep -q '"D1"' "$work/cor$n.json" || continue
  r=$($bin --anatomy "$work/cor$n.json" --target D1 --trials 5 --seed 1000 2>/dev/null | summ) || r="no D1 target"
  echo "coronary-instance $n D1 $r"
done
