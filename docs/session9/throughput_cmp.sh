#!/bin/bash
# Session 9: env steps/s of one env, before (BEFORE, a throughput binary built at 53c3ca6) and after
# (AFTER, this commit's), best of 3 alternating runs of 1,000 random-action steps per anatomy.
# Run paused: docs/session8/paused.sh bash docs/session9/throughput_cmp.sh ANATOMY...
# The femoral export: anatomy -- export carotid /tmp/a11r/femoral-export --params
# anatomies/femoral-arch/params.toml --seed 5
BEFORE=${BEFORE:-/tmp/bin/throughput.orig}
AFTER=${AFTER:-target/release/examples/throughput}
for a in "$@"; do for r in 1 2 3; do for b in $BEFORE $AFTER; do
  tag=after; [ $b = $BEFORE ] && tag=before
  echo "$tag $a $($b --anatomy $a --envs 1 --steps 1000 2>&1 | tail -1 | python3 -c "import json,sys; d=json.load(sys.stdin); print(round(d['env_steps_per_s']), d['newton_iterations_per_env_step'], round(d['segments'],2))")"
done; done; done | awk '{k=$2" "$1; if(!(k in best)||$3>best[k]){best[k]=$3; rest[k]=$4" "$5}} END{for(k in best) print k, best[k], rest[k]}' | sort
