"""Training options of the compact backend: the per-class sampling boost."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vlpr_bridge import dataset
from vlpr_bridge.classifier.__main__ import main
from vlpr_bridge.classifier.compact import CompactConfig
from vlpr_bridge.classifier.compact_train import train_compact
from vlpr_bridge.classifier.loss import LossWeights
from vlpr_bridge.classifier.training import TrainConfig


def test_class_boost_is_recorded_and_validated(tmp_path: Path) -> None:
    parts = list(dataset.record_episodes(range(6), seed=4, max_steps=20))
    ds = dataset.load(dataset.write(tmp_path / "d", parts, command="test"))
    cfg = TrainConfig(steps=3, batch_pairs=8, class_boost=(1.0, 1.0, 3.0, 1.0))
    summary = train_compact(ds, tmp_path / "m", cfg, LossWeights(), arch=CompactConfig(history=1, diff_scale=25.0), progress=False)
    assert summary["train_config"]["class_boost"] == (1.0, 1.0, 3.0, 1.0)
    arch = json.loads((tmp_path / "m" / "config.json").read_text())["architecture"]
    assert arch["diff_scale"] == 25.0 and arch["history"] == 1
    with pytest.raises(SystemExit, match="4 positive numbers"):
        main(["train", "--data", str(tmp_path / "d"), "--out", str(tmp_path / "m2"), "--class-boost", "1,1"])
