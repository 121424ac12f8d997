"""Training of the compact backend on a recorded dataset."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from vlpr_bridge import _native
from vlpr_bridge.classifier import compact
from vlpr_bridge.classifier.loss import LossWeights
from vlpr_bridge.classifier.training import TrainConfig, train_loop
from vlpr_bridge.dataset import Dataset


def frozen_cnn_of(net: compact.CompactNet, donor: str | Path) -> None:
    """Copies the image branch of the compact model in folder ``donor`` into ``net`` and freezes it (the
    same crop size and channels are required; a mismatch is a typed error naming both)."""
    if not (Path(donor) / "config.json").is_file():
        raise _native.InvalidConfig(f"--init-cnn {donor}: not a compact model folder (no config.json there)")
    src = compact.load(donor).net
    if (src.cfg.crop_px, src.cfg.channels) != (net.cfg.crop_px, net.cfg.channels):
        raise _native.InvalidConfig(f"{donor}: its image branch ({src.cfg.crop_px} px, channels {src.cfg.channels}) does not fit "
                                    f"this model's ({net.cfg.crop_px} px, channels {net.cfg.channels})")
    net.cnn.load_state_dict(src.cnn.state_dict())
    for p in net.cnn.parameters():
        p.requires_grad_(False)


def train_compact(ds: Dataset, out: str | Path, cfg: TrainConfig, weights: LossWeights, *, data_path: str | Path | None = None,
                  arch: compact.CompactConfig | None = None, progress: bool = True,
                  init_cnn: str | Path | None = None) -> dict[str, Any]:
    """Trains a compact model on ``ds``. With ``init_cnn`` (a compact model's folder) the image branch is
    that model's, frozen, and run once over the dataset: only the vector branch, the fusion and the head
    train (minutes instead of an hour on one core)."""
    out = Path(out)
    torch.manual_seed(cfg.seed)
    net = compact.CompactNet(arch)
    img = torch.as_tensor(ds["image"])
    k = net.cfg.history
    hist = compact.dataset_history(ds["episode"], ds["step"], compact.vec_of(ds.arrays), k)
    maps = None
    if net.cfg.map_cues is not None:
        if "s_map" not in ds.arrays:
            raise _native.InvalidInput(f"{data_path or 'the dataset'} has no s_map (recorded before the vessel-map cues existed): "
                                       "record it again to train with --map-cues")
        maps = compact.dataset_history(ds["episode"], ds["step"], np.asarray(ds["s_map"], np.float32), k)
        ds.arrays["map_history"] = maps
    vec = torch.as_tensor(compact.history_features(hist, k, net.cfg.diff_scale, net.cfg.edges, net.cfg.gap, net.cfg.kinematics,
                                                   maps, net.cfg.map_cues))
    ds.arrays["history"] = hist
    if net.cfg.standardize:
        net.set_standardization(vec)
    clf = compact.CompactClassifier(net)
    cnn: torch.Tensor | None = None
    if init_cnn is not None:
        frozen_cnn_of(net, init_cnn)
        net.eval()
        with torch.inference_mode():
            cnn = torch.cat([net.cnn(img[i:i + 4096].float().unsqueeze(1) * (1.0 / 255.0) - 0.5)
                             for i in range(0, img.shape[0], 4096)]).clone()

    def forward(idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        ti = torch.as_tensor(idx)
        if cnn is not None:
            z = net.encode_cnn(cnn[ti], vec[ti])
            return net.head(z), z
        return net(img[ti], vec[ti])

    summary = train_loop(net, forward, clf, ds, out, cfg, weights, progress=progress)
    seeds = ds["episode_seed"].astype(np.int64)
    if init_cnn is not None:
        summary["train_config"] = dict(summary["train_config"]) | {"init_cnn": str(init_cnn), "cnn_frozen": True}
    compact.save(net, out, training={
        "data": str(data_path) if data_path is not None else None,
        "data_command": ds.meta.get("command"), "counts": ds.counts(),
        "episode_seed_min": int(seeds.min()), "episode_seed_max": int(seeds.max()),
        "episode_seeds": sorted(int(s) for s in np.unique(seeds)),
        **{k: summary[k] for k in ("train_config", "loss_weights", "train_samples", "val_samples", "wall_s")},
    }, validation=summary["val"])
    return summary
