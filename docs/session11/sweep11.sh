#!/bin/bash
# Session 11's Table I trials, one at a time, resumable (docs/RESULTS.md, session 11). Run from the
# repository root: bash docs/session11/sweep11.sh METHOD:SEED ...  (e.g. proposed_w0_xi0:1)
export PYTHONPATH=$PWD/py/vlpr_bridge/python RAYON_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
PY=${PY:-.venv/bin/python}
for t in "$@"; do
  m=${t%:*}; s=${t#*:}
  [ -f docs/table1/runs/$m-s$s/result.json ] && continue
  echo "$(date +%T) start $t"
  nice -n 10 $PY -m vlpr_bridge.table1 --budget 100000 --seeds 3 --out docs/table1 --difficulty easy --obs local --trial $t
  echo "$(date +%T) end $t rc=$?"
done
