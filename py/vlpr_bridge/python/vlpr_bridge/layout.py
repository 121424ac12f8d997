"""Observation layouts by name, the version check every loader runs, and the audited migration of
files written before the versions were derived.

The layouts live in Rust (``crates/sim/src/layout.rs``): every entry of the policy observation
(``route``: ``s_pose ‖ s_env ‖ g_goal``) and of the classifier's vector input (``classifier``:
``s_pose ‖ g_goal ‖ s_geo``) has a name, a raw quantity, a scale, a clamp and a value when absent,
and the version (``route-83ef7ed6``) is a hash of all of that. Python reads entries by name
(:func:`index`, :func:`indices`), never by position arithmetic.

Loaders call :func:`check`; a file whose version differs raises :class:`LayoutMismatch` (an
``InvalidConfig``) naming both versions.

``python -m vlpr_bridge.layout show`` prints the layouts as JSON. ``python -m vlpr_bridge.layout
migrate PATH...`` rewrites the layout version of files written when every layout was called ``1``
(policies ``*.safetensors``, classifier folders), and only where that is known to be the same
layout: see :data:`AUDITED_LEGACY`. Tensors are copied unchanged; the file is replaced atomically.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vlpr_bridge import _native

LAYOUTS: dict[str, dict[str, Any]] = dict(_native.LAYOUTS)
ROUTE = "route"
CLASSIFIER = "classifier"
CLASSIFIER_MAP = "classifier_map"


class LayoutMismatch(_native.InvalidConfig):
    """A file's observation layout is not this build's. Attributes: ``layout`` (its name),
    ``found`` (the file's version), ``expected`` (this build's), ``path``."""

    def __init__(self, layout: str, found: Any, expected: str, path: str | Path | None = None) -> None:
        self.layout, self.found, self.expected, self.path = layout, found, expected, path
        where = f"{path}: " if path is not None else ""
        super().__init__(f"{where}{layout} layout version {found!r} does not match this build's {expected!r}"
                         " (retrain or re-export it; `python -m vlpr_bridge.layout migrate` only for audited legacy files)")


def version(layout: str = ROUTE) -> str:
    """The version of ``layout`` in this build."""
    return str(_layout(layout)["version"])


def names(layout: str = ROUTE, block: str | None = None) -> list[str]:
    """Entry names of ``layout`` (or of one of its blocks), in storage order."""
    lay = _layout(layout)
    if block is None:
        return list(lay["names"])
    if block not in lay["blocks"]:
        raise _native.InvalidConfig(f"layout {layout!r} has no block {block!r} (blocks: {list(lay['blocks'])})")
    return list(lay["blocks"][block])


def index(layout: str, name: str, block: str | None = None) -> int:
    """Position of entry ``name`` in ``layout``'s flat vector (or within ``block``)."""
    n = names(layout, block)
    try:
        return n.index(name)
    except ValueError:
        raise _native.InvalidConfig(f"layout {layout!r}{' block ' + repr(block) if block else ''} has no entry {name!r}") from None


def indices(layout: str, wanted: Sequence[str], block: str | None = None) -> list[int]:
    """Positions of several entries."""
    return [index(layout, w, block) for w in wanted]


def raw(layout: str, name: str, x: Any) -> Any:
    """Entry ``name``'s stored value(s) ``x`` back in the raw unit its layout names (the inverse of its
    scale; a clamped value stays at the clamp)."""
    entry = next((e for e in _layout(layout)["entries"] if e["name"] == name), None)
    if entry is None:
        raise _native.InvalidConfig(f"layout {layout!r} has no entry {name!r}")
    kind, k = entry["scale"]
    if kind == "div":
        return x * k
    if kind == "mul":
        return x / k
    if kind == "identity":
        return x
    raise _native.InvalidConfig(f"layout {layout!r} entry {name!r}: unknown scale {kind!r}")


def check(found: Any, layout: str = ROUTE, *, path: str | Path | None = None, names_found: Sequence[str] | None = None) -> None:
    """Raises :class:`LayoutMismatch` unless ``found`` is this build's version of ``layout`` (and, if
    given, ``names_found`` its entry names)."""
    expected = version(layout)
    if str(found) != expected or (names_found is not None and list(names_found) != names(layout)):
        raise LayoutMismatch(layout, found, expected, path)


def _layout(name: str) -> dict[str, Any]:
    if name not in LAYOUTS:
        raise _native.InvalidConfig(f"unknown layout {name!r} (expected one of {sorted(LAYOUTS)})")
    return LAYOUTS[name]


# Files written while every layout version was the constant 1, and what an audit of the git history
# found them to be. Migration accepts a legacy file only where the audit established its layout is
# byte-identical (names, order, scales, clamps, absent values) to the layout whose version is given
# here, and refuses it once the current version differs from that (the layout changed since).
#
# route, policies: s_pose ‖ s_env ‖ g_goal is unchanged from the first simulator commit (27d9ff2) to
# the commit that derived the versions: the three changes under version 1 (s_geo 7 → 8 entries in
# 6fa2723, s_geo rescaled to the phase boundaries in b63cfeb, the s_geo remaining clamp 5 → 20 in
# 0b8e007) are all in s_geo, which the policy does not see. Every version-1 policy whose obs_names are
# the current ones therefore has this layout.
#
# classifier: s_geo changed three times under version 1, so version 1 alone does not say which s_geo
# a classifier saw. Accepted are only the weights listed by SHA-256: the shipped models/phase-compact
# (ed057c4, 14:02), trained on data/sim-v6, generated after 0b8e007 (13:27), the last s_geo change
# (features.rs is unchanged between 0b8e007 and ed057c4 but for the removal of the unused features()).
AUDITED_LEGACY: dict[str, dict[str, Any]] = {
    ROUTE: {"legacy": "1", "version": "route-83ef7ed6"},
    CLASSIFIER: {"legacy": 1, "version": "classifier-78caf17b",
                 "weights_sha256": {"7eb664af9a98c5362259049f07aa24599831cbab7943916f516968af1765e45b"}},
}


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def migrate(path: str | Path) -> dict[str, Any]:
    """Rewrites the layout version of one audited legacy file (see :data:`AUDITED_LEGACY`); returns what
    it did. Raises :class:`LayoutMismatch` where the file is not audited or the layout has changed."""
    from vlpr_bridge.atomic import atomic_write_text

    p = Path(path)
    if p.is_dir():
        cfg_file = p / "config.json"
        cfg = json.loads(cfg_file.read_text())
        found = cfg.get("layout_version")
        if str(found) == version(CLASSIFIER):
            return {"path": str(p), "layout": CLASSIFIER, "action": "current"}
        a = AUDITED_LEGACY[CLASSIFIER]
        if found != a["legacy"] or a["version"] != version(CLASSIFIER):
            raise LayoutMismatch(CLASSIFIER, found, version(CLASSIFIER), p)
        sha = _sha256(p / "model.safetensors")
        if sha not in a["weights_sha256"]:
            raise LayoutMismatch(CLASSIFIER, found, version(CLASSIFIER), f"{p} (weights {sha[:12]} not audited)")
        cfg["layout_version"] = version(CLASSIFIER)
        cfg["layout_migrated_from"] = found
        atomic_write_text(cfg_file, json.dumps(cfg, indent=1) + "\n")
        return {"path": str(p), "layout": CLASSIFIER, "action": "migrated", "from": found, "to": cfg["layout_version"]}
    from safetensors import safe_open
    from safetensors.torch import save

    with safe_open(str(p), framework="pt") as f:
        meta = dict(f.metadata() or {})
        tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 (safe_open has no __iter__)
    found = meta.get("layout_version")
    if found == version(ROUTE):
        return {"path": str(p), "layout": ROUTE, "action": "current"}
    a = AUDITED_LEGACY[ROUTE]
    if found != a["legacy"] or a["version"] != version(ROUTE) or json.loads(meta.get("obs_names", "[]")) != names(ROUTE):
        raise LayoutMismatch(ROUTE, found, version(ROUTE), p)
    meta["layout_version"] = version(ROUTE)
    meta["layout"] = ROUTE
    meta["layout_migrated_from"] = str(found)
    from vlpr_bridge.atomic import atomic_write_bytes

    atomic_write_bytes(p, save(tensors, metadata=meta))
    return {"path": str(p), "layout": ROUTE, "action": "migrated", "from": found, "to": meta["layout_version"]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m vlpr_bridge.layout", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    sub.add_parser("show", help="print every layout (names, versions, entries) as JSON")
    m = sub.add_parser("migrate", help="rewrite the layout version of audited legacy files")
    m.add_argument("paths", nargs="+", type=Path, help="policy .safetensors files or classifier folders")
    a = p.parse_args(argv)
    if a.cmd == "show":
        print(json.dumps(LAYOUTS))
        return 0
    out = []
    rc = 0
    for path in a.paths:
        try:
            out.append(migrate(path))
        except LayoutMismatch as e:
            out.append({"path": str(path), "action": "refused", "error": str(e)})
            rc = 1
    for r in out:
        print(json.dumps(r))
    return rc


if __name__ == "__main__":
    sys.exit(main())
