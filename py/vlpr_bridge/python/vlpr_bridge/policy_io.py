"""Policy export: a plain MLP in safetensors, with the observation layout in the metadata.

Tensors ``layers.{k}.weight`` [out, in] and ``layers.{k}.bias`` [out], k = 0..L-1, applied as
``x → act(W_k x + b_k)`` for the hidden layers and ``out(W_{L-1} x + b_{L-1})`` last. Metadata
(all strings): ``format`` = ``vlpr-policy``, ``format_version`` = ``1``, ``layout`` (the
observation mode the policy was trained on, ``local`` | ``route``, which is also its layout's name;
files written before it existed are ``route``), ``layout_version`` (derived from the layout's names
and scales, see :mod:`vlpr_bridge.layout`), ``obs_dim``, ``obs_names`` (JSON list) of that layout,
``action_dim``, ``action_names`` (JSON), ``action_scale``
(JSON: ``max_translate_mm``, ``max_rotate_deg`` — the action is in [-1, 1]² and multiplied by
these), ``activation`` (``relu`` | ``tanh``), ``output`` (``tanh`` | ``clip``), ``algo``, ``env``,
``context``, ``steps``. :func:`load_policy` refuses a file whose layout version or entry names are
not this build's (:class:`vlpr_bridge.layout.LayoutMismatch`, naming both versions); a runtime that
loads these files elsewhere must do the same. Files are written atomically.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from vlpr_bridge import _native
from vlpr_bridge import layout as _layout
from vlpr_bridge.atomic import atomic_write_bytes

FORMAT = "vlpr-policy"
FORMAT_VERSION = 1
ACTION_NAMES = ("translate", "rotate")


class MlpPolicy(nn.Module):
    """The deterministic policy of an exported file."""

    def __init__(self, layers: list[nn.Linear], activation: str, output: str) -> None:
        super().__init__()
        self.layers = nn.ModuleList(layers)
        self.activation = activation
        self.output = output

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        act = torch.relu if self.activation == "relu" else torch.tanh
        x = obs
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i + 1 < len(self.layers):
                x = act(x)
        return torch.tanh(x) if self.output == "tanh" else torch.clamp(x, -1.0, 1.0)

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions for a batch ([N, obs_dim]) or one observation, float32."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        return self(x).numpy()


def export_policy(
    path: str | Path,
    linears: list[nn.Linear],
    *,
    activation: str,
    output: str,
    algo: str,
    env_id: str,
    context: str,
    steps: int,
    sim_config: _native.SimConfig | None = None,
    obs: str = "route",
    extra: dict[str, str] | None = None,
) -> Path:
    """Writes the MLP given by its Linear layers (input first) to ``path``; ``obs`` is the
    observation mode it was trained on."""
    from safetensors.torch import save

    from vlpr_bridge.envs import obs_dim

    cfg = sim_config or _native.SimConfig()
    dim = obs_dim(obs)
    if linears[0].in_features != dim or linears[-1].out_features != 2:
        raise _native.InvalidConfig(f"policy maps {linears[0].in_features} → {linears[-1].out_features}, expected {dim} → 2 (obs {obs})")
    tensors: dict[str, torch.Tensor] = {}
    for k, lin in enumerate(linears):
        tensors[f"layers.{k}.weight"] = lin.weight.detach().cpu().float().contiguous().clone()
        tensors[f"layers.{k}.bias"] = lin.bias.detach().cpu().float().contiguous().clone()
    meta = {
        "format": FORMAT,
        "format_version": str(FORMAT_VERSION),
        "layout": obs,
        "layout_version": _layout.version(obs),
        "obs_dim": str(dim),
        "obs_names": json.dumps(_layout.names(obs)),
        "action_dim": "2",
        "action_names": json.dumps(list(ACTION_NAMES)),
        "action_scale": json.dumps({"max_translate_mm": cfg.max_translate_mm, "max_rotate_deg": cfg.max_rotate_deg}),
        "activation": activation,
        "output": output,
        "num_layers": str(len(linears)),
        "algo": algo,
        "env": env_id,
        "context": context,
        "steps": str(steps),
    }
    meta.update(extra or {})
    p = Path(path)
    atomic_write_bytes(p, save(tensors, metadata=meta))
    return p


def read_metadata(path: str | Path) -> dict[str, str]:
    """The metadata of an exported policy."""
    from safetensors import safe_open

    with safe_open(str(path), framework="pt") as f:
        return dict(f.metadata() or {})


def obs_mode_of(meta: dict[str, str]) -> str:
    """The observation mode of a policy's metadata (its ``layout``; ``route`` for files older than it)."""
    return meta.get("layout", "route")


def load_policy(path: str | Path) -> tuple[MlpPolicy, dict[str, str]]:
    """Loads an exported policy; raises :class:`~vlpr_bridge.layout.LayoutMismatch` (an ``InvalidConfig``) if its
    observation layout is not this build's layout of its mode (``meta["layout"]``, ``route`` for files
    older than the modes). The returned metadata has ``obs_mode`` set to that mode."""
    from safetensors.torch import load_file

    from vlpr_bridge.envs import OBS_MODES

    meta = read_metadata(path)
    if meta.get("format") != FORMAT:
        raise _native.InvalidConfig(f"{path}: not a {FORMAT} file")
    mode = obs_mode_of(meta)
    if mode not in OBS_MODES:
        raise _native.InvalidConfig(f"{path}: unknown observation mode {mode!r} (expected one of {OBS_MODES})")
    _layout.check(meta.get("layout_version"), mode, path=path, names_found=json.loads(meta.get("obs_names", "[]")))
    meta["obs_mode"] = mode
    t = load_file(str(path))
    layers = []
    for k in range(int(meta["num_layers"])):
        w, b = t[f"layers.{k}.weight"], t[f"layers.{k}.bias"]
        lin = nn.Linear(w.shape[1], w.shape[0])
        with torch.no_grad():
            lin.weight.copy_(w)
            lin.bias.copy_(b)
        layers.append(lin)
    pol = MlpPolicy(layers, meta["activation"], meta["output"])
    pol.eval()
    return pol, meta


def linears_of(module: Any) -> list[nn.Linear]:
    """The Linear layers of a module, in order."""
    return [m for m in module.modules() if isinstance(m, nn.Linear)]
