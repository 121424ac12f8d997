"""Figures: learning curves from a progress.csv and a trajectory overlay are written as PNG files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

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
