#!/bin/bash
# Session 9: the scripted expert on long realistic exports, graded rod (shipped default) against the
# uniform rod (graded_above_path_mm raised above every path), same trials and seeds.
# The exports: anatomy -- export carotid DIR --params P.toml --seed S (docs/session9/README.md).
set -e
sed 's/^graded_above_path_mm = 300.0.*/graded_above_path_mm = 100000.0/' crates/sim/sim.toml > /tmp/uniform-rod.toml
for a in "$@"; do
  for rod in graded uniform; do
    cfg=crates/sim/sim.toml; [ $rod = uniform ] && cfg=/tmp/uniform-rod.toml
    s=$(date +%s.%N)
    j=$(target/release/examples/expert --anatomy $a --target all --trials ${TRIALS:-6} --seed 500 --config $cfg 2>/dev/null | tail -1)
    echo "$a $rod $(python3 -c "import json,sys; d=json.loads(sys.argv[1]); print(d['successes'], '/', d['trials'], 'steps', round(d['steps_mean'] or 0,1), {k:v['successes'] for k,v in d['per_target'].items()})" "$j") wall $(python3 -c "import time; print(round(time.time()-$s,1))")s"
  done
done
