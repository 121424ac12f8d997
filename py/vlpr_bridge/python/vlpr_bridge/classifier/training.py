"""Training loop shared by the backends: consecutive-pair batches, the procedural loss, TensorBoard."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vlpr_bridge.atomic import atomic_write_text
from vlpr_bridge.classifier.loss import LossWeights, procedural_loss
from vlpr_bridge.classifier.metrics import report
from vlpr_bridge.dataset import Dataset


@dataclass
class TrainConfig:
    steps: int = 3000
    batch_pairs: int = 128
    lr: float = 2e-3
    weight_decay: float = 1e-4
    val_fraction: float = 0.1
    seed: int = 0
    balance: bool = True
    val_max: int | None = None
    # Multipliers on the (balanced) sampling weight per class, in PHASES order.
    class_boost: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)


def pair_starts(ds: Dataset, idx: np.ndarray | None = None) -> np.ndarray:
    """Indices i with sample i+1 the next step of the same episode (within ``idx`` if given)."""
    ep, st = ds["episode"].astype(np.int64), ds["step"].astype(np.int64)
    ok = np.zeros(len(ds), bool)
    ok[:-1] = (ep[1:] == ep[:-1]) & (st[1:] == st[:-1] + 1)
    if idx is not None:
        mask = np.zeros(len(ds), bool)
        mask[idx] = True
        ok &= mask & np.roll(mask, -1)
    return np.nonzero(ok)[0]


def split_episodes(ds: Dataset, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample indices of a train/validation split by episode."""
    eps = np.unique(ds["episode"])
    rng = np.random.default_rng(seed)
    val_eps = rng.choice(eps, size=max(1, int(round(val_fraction * eps.size))) if val_fraction > 0 else 0, replace=False)
    is_val = np.isin(ds["episode"], val_eps)
    return np.nonzero(~is_val)[0], np.nonzero(is_val)[0]


def predict(fn: Callable[[dict[str, np.ndarray]], np.ndarray], ds: Dataset, idx: np.ndarray, batch: int = 512) -> np.ndarray:
    out = [fn(ds.inputs(idx[i:i + batch])) for i in range(0, idx.size, batch)]
    return np.concatenate(out) if out else np.zeros((0, 4))


def train_loop(
    model: torch.nn.Module,
    forward: Callable[[np.ndarray], tuple[torch.Tensor, torch.Tensor]],
    classify: Callable[[dict[str, np.ndarray]], np.ndarray],
    ds: Dataset,
    out: Path,
    cfg: TrainConfig,
    weights: LossWeights,
    params: list[torch.nn.Parameter] | None = None,
    progress: bool = True,
    eval_every: int = 500,
) -> dict[str, Any]:
    """Trains ``model`` (``forward(sample_indices) → (logits, z)``) and returns the validation report."""
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    tr, va = split_episodes(ds, cfg.val_fraction, cfg.seed)
    if cfg.val_max is not None and va.size > cfg.val_max:
        va = np.sort(rng.choice(va, size=cfg.val_max, replace=False))
    starts = pair_starts(ds, tr)
    lab = ds["oracle"].astype(np.int64)
    if cfg.balance:
        cnt = np.bincount(lab[starts], minlength=4).astype(np.float64)
        w = 1.0 / np.maximum(cnt, 1.0)[lab[starts]]
    else:
        w = np.ones(starts.size)
    w = w * np.asarray(cfg.class_boost, np.float64)[lab[starts]]
    w /= w.sum()
    opt = torch.optim.AdamW(params if params is not None else [p for p in model.parameters() if p.requires_grad],
                            lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.lr, total_steps=max(cfg.steps, 1), pct_start=0.1)
    tb = SummaryWriter(str(out / "tb"))
    labels_t = torch.as_tensor(lab)
    ep_t = torch.as_tensor(ds["episode"].astype(np.int64))
    st_t = torch.as_tensor(ds["step"].astype(np.int64))
    bar = tqdm(range(cfg.steps), disable=not progress, unit="step", dynamic_ncols=True)
    t0 = time.time()
    val: dict[str, Any] = {}
    for it in bar:
        model.train()
        a = rng.choice(starts, size=min(cfg.batch_pairs, starts.size), replace=True, p=w)
        idx = np.concatenate([a, a + 1])
        logits, z = forward(idx)
        ti = torch.as_tensor(idx)
        terms = procedural_loss(logits, z, labels_t[ti], ep_t[ti], st_t[ti], weights)
        opt.zero_grad(set_to_none=True)
        terms["loss"].backward()
        opt.step()
        sched.step()
        if it % 20 == 0:
            for k in ("loss", "ce", "temporal", "entropy"):
                tb.add_scalar(f"train/{k}", float(terms[k].detach()), it)
            bar.set_postfix(loss=f"{float(terms['loss'].detach()):.3f}", ce=f"{float(terms['ce']):.3f}")
        if va.size and ((it + 1) % eval_every == 0 or it + 1 == cfg.steps):
            model.eval()
            val = report(predict(classify, ds, va), lab[va])
            tb.add_scalar("val/accuracy", val["accuracy"], it)
            tb.add_scalar("val/ece", val["ece"], it)
            for p, v in val["per_class"].items():
                tb.add_scalar(f"val/acc_{p}", v["acc"], it)
    tb.close()
    model.eval()
    summary = {"train_config": asdict(cfg), "loss_weights": asdict(weights), "train_samples": int(tr.size),
               "val_samples": int(va.size), "wall_s": round(time.time() - t0, 1), "val": val}
    atomic_write_text(out / "train_summary.json", json.dumps(summary, indent=1, default=str) + "\n")
    return summary
