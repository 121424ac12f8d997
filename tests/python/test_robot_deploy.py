"""`deploy` end to end (twin and daemon processes over iceoryx2) and `plots run` on its MCAP log."""

from __future__ import annotations

import json
import subprocess

import pytest

from conftest import REPO, example_bin
from vlpr_bridge import plots

POLICY = REPO / "policies" / "sac-oracle-mixed" / "policy.safetensors"


@pytest.mark.slow
def test_deploy_prints_episodes_and_a_summary_and_plots_run_draws_the_log(tmp_path):
    cmd = [example_bin("deploy"),
           "--policy", str(POLICY), "--anatomy", "coronary", "--target", "LCx_distal", "--trials", "2",
           "--seed", "1", "--state", "ground-truth", "--rate-hz", "0", "--latency-ms", "0",
           "--mcap-dir", str(tmp_path), "--json"]
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600, check=True)
    lines = [json.loads(l) for l in res.stdout.splitlines() if l.startswith("{")]
    episodes, summary = lines[:-1], lines[-1]
    assert len(episodes) == 2 and all(e["end"] == "Success" for e in episodes)
    for k in ("anatomy", "trials", "successes", "steps_mean", "steps_std", "latency_ms_p50", "latency_ms_p99", "mcap"):
        assert k in summary
    assert summary["trials"] == 2 and summary["successes"] == 2
    assert len(summary["mcap"]) == 2
    info = plots.run(tmp_path / "coronary-ground-truth-s1-ep0001.mcap", tmp_path / "run.png")
    assert info["steps"] == episodes[0]["steps"]
    assert (tmp_path / "run.png").stat().st_size > 0
    with pytest.raises(ValueError):
        empty = tmp_path / "empty.mcap"
        empty.write_bytes(b"\x89MCAP0\r\n")
        plots.run(empty, tmp_path / "x.png")
