"""Figures: learning curves from a progress.csv and a trajectory overlay are written as PNG files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vlpr_bridge import plots


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_curves_from_progress_csv(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    rows = ["env_steps,episodes,return_mean,success_rate,length_mean,wall_s"]
    for k in range(1, 6):
        rows.append(f"{k * 1000},{k * 10},{-100 + 30 * k},{min(1.0, 0.2 * k)},{50 - k},{k}")
    (run / "progress.csv").write_text("\n".join(rows) + "\n")
    out = tmp_path / "fig" / "curves.png"
    plots.curves([run], out)
    w, h = _png_size(out)
    assert w > 200 and h > 100
    p = plots.read_progress(run)
    np.testing.assert_allclose(p["success_rate"], [0.2, 0.4, 0.6, 0.8, 1.0])


def test_trajectory_overlay_of_the_expert(tmp_path: Path) -> None:
    out = tmp_path / "traj.png"
    r = plots.trajectory("expert", "vlpr/Coronary-v0", 5000, out)
    assert r["steps"] > 0
    w, h = _png_size(out)
    assert w > 200 and h > 200
    assert not list(tmp_path.glob("*.tmp*"))


def _write_steps_mcap(path: Path, steps: list[dict]) -> None:
    import json

    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema(name="", encoding="", data=b"")
        ch = w.register_channel(topic="/control/step", message_encoding="json", schema_id=sid)
        for i, s in enumerate(steps):
            w.add_message(channel_id=ch, log_time=i, publish_time=i, data=json.dumps(s).encode())
        w.finish()


def test_run_plot_draws_an_episode_with_steps_held_before_an_estimate(tmp_path: Path) -> None:
    """The daemon logs a step it held for want of an estimate (no frame yet, grip slip) without the
    estimate's and the policy's fields; `plots run` draws the rest with a gap there."""
    full = {"held": False, "tip_mm": [0.0, 0.0, 0.0], "xi": 0.1, "confidence": 0.9, "action": [0.5, 0.0],
            "executed_action": [0.5, 0.0], "latency_ms": {"total": 0.4}}
    steps = [dict(full, step=1, tip_mm=[0.0, 0.0, 1.0]), {"step": 2, "held": True, "hold_reason": "grip_slip"},
             dict(full, step=3, tip_mm=[0.0, 1.0, 2.0])]
    log = tmp_path / "ep.mcap"
    _write_steps_mcap(log, steps)
    r = plots.run(log, tmp_path / "run.png")
    assert r["steps"] == 3 and r["held_without_estimate"] == 1 and r["latency_ms_p50"] == 0.4
    assert _png_size(tmp_path / "run.png")[0] > 200
    only_held = tmp_path / "held.mcap"
    _write_steps_mcap(only_held, steps[1:2])
    with pytest.raises(ValueError, match="tip estimate"):
        plots.run(only_held, tmp_path / "x.png")
