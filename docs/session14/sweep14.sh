#!/bin/bash
# Session 14 Table I trials, in main, one at a time, resumable. Usage: sweep14.sh METHOD:SEED ...
cd /work/main
export PYTHONPATH=/work/main/py/vlpr_bridge/python RAYON_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
PY=/work/main/.venv/bin/python
for t in "$@"; do
  m=${t%:*}; s=${t#*:}
  [ -f docs/table1/runs/$m-s$s/result.json ] && continue
  echo "$(date +%T) start $t"
  nice -n 10 $PY -m vlpr_bridge.table1 --budget 100000 --seeds 3 --out docs/table1 --difficulty easy --obs local --trial $t > /work/logs/s14/sweep-$m-$s.log 2>&1
  echo "$(date +%T) end $t rc=$?"
done
