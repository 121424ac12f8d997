"""The learned tip check of ``crates/perception`` (``vlpr_perception::verify``): data, training, export.

The classical detector's confident-wrong frames are mostly looped or prolapsed tips, where the end it
finds is a loop's apex or a crossing (docs/perception.md). This trains a small convolutional network
on the frame around the tip found, in the tip's own frame (``verify::tip_crop``: 32 x 32 px, the tip
direction pointing right, 8 px ahead of the tip and 24 behind), to score whether that tip is more
than 2 mm from the wire's true end. The pipeline lowers the confidence of a tip it scores as wrong.

One command makes the shipped weights::

    python -m vlpr_bridge.tip_verifier --out crates/perception/models/tip_verifier.safetensors

It renders the frames with the perception eval example (``--dump-crops``; scripted-expert and
random-action episodes of the three reference anatomies, the renderer's noise, drift and
distractors on, episode seeds ``1000 * S + k`` for the training seeds S, never the eval seeds used
in docs/RESULTS.md), trains on CPU, and writes the weights atomically with a JSON report beside
them. The file holds the torch module's tensors (``f.0``, ``f.3``, ``f.6`` convolutions, ``h.1``,
``h.3`` dense) and ``check.input`` / ``check.p_wrong``, one crop and the score torch gives it, which
the Rust loader's test reproduces.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from vlpr_bridge.atomic import atomic_write_bytes

CROP = 32
HEAD = 4  # error (mm), confidence, folded, episode
REC = HEAD + CROP * CROP
ANATOMIES = ("coronary", "carotid", "renal")
WRONG_MM = 2.0
FORMAT = "vlpr-tip-verifier"


class Verifier(nn.Module):
    """Three 3x3 convolutions with ReLU and 2x2 max pooling, then two dense layers (a logit)."""

    def __init__(self, c1: int = 4, c2: int = 8, c3: int = 8, hidden: int = 16) -> None:
        super().__init__()
        self.f = nn.Sequential(
            nn.Conv2d(1, c1, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(c1, c2, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(c2, c3, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
        )
        side = CROP // 8
        self.h = nn.Sequential(nn.Flatten(), nn.Linear(c3 * side * side, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.h(self.f(x)).squeeze(1)


def read_crops(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(crops [N, 1, CROP, CROP], head [N, 4]) of one ``--dump-crops`` file."""
    raw = np.fromfile(path, dtype="<f4")
    if raw.size % REC:
        raise ValueError(f"{path}: {raw.size} floats is not a whole number of {REC}-float records")
    d = raw.reshape(-1, REC)
    if not np.isfinite(d).all():
        raise ValueError(f"{path}: non-finite values")
    return d[:, HEAD:].reshape(-1, 1, CROP, CROP), d[:, :HEAD]


def render(eval_bin: str, data: Path, seeds: list[int], episodes: int) -> list[Path]:
    """The crop files of every anatomy and seed, rendering those not in ``data`` yet."""
    data.mkdir(parents=True, exist_ok=True)
    out = []
    for a in ANATOMIES:
        for s in seeds:
            p = data / f"{a}-{s}-{episodes}.bin"
            if not p.exists():
                tmp = p.with_suffix(".part")
                cmd = [eval_bin, "--anatomy", a, "--episodes", str(episodes), "--seed", str(s),
                       "--json", "--dump-crops", str(tmp)]
                r = subprocess.run(cmd, capture_output=True, text=True)
                if r.returncode != 0:
                    raise RuntimeError(f"{' '.join(cmd)} failed ({r.returncode}): {r.stderr[-1500:]}")
                tmp.rename(p)
            out.append(p)
    return out


def load(paths: list[Path]) -> tuple[np.ndarray, np.ndarray]:
    xs, hs = zip(*(read_crops(p) for p in paths))
    return np.concatenate(xs), np.concatenate(hs)


def rates(p_wrong: np.ndarray, head: np.ndarray, threshold: float) -> dict[str, float]:
    """Detection and confident-wrong rates over the frames, before and after the check."""
    n = max(len(head), 1)
    conf = head[:, 1] >= 0.5
    wrong = head[:, 0] > WRONG_MM
    keep = conf & (p_wrong < threshold)
    return {
        "frames": int(len(head)),
        "detection_before": float(conf.sum() / n),
        "confident_wrong_before": float((conf & wrong).sum() / n),
        "detection_after": float(keep.sum() / n),
        "confident_wrong_after": float((keep & wrong).sum() / n),
        "right_rejected": float((conf & ~wrong & ~keep).sum() / n),
    }


def train(x: np.ndarray, head: np.ndarray, epochs: int, seed: int, progress: bool = True) -> Verifier:
    """Trains on every frame with a tip found (the label: error above 2 mm)."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = Verifier()
    opt = torch.optim.Adam(net.parameters(), 1e-3, weight_decay=1e-4)
    y = torch.tensor((head[:, 0] > WRONG_MM).astype(np.float32))
    xt = torch.tensor(x)
    pos = float(y.sum())
    # The wrong frames are 2-4% of the data: weigh them up by the square root of the imbalance.
    w = torch.tensor(((len(y) - pos) / max(pos, 1.0)) ** 0.5)
    loss_f = nn.BCEWithLogitsLoss(pos_weight=w)
    t0 = time.time()
    for ep in range(epochs):
        perm = torch.tensor(rng.permutation(len(y)))
        total = 0.0
        for i in range(0, len(perm), 256):
            b = perm[i : i + 256]
            xb = xt[b]
            if rng.random() < 0.5:  # the crop's two sides across the wire are equivalent
                xb = torch.flip(xb, [2])
            loss = loss_f(net(xb), y[b])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(b)
        if progress:
            print(f"epoch {ep + 1}/{epochs}: loss {total / len(y):.4f} ({time.time() - t0:.0f} s)", file=sys.stderr)
    return net.eval()


def score(net: Verifier, x: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        xt = torch.tensor(x)
        return torch.cat([torch.sigmoid(net(xt[i : i + 4096])) for i in range(0, len(xt), 4096)]).numpy()


def export(net: Verifier, out: Path, metadata: dict[str, str], check: np.ndarray) -> None:
    """Writes the weights, ``check.input`` (one crop) and ``check.p_wrong`` atomically."""
    from safetensors.torch import save

    tensors = {k: v.detach().contiguous().float() for k, v in net.state_dict().items()}
    ci = torch.tensor(check.reshape(1, 1, CROP, CROP).astype(np.float32))
    with torch.no_grad():
        tensors["check.input"] = ci.reshape(CROP, CROP).contiguous()
        tensors["check.p_wrong"] = torch.sigmoid(net(ci)).reshape(1).contiguous()
    atomic_write_bytes(out, save(tensors, metadata={"format": FORMAT, **metadata}))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vlpr_bridge.tip_verifier", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="crates/perception/models/tip_verifier.safetensors")
    ap.add_argument("--eval-bin", default="target/release/examples/eval",
                    help="the perception eval example (cargo build --release --workspace --examples)")
    ap.add_argument("--data", default="target/tip-verifier-data", help="where the rendered crops are kept")
    ap.add_argument("--train-seeds", default="500,501,503,504,505")
    ap.add_argument("--val-seeds", default="502")
    ap.add_argument("--episodes", type=int, default=40, help="episodes per anatomy and seed")
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--threshold", type=float, default=0.5, help="p(wrong) at which the pipeline lowers the confidence")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    tr = [int(s) for s in a.train_seeds.split(",") if s]
    va = [int(s) for s in a.val_seeds.split(",") if s]
    if set(tr) & set(va):
        ap.error("--train-seeds and --val-seeds overlap")
    data = Path(a.data)
    xtr, htr = load(render(a.eval_bin, data, tr, a.episodes))
    xva, hva = load(render(a.eval_bin, data, va, a.episodes))
    print(f"train {len(htr)} frames ({int((htr[:, 0] > WRONG_MM).sum())} wrong), "
          f"validation {len(hva)}", file=sys.stderr)
    net = train(xtr, htr, a.epochs, a.seed)
    report = {"validation": rates(score(net, xva), hva, a.threshold), "train": rates(score(net, xtr), htr, a.threshold),
              "threshold": a.threshold, "train_seeds": tr, "val_seeds": va, "episodes": a.episodes,
              "epochs": a.epochs, "seed": a.seed}
    out = Path(a.out)
    export(net, out, {"threshold": str(a.threshold), "crop": str(CROP), "report": json.dumps(report)}, xva[0, 0])
    atomic_write_bytes(out.with_suffix(".json"), (json.dumps(report, indent=1) + "\n").encode())
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
