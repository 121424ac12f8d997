#!/bin/bash
# Which part of the reality-gap twin (crates/robot/twin-gap.toml) costs the shipped Mixed policy its
# renal successes on perceived state (session 15, issue 13). Each variant removes or keeps one part
# of the gap; `reg08` keeps the whole gap and gives the lift a tip-shape prior 20% straighter, as the
# gap's tip is. From the repository root, after `cargo build --workspace --release --all-targets`:
#   bash docs/session15/gap_tip.sh [SEED]        (default 7; one JSON line per variant)
set -euo pipefail
seed=${1:-7}
gap=crates/robot/twin-gap.toml
d=$(mktemp -d /tmp/vlpr-gap-tip-XXXXXX)
trap 'rm -rf "$d"' EXIT
cp $gap "$d/full.toml"
grep -v '^vessel_contrast\|^distractor_count' $gap > "$d/nolook.toml"                  # the mechanical gap, the default look
sed 's/^tip_angle_scale = 0.8/tip_angle_scale = 1.0/' $gap > "$d/tip1.toml"          # all but the straighter tip
grep -v '^wire_stiffness\|^friction\|^tip_angle\|^vessel_radius' $gap > "$d/lookonly.toml"  # the look and camera only
grep -v '^wire_stiffness\|^friction\|^vessel_radius\|^vessel_contrast\|^distractor_count' $gap > "$d/tiponly.toml"  # the straighter tip only
printf 'tip_angle_deg = 44.0\ntip_angle_narrow_deg = 21.6\n' > "$d/reg08.toml"
run() {  # NAME TWIN STATE [deploy args]
  local name=$1 twin=$2 state=$3; shift 3
  target/release/examples/deploy --policy policies/sac-oracle-mixed/policy.safetensors --anatomy renal --target all \
    --trials 3 --seed "$seed" --state "$state" --twin-config "$d/$twin.toml" --mcap-dir "$d/mcap-$name" \
    --log-frames-every 1000000 "$@" --json 2>/dev/null | tail -1 | python3 -c "
import json,sys; d=json.loads(sys.stdin.read())
print(json.dumps({'variant': '$name', 'seed': $seed, **{k: d.get(k) for k in ('state','trials','successes','steps_mean','holds','latency_ms_p99')}}))"
}
run full full perception & run full_truth full ground-truth & run nolook nolook perception &
run tip1 tip1 perception & wait
run lookonly lookonly perception & run tiponly tiponly perception & run tiponly_truth tiponly ground-truth &
run reg08 full perception --registration "$d/reg08.toml" & wait
