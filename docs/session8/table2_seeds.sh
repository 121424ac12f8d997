#!/bin/bash
# Table II (sim state) of model $1 on the seven held-out seeds, JSON lines to $2-S.json
cd "$(dirname "$0")/../.."
for s in 1 3141 2718 1618 9091 4649 7727; do
  .venv/bin/python -m vlpr_bridge.classifier table2 --seed $s --model $1 --json --no-progress 2>/dev/null | tail -1 > $2-$s.json
  python3 -c "
import json; d=json.load(open('$2-$s.json')); pc=d['per_class']
print($s, {k:round(100*v['model'],1) for k,v in pc.items()}, 'ece %.3f'%d['ece'])"
done
