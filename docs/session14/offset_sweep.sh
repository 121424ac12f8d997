#!/bin/bash
# The roll filter's offset spread against the shipped Mixed policy's success on perceived state
# (session 14; docs/session14/offset_sweep.txt). From the repository root:
#   bash docs/session14/offset_sweep.sh > offset_sweep.txt
set -euo pipefail
export PYTHONPATH=py/vlpr_bridge/python
P=policies/sac-oracle-mixed/policy.safetensors
t=$(mktemp -d)
run() { .venv/bin/python docs/session14/hybrid_obs.py --policy $P "$@" 2>&1 | grep summary; }
for v in 0.35 0.5 0.7 1.0 1.5 3.0; do printf "roll_offset_sigma = $v\n" > $t/$v.toml; done
for an in renal carotid coronary; do for v in 0.35 0.5 0.7 1.0 1.5 3.0; do
  echo "$an $v $(run --anatomy $an --seeds 101 102 103 104 105 106 --randomize --swap none --registration-toml $t/$v.toml)"
done; echo "$an random gt $(run --anatomy $an --seeds 101 102 103 104 105 106 --randomize --swap all)"; done
for an in renal carotid; do for v in 0.35 0.7 1.0 1.5; do
  echo "$an ref $v $(run --anatomy $an --seeds 7 8 9 10 11 12 --swap none --registration-toml $t/$v.toml)"
done; done
rm -rf $t
