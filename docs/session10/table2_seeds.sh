#!/bin/bash
# Table II of a classifier on held-out seeds, simulator state: one JSON line per seed in OUTDIR/sim-SEED.json,
# then a per-class summary. Usage: bash docs/session10/table2_seeds.sh MODEL OUTDIR SEED...
set -e
model=$1; out=$2; shift 2
mkdir -p "$out"
for s in "$@"; do
  PYTHONPATH=py/vlpr_bridge/python .venv/bin/python -m vlpr_bridge.classifier table2 --seed "$s" --model "$model" --json \
    2>/dev/null | tail -1 > "$out/sim-$s.json"
done
.venv/bin/python - "$out" "$@" <<'PY'
import json, sys
out, seeds = sys.argv[1], sys.argv[2:]
print("seed  " + "  ".join(f"{p:>12s}" for p in ("cruise", "bifurcation", "retraction", "final_align")) + "  ECE    all-sample retraction")
for s in seeds:
    r = json.loads(open(f"{out}/sim-{s}.json").read())
    pc = r["per_class"]
    print(f"{s:5s} " + "  ".join(f"{100 * pc[p]['model']:11.1f}%" for p in ("cruise", "bifurcation", "retraction", "final_align"))
          + f"  {r['ece']:.3f}  {100 * r['all_samples']['retraction']['model']:.1f}%")
PY
