"""The learned tip check's trainer: its data format, its rates, and an export the Rust loader checks."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from vlpr_bridge import tip_verifier as tv


def _records(n: int, seed: int) -> np.ndarray:
    """Crops of a dark line ending at the tip column; 'wrong' ones carry a second strand beside it."""
    rng = np.random.default_rng(seed)
    rec = np.zeros((n, tv.REC), dtype="<f4")
    tip_col = tv.CROP - 8
    for i in range(n):
        img = rng.normal(0.0, 0.2, (tv.CROP, tv.CROP))
        img[15:17, :tip_col] -= 2.0
        wrong = i % 4 == 0
        if wrong:
            img[20:22, :tip_col] -= 2.0
        rec[i, 0] = 3.0 if wrong else 0.3
        rec[i, 1] = 0.9
        rec[i, 4:] = img.ravel()
    return rec


def test_read_crops_refuses_partial_and_non_finite_records(tmp_path: Path) -> None:
    good = _records(3, 0)
    p = tmp_path / "c.bin"
    good.tofile(p)
    x, head = tv.read_crops(p)
    assert x.shape == (3, 1, tv.CROP, tv.CROP) and head.shape == (3, 4)
    good.ravel()[:-1].tofile(p)
    with pytest.raises(ValueError, match="whole number"):
        tv.read_crops(p)
    bad = good.copy()
    bad[1, 10] = np.nan
    bad.tofile(p)
    with pytest.raises(ValueError, match="non-finite"):
        tv.read_crops(p)


def test_rates_count_what_the_check_keeps() -> None:
    head = np.array([[0.1, 0.9, 0, 0], [3.0, 0.9, 0, 0], [3.0, 0.2, 0, 0], [0.2, 0.8, 0, 0]], dtype=np.float32)
    r = tv.rates(np.array([0.1, 0.9, 0.9, 0.7]), head, 0.5)
    assert r["detection_before"] == 0.75 and r["confident_wrong_before"] == 0.25
    assert r["detection_after"] == 0.25 and r["confident_wrong_after"] == 0.0
    assert r["right_rejected"] == 0.25


def test_a_trained_check_separates_and_its_export_carries_the_check_vector(tmp_path: Path) -> None:
    torch.set_num_threads(1)
    rec = _records(1500, 1)
    x, head = rec[:, 4:].reshape(-1, 1, tv.CROP, tv.CROP), rec[:, :4]
    net = tv.train(x, head, epochs=20, seed=0, progress=False)
    val = _records(200, 2)
    xv, hv = val[:, 4:].reshape(-1, 1, tv.CROP, tv.CROP), val[:, :4]
    r = tv.rates(tv.score(net, xv), hv, 0.5)
    assert r["confident_wrong_after"] < 0.25 * r["confident_wrong_before"], r
    assert r["right_rejected"] < 0.05, r
    out = tmp_path / "v.safetensors"
    tv.export(net, out, {"threshold": "0.5", "report": json.dumps(r)}, xv[0, 0])
    from safetensors.torch import load_file, safe_open

    t = load_file(out)
    assert t["f.0.weight"].shape == (4, 1, 3, 3) and t["h.3.weight"].shape == (1, 16)
    with torch.no_grad():
        want = torch.sigmoid(net(t["check.input"].reshape(1, 1, tv.CROP, tv.CROP)))
    assert torch.allclose(t["check.p_wrong"], want.reshape(1))
    with safe_open(out, "pt") as f:
        assert f.metadata()["format"] == tv.FORMAT


def test_the_shipped_weights_and_their_report_are_committed() -> None:
    root = Path(__file__).resolve().parents[2]
    w = root / "crates/perception/models/tip_verifier.safetensors"
    report = json.loads(w.with_suffix(".json").read_text())
    assert report["validation"]["confident_wrong_after"] < report["validation"]["confident_wrong_before"]
    assert not set(report["train_seeds"]) & set(report["val_seeds"])
    from safetensors.torch import load_file

    t = load_file(w)
    net = tv.Verifier()
    net.load_state_dict({k: v for k, v in t.items() if not k.startswith("check.")})
    with torch.no_grad():
        got = torch.sigmoid(net.eval()(t["check.input"].reshape(1, 1, tv.CROP, tv.CROP)))
    assert torch.allclose(got.reshape(1), t["check.p_wrong"], atol=1e-6)
