"""One held-out Table I episode through the deploy example (daemon + twin), for the renal ablation of
docs/RESULTS.md "Session 6". Run from the repository root:

    python docs/session6/deployed_episode.py SEED STATE TWIN_TOML [deploy args...]

SEED: an episode seed of vlpr/Renal-easy-v0 (7320000 + k); STATE: perception | ground-truth;
TWIN_TOML: the twin's config (/dev/null for no gap); e.g. `--rate-hz 0 --latency-ms 0` for a lockstep
camera. Prints the episode's JSON line (end, steps, contact_steps, holds, target_distance_mm)."""

import subprocess
import sys
import tempfile
from pathlib import Path

from vlpr_bridge.envs import make_env

POLICY = "docs/table1/policies/sac_standard-s1/policy.safetensors"
seed, state, twin = int(sys.argv[1]), sys.argv[2], sys.argv[3]
env = make_env("vlpr/Renal-easy-v0")
env.reset(seed=seed)
anatomy, target = env.unwrapped.native.anatomy, env.unwrapped.native.target
with tempfile.TemporaryDirectory() as d:
    f = Path(d) / "anatomy.json"
    f.write_text(anatomy.to_json())
    cmd = ["target/release/examples/deploy", "--policy", POLICY, "--anatomy", str(f), "--target", anatomy.target_names[target],
           "--trials", "1", "--seed", str(seed), "--state", state, "--twin-config", twin, "--mcap-dir", str(Path(d) / "mcap"),
           "--json", *sys.argv[4:]]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.splitlines()
    print(next(line for line in out if line.startswith("{")))
