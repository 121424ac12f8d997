#!/bin/bash
# Perception's eval on inputs not used while choosing session 16's changes: two realistic Slicer
# exports (generator instances never exported before) and the harder look. BEFORE_DIR/eval against
# this tree's target/release/examples/eval; one line per input and binary. From the repository root:
#   bash docs/session16/unseen.sh BEFORE_DIR
set -euo pipefail
before=$1
w=$(mktemp -d /tmp/vlpr-unseen-XXXXXX)
trap 'rm -rf "$w"' EXIT
target/release/examples/anatomy export carotid "$w/carotid-12" --instance 12 --seed 32 > /dev/null
target/release/examples/anatomy export renal "$w/renal-13" --instance 13 --seed 33 > /dev/null
for b in "$before/eval" target/release/examples/eval; do
  tag=$([ "$b" = target/release/examples/eval ] && echo after || echo before)
  for a in "$w/carotid-12" "$w/renal-13"; do
    $b --anatomy "$a" --episodes 4 --seed 21 --json 2>/dev/null | tail -1 | python3 -c "
import json,sys; d=json.load(sys.stdin)
print(json.dumps({'input': 'export $(basename "$a")', 'binary': '$tag', **{k: round(d[k], 4) for k in ('detection_rate','confident_wrong_rate','tip_error_mm_median','tip_error_mm_p95')}, 'frames': d['frames']}))"
  done
  for a in carotid renal; do
    $b --anatomy $a --episodes 2 --seed 21 --look hard --json 2>/dev/null | tail -1 | python3 -c "
import json,sys; d=json.load(sys.stdin)
print(json.dumps({'input': 'hard $a', 'binary': '$tag', **{k: round(d[k], 4) for k in ('detection_rate','confident_wrong_rate')}, 'frames': d['frames']}))"
  done
done
