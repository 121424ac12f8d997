"""``python -m vlpr_bridge.classifier {train,eval,bench,table2}``.

- ``train --data data/NAME --out models/NAME [--backend compact|qwen2.5-vl --model-path PATH_OR_HUB_ID]``
- ``eval --data data/NAME --model models/NAME``: per-class accuracy, confusion matrix, ECE
- ``bench [--model ...] [--batch 64]``: inference time per sample on one CPU thread
- ``table2 --seed S [--json] [--model ...]``: Table II on a held-out set from unseen anatomy seeds
- ``example --data data/NAME --model models/NAME``: writes ``example.npz`` into the model folder: two
  correctly classified samples per phase with the model's probabilities (the shipped default's
  regression reference, checked by the tests)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from vlpr_bridge.classifier import default_model_path, load_classifier
from vlpr_bridge.classifier.loss import LossWeights


def _weights(a: argparse.Namespace) -> LossWeights:
    return LossWeights(ce=a.lambda_ce, temporal=a.lambda_temp, entropy=a.lambda_ent, paper_sign=a.paper_entropy_sign)


def cmd_train(a: argparse.Namespace) -> int:
    from vlpr_bridge import dataset
    from vlpr_bridge.classifier.training import TrainConfig

    ds = dataset.load(a.data)
    torch.set_num_threads(a.threads)
    if a.backend == "compact":
        from vlpr_bridge.classifier.compact_train import train_compact

        boost = tuple(float(x) for x in a.class_boost.split(","))
        if len(boost) != 4 or min(boost) <= 0:
            raise SystemExit(f"--class-boost needs 4 positive numbers (cruise,bifurcation,retraction,final_align), got {a.class_boost!r}")
        cfg = TrainConfig(steps=a.steps or 12000, batch_pairs=a.batch_pairs or 512, lr=a.lr or 2e-3, seed=a.seed,
                          class_boost=boost)  # type: ignore[arg-type]
        from vlpr_bridge.classifier.compact import CompactConfig

        from vlpr_bridge.classifier.compact import default_kinematics, default_map_cues

        summary = train_compact(ds, a.out, cfg, _weights(a), data_path=a.data, progress=not a.no_progress, init_cnn=a.init_cnn,
                                arch=CompactConfig(history=a.history, diff_scale=a.diff_scale, standardize=a.standardize, edges=a.edges,
                                                   vec_hidden=a.vec_hidden, z_dim=a.z_dim, geo=a.geo, gap=a.gap,
                                                   kinematics=default_kinematics() if a.kinematics else None,
                                                   map_cues=default_map_cues() if a.map_cues else None))
    else:
        from vlpr_bridge.classifier import qwen

        summary = qwen.train(ds, a.out, model_path=a.model_path, weights=_weights(a), epochs=a.epochs, lr=a.lr or 2e-4,
                             batch_pairs=a.batch_pairs or 4, max_steps=a.steps, seed=a.seed, progress=not a.no_progress,
                             data_path=a.data, quantize=a.quantize)
    print(json.dumps({"out": str(a.out), "val_accuracy": summary.get("val", {}).get("accuracy"),
                      "val_per_class": {k: v["acc"] for k, v in summary.get("val", {}).get("per_class", {}).items()},
                      "wall_s": summary.get("wall_s")}))
    return 0


def cmd_eval(a: argparse.Namespace) -> int:
    from vlpr_bridge import dataset
    from vlpr_bridge.classifier.metrics import format_report, report
    from vlpr_bridge.classifier.training import predict

    clf = load_classifier(a.model or default_model_path())
    ds = dataset.load(a.data).with_history(int(getattr(clf, "history", 0)))
    idx = np.arange(len(ds))
    r = report(predict(clf, ds, idx, batch=a.batch), ds["oracle"].astype(np.int64))
    rule = report(np.eye(4)[ds["rule"].astype(np.int64)], ds["oracle"].astype(np.int64))
    print(format_report(r))
    print(f"rule classifier: accuracy {rule['accuracy']:.4f}")
    if a.json:
        print(json.dumps({"model": r, "rule_accuracy": rule["accuracy"]}))
    return 0


def cmd_bench(a: argparse.Namespace) -> int:
    from vlpr_bridge import dataset

    torch.set_num_threads(1)
    clf = load_classifier(a.model or default_model_path())
    parts = list(dataset.record_episodes(range(2), seed=12345, max_steps=max(a.batch, 40)))
    arrays = dataset.concat(parts)
    n = arrays["oracle"].size
    idx = np.arange(a.batch) % n
    batch = {k: arrays[k][idx] for k in dataset.INPUTS}
    for _ in range(20):
        clf(batch)
    times = []
    for _ in range(a.repeats):
        t = time.perf_counter()
        clf(batch)
        times.append(time.perf_counter() - t)
    med = float(np.median(times))
    per = med / a.batch * 1e3
    print(f"batch {a.batch}, 1 CPU thread: {med * 1e3:.2f} ms per batch (median of {a.repeats}), {per:.4f} ms per sample")
    print(json.dumps({"batch": a.batch, "threads": 1, "ms_per_batch": round(med * 1e3, 3), "ms_per_sample": round(per, 4)}))
    return 0


def cmd_table2(a: argparse.Namespace) -> int:
    from vlpr_bridge.classifier import table2

    rc = None
    if a.render_config:
        from vlpr_bridge import _native

        rc = _native.RenderConfig.from_file(str(a.render_config))
    res = table2.run(seed=a.seed, model=a.model or default_model_path(), max_episodes=a.max_episodes, progress=not a.no_progress,
                     state=a.state, render_config=rc)
    print(table2.format_table(res))
    if a.json:
        print(json.dumps(table2.json_of(res)))
    return 0


def cmd_example(a: argparse.Namespace) -> int:
    from vlpr_bridge import dataset
    from vlpr_bridge.classifier.training import predict

    model = a.model or default_model_path()
    clf = load_classifier(model)
    ds = dataset.load(a.data).with_history(int(getattr(clf, "history", 0)))
    rng = np.random.default_rng(a.seed)
    oracle = ds["oracle"].astype(np.int64)
    chosen: list[int] = []
    for g in range(4):
        cand = rng.permutation(np.flatnonzero(oracle == g))[:512]
        if cand.size == 0:
            raise SystemExit(f"no samples of phase {g} in {a.data}")
        p = predict(clf, ds, cand, batch=256)
        ok = cand[p.argmax(axis=1) == g]
        if ok.size < 2:
            raise SystemExit(f"fewer than two correctly classified samples of phase {g}")
        chosen.extend(int(i) for i in ok[:2])
    idx = np.asarray(chosen)
    batch = ds.inputs(idx)
    probs = clf(batch)
    out = Path(model) / "example.npz"
    from vlpr_bridge.atomic import atomic_path

    with atomic_path(out, suffix=".npz") as tmp:
        np.savez(tmp, **batch, probs=np.asarray(probs, np.float64), oracle=oracle[idx])
    print(json.dumps({"example": str(out), "samples": int(idx.size)}))
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m vlpr_bridge.classifier", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train", help="train a classifier on a recorded dataset")
    t.add_argument("--data", type=Path, required=True)
    t.add_argument("--out", type=Path, required=True)
    t.add_argument("--backend", choices=["compact", "qwen2.5-vl"], default="compact")
    t.add_argument("--model-path", default="Qwen/Qwen2.5-VL-3B-Instruct", help="qwen2.5-vl: local folder or hub id")
    t.add_argument("--steps", type=int, default=None, help="optimiser steps (compact: default 12000; qwen: cap)")
    t.add_argument("--epochs", type=int, default=3, help="qwen2.5-vl: epochs over the pairs")
    t.add_argument("--batch-pairs", type=int, default=None, help="consecutive pairs per batch (compact 512, qwen 4)")
    t.add_argument("--lr", type=float, default=None, help="compact 2e-3, qwen 2e-4")
    t.add_argument("--lambda-ce", type=float, default=1.0)
    t.add_argument("--lambda-temp", type=float, default=0.01)
    t.add_argument("--lambda-ent", type=float, default=0.05)
    t.add_argument("--paper-entropy-sign", action="store_true", help="add +λ3·H as printed in the paper (rewards overconfidence)")
    t.add_argument("--quantize", choices=["auto", "4bit", "none"], default="auto", help="qwen2.5-vl: 4-bit QLoRA when CUDA+bitsandbytes")
    t.add_argument("--history", type=int, default=3, help="compact: previous steps the MLP sees as differences (0: o_t only)")
    t.add_argument("--diff-scale", type=float, default=25.0, help="compact: factor on those differences")
    t.add_argument("--standardize", action=argparse.BooleanOptionalAction, default=True,
                   help="compact: standardise the MLP's inputs with the training set's mean/std")
    t.add_argument("--edges", action=argparse.BooleanOptionalAction, default=True,
                   help="compact: add sharp features of s_geo's distances around the oracle's boundaries")
    t.add_argument("--geo", action=argparse.BooleanOptionalAction, default=True,
                   help="compact: --no-geo trains the image-and-pose-only variant (s_geo and its edges zeroed at the input)")
    t.add_argument("--gap", action=argparse.BooleanOptionalAction, default=False,
                   help="compact: add the tip's distance to the lumen wall (from s_geo) for every step of the history "
                        "(tried in session 10, not in the shipped model: docs/RESULTS.md; --kinematics, on by default, "
                        "already holds these gaps, so this needs --no-kinematics)")
    t.add_argument("--kinematics", action=argparse.BooleanOptionalAction, default=True,
                   help="compact: add per-step progress, insertion, wall gap and the margins of the oracle's buckling and "
                        "stalled-contact rules computed from them (compact.kinematic_features; includes --gap's cues)")
    t.add_argument("--map-cues", action=argparse.BooleanOptionalAction, default=True,
                   help="compact: add the vessel-map cues of s_map (wall clearance of the distal wire and depth off the target "
                        "path in the anatomy's tubes, overshoot past the next take-off) and the stalled-contact margin from "
                        "them (compact.map_features; needs a dataset recorded with s_map)")
    t.add_argument("--init-cnn", type=Path, default=None, metavar="MODEL",
                   help="compact: take the image branch of this compact model, frozen, and train only the rest (minutes)")
    t.add_argument("--vec-hidden", type=int, default=128, help="compact: width of the (s_pose, g_goal, s_geo) MLP")
    t.add_argument("--z-dim", type=int, default=128, help="compact: width of the fused z_t")
    t.add_argument("--class-boost", default="1,1,2,1", help="compact: sampling multipliers per class after balancing (cruise,bifurcation,retraction,final_align)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=2)
    t.add_argument("--no-progress", action="store_true")
    t.set_defaults(fn=cmd_train)
    e = sub.add_parser("eval", help="per-class accuracy, confusion matrix, ECE on a dataset")
    e.add_argument("--data", type=Path, required=True)
    e.add_argument("--model", type=Path, default=None)
    e.add_argument("--batch", type=int, default=512)
    e.add_argument("--json", action="store_true")
    e.set_defaults(fn=cmd_eval)
    b = sub.add_parser("bench", help="inference time per sample, one CPU thread")
    b.add_argument("--model", type=Path, default=None)
    b.add_argument("--batch", type=int, default=64)
    b.add_argument("--repeats", type=int, default=200)
    b.set_defaults(fn=cmd_bench)
    tb = sub.add_parser("table2", help="Table II (rule vs model per class) on unseen anatomies")
    tb.add_argument("--seed", type=int, default=2026)
    tb.add_argument("--model", type=Path, default=None)
    tb.add_argument("--max-episodes", type=int, default=3000)
    tb.add_argument("--json", action="store_true")
    tb.add_argument("--no-progress", action="store_true")
    tb.add_argument("--state", choices=["sim", "perception"], default="sim",
                    help="classifier inputs from the simulator's tip, or from perception on the rendered frames (deployment conditions)")
    tb.add_argument("--render-config", type=Path, default=None, help="render TOML (the frames perception sees)")
    tb.set_defaults(fn=cmd_table2)
    ex = sub.add_parser("example", help="write the model's regression example (two samples per phase)")
    ex.add_argument("--data", type=Path, required=True)
    ex.add_argument("--model", type=Path, default=None)
    ex.add_argument("--seed", type=int, default=0)
    ex.set_defaults(fn=cmd_example)
    a = p.parse_args(argv)
    return int(a.fn(a))


if __name__ == "__main__":
    sys.exit(main())
