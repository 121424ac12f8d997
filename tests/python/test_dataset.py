"""Dataset recording: write → read round trip, format readable with NumPy alone, all fields sane."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import vlpr_bridge
from vlpr_bridge import dataset


def test_write_read_round_trip(tmp_path: Path) -> None:
    parts = list(dataset.record_episodes(range(4), seed=3, max_steps=25))
    out = dataset.write(tmp_path / "d", parts, command="test", shard_size=40)
    ds = dataset.load(out)
    ref = dataset.concat(parts)
    assert len(ds) == ref["oracle"].size > 0
    for k in dataset.FIELDS:
        np.testing.assert_array_equal(ds[k], ref[k])
        assert ds[k].dtype == np.dtype(dataset.FIELDS[k][0])
        assert ds[k].shape[1:] == dataset.FIELDS[k][1]
    index = json.loads((out / "index.json").read_text())
    assert len(index["shards"]) >= 2 and index["counts"]["samples"] == len(ds)
    assert index["phases"] == list(vlpr_bridge.PHASES)
    assert "test" in (out / "README.md").read_text()
    # readable without our code
    z = np.load(out / index["shards"][0]["file"])
    assert z["image"].dtype == np.uint8 and z["image"].shape[1:] == (64, 64)


def test_episodes_are_contiguous_and_deterministic() -> None:
    a = dataset.concat(list(dataset.record_episodes(range(3), seed=9, max_steps=15)))
    b = dataset.concat(list(dataset.record_episodes(range(3), seed=9, max_steps=15)))
    for k in dataset.FIELDS:
        np.testing.assert_array_equal(a[k], b[k])
    for e in np.unique(a["episode"]):
        st = a["step"][a["episode"] == e]
        np.testing.assert_array_equal(st, np.arange(st.size))
    assert set(np.unique(a["anatomy"])) <= {0, 1, 2}
    assert np.all((a["oracle"] >= 0) & (a["oracle"] < 4))
