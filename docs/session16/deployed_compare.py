"""Table I's deployed tier, the session-14 loop's cells (docs/table1/superseded/deployed-s14/) beside
the current ones (docs/table1/runs/*/result.json's deployed_cells) and the sim tier, per method:
successes pooled over the seeds per anatomy (coronary/carotid/renal) and the share of all trials.

    python docs/session16/deployed_compare.py [TABLE1_DIR]      (default docs/table1)
"""
import collections
import json
import pathlib
import sys

root = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "docs/table1")
ANAT = ("coronary", "carotid", "renal")


def pooled(cells_by_run):
    out = collections.defaultdict(lambda: {a: [0, 0] for a in ANAT})
    for run, cells in cells_by_run:
        m = run.rsplit("-s", 1)[0]
        for c in cells:
            out[m][c["anatomy"]][0] += c["successes"]
            out[m][c["anatomy"]][1] += c["trials"]
    return out


def fmt(p):
    k = sum(v[0] for v in p.values())
    n = sum(v[1] for v in p.values())
    return "/".join(str(p[a][0]) for a in ANAT) + f" ({100 * k / max(n, 1):.0f}%)", k / max(n, 1)


old = pooled((f.stem, json.loads(f.read_text())) for f in sorted((root / "superseded" / "deployed-s14").glob("*.json")))
runs = [(f.parent.name, json.loads(f.read_text())) for f in sorted((root / "runs").glob("*/result.json"))]
new = pooled((n, r["deployed_cells"]) for n, r in runs if "deployed_cells" in r)
sim = pooled((n, r["cells"]) for n, r in runs if "deployed_cells" in r)
print("| method | deployed, session-14 loop | deployed, this loop | sim | deployed / sim |")
print("|---|---|---|---|---|")
for m in sorted(new, key=lambda m: -fmt(new[m])[1]):
    o, n, s = fmt(old[m]) if m in old else ("–", 0), fmt(new[m]), fmt(sim[m])
    print(f"| {m} | {o[0]} | {n[0]} | {s[0]} | {100 * n[1] / s[1]:.0f}% |" if s[1] else f"| {m} | {o[0]} | {n[0]} | {s[0]} | – |")
