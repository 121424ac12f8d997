"""Training of the compact backend on a recorded dataset."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from vlpr_bridge.classifier import compact
from vlpr_bridge.classifier.loss import LossWeights
from vlpr_bridge.classifier.training import TrainConfig, train_loop
from vlpr_bridge.dataset import Dataset


def train_compact(ds: Dataset, out: str | Path, cfg: TrainConfig, weights: LossWeights, *, data_path: str | Path | None = None,
                  arch: compact.CompactConfig | None = None, progress: bool = True) -> dict[str, Any]:
    out = Path(out)
    torch.manual_seed(cfg.seed)
    net = compact.CompactNet(arch)
    img = torch.as_tensor(ds["image"])
    k = net.cfg.history
    hist = compact.dataset_history(ds["episode"], ds["step"], compact.vec_of(ds.arrays), k)
    vec = torch.as_tensor(compact.history_features(hist, k, net.cfg.diff_scale, net.cfg.edges, net.cfg.gap))
    ds.arrays["history"] = hist
    if net.cfg.standardize:
        net.set_standardization(vec)
    clf = compact.CompactClassifier(net)

    def forward(idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        ti = torch.as_tensor(idx)
        return net(img[ti], vec[ti])

    summary = train_loop(net, forward, clf, ds, out, cfg, weights, progress=progress)
    seeds = ds["episode_seed"].astype(np.int64)
    compact.save(net, out, training={
        "data": str(data_path) if data_path is not None else None,
        "data_command": ds.meta.get("command"), "counts": ds.counts(),
        "episode_seed_min": int(seeds.min()), "episode_seed_max": int(seeds.max()),
        "episode_seeds": sorted(int(s) for s in np.unique(seeds)),
        **{k: summary[k] for k in ("train_config", "loss_weights", "train_samples", "val_samples", "wall_s")},
    }, validation=summary["val"])
    return summary
