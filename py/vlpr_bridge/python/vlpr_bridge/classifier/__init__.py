"""Procedural classifier p(g | o_t) over ``PHASES`` = (cruise, bifurcation, retraction, final_align).

Two backends behind one callable interface (a batch o_t = ``{"image": uint8 [N, 64, 64], "s_pose":
float32 [N, 12], "g_goal": float32 [N, 4], "s_geo": float32 [N, 8]}`` → float64 [N, 4], rows summing
to 1), which is what the env's ``model`` context calls:

- ``compact`` (default, :mod:`.compact`): small CNN + MLP, CPU-fast, weights shipped in ``models/``;
- ``qwen2.5-vl`` (:mod:`.qwen`): Qwen2.5-VL-3B-Instruct with LoRA and the same softmax head.

``python -m vlpr_bridge.train --context model --classifier vlpr_bridge.classifier:default_classifier``
loads the shipped default (``$VLPR_CLASSIFIER`` overrides its folder). CLI: ``python -m
vlpr_bridge.classifier {train,eval,bench,table2}`` (see ``docs/classifier.md``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from vlpr_bridge import _native

_SHIPPED = Path("models") / "phase-compact"


def _shipped_model() -> Path:
    """``models/phase-compact`` of the checkout this package lives in (an editable install,
    ``py/vlpr_bridge/python/vlpr_bridge/classifier/``), else of the working directory (a wheel
    installed elsewhere, run from a checkout)."""
    for parent in Path(__file__).resolve().parents:
        if (parent / _SHIPPED / "config.json").is_file():
            return parent / _SHIPPED
    return Path.cwd() / _SHIPPED


DEFAULT_MODEL = _shipped_model()


def default_model_path() -> Path:
    env = os.environ.get("VLPR_CLASSIFIER")
    return Path(env) if env else DEFAULT_MODEL


def load_classifier(path: str | os.PathLike[str]) -> Any:
    """The classifier saved in ``path`` (backend read from its ``config.json``)."""
    p = Path(path)
    cfg_file = p / "config.json"
    if not cfg_file.exists():
        raise _native.InvalidConfig(f"{p}: no config.json (not a saved classifier)")
    backend = json.loads(cfg_file.read_text()).get("backend")
    if backend == "compact":
        from vlpr_bridge.classifier import compact

        return compact.load(p)
    if backend == "qwen2.5-vl":
        from vlpr_bridge.classifier import qwen

        return qwen.load(p)
    raise _native.InvalidConfig(f"{p}: unknown backend {backend!r}")


class DefaultClassifier:
    """The shipped default classifier (``models/phase-compact`` or ``$VLPR_CLASSIFIER``), loaded on
    construction; calling it classifies a batch o_t. A class, so that ``--classifier
    vlpr_bridge.classifier:default_classifier`` (a class is instantiated without arguments) and
    ``default_classifier()`` both give the callable the env's ``model`` context expects."""

    def __init__(self, path: str | os.PathLike[str] | None = None) -> None:
        p = Path(path) if path is not None else default_model_path()
        if not (p / "config.json").exists():
            raise _native.InvalidConfig(f"no saved classifier at {p}: train one with `python -m vlpr_bridge.classifier train`")
        self.inner = load_classifier(p)
        self.path = p

    def __call__(self, o: Any) -> Any:
        return self.inner(o)

    def __getattr__(self, name: str) -> Any:
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)


default_classifier = DefaultClassifier


__all__ = ["DEFAULT_MODEL", "DefaultClassifier", "default_classifier", "default_model_path", "load_classifier"]
