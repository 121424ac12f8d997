"""The VL-PR reward on NumPy arrays, computed by the Rust crate `vlpr-reward`.

* ``risk(tau, e, kappa)``: ξ = 1 − exp(−(λ_τ τ + λ_e e + λ_κ κ²)); scalars give a float, arrays
  (broadcast) a float64 array.
* ``weights(phase, xi)``: W_g(ξ) as a float64 [2, 2] array; ``phase`` is a name or an index.
* ``context_reward(probs, phi, xi)``: Σ_g p_g ⟨W_g(ξ), Φ⟩_F per row; probs [N, 4], phi [N, 2, 2],
  xi [N] give float64 [N]; one row ([4], [2, 2], scalar) gives a float.
* ``phi(progress_delta_mm, tau, deviation_mm, curvature_per_mm)``, ``static_reward(phi)``,
  ``terminal_reward(end)``.

``config`` is a path to a reward TOML file, a :class:`vlpr_bridge.RewardConfig`, or ``None`` for the
shipped ``reward.toml``. Invalid
input raises :class:`vlpr_bridge.InvalidInput`; nothing returns NaN.
"""

from __future__ import annotations

from typing import overload

import os

import numpy as np
import numpy.typing as npt

from vlpr_bridge import _native
from vlpr_bridge._native import RewardConfig

PHASES = tuple(_native.PHASES)

ArrayLike = npt.ArrayLike
ConfigLike = RewardConfig | str | os.PathLike[str] | None


def _config(config: ConfigLike) -> RewardConfig | None:
    """A path is loaded (errors raise :class:`vlpr_bridge.InvalidConfig`); objects pass through."""
    if config is None or isinstance(config, RewardConfig):
        return config
    return RewardConfig.from_file(os.fspath(config))


@overload
def risk(tau: float, e: float, kappa: float, *, config: ConfigLike = None) -> float: ...
@overload
def risk(tau: ArrayLike, e: ArrayLike, kappa: ArrayLike, *, config: ConfigLike = None) -> float | np.ndarray: ...
def risk(tau: ArrayLike, e: ArrayLike, kappa: ArrayLike, *, config: ConfigLike = None) -> float | np.ndarray:
    """ξ of one state (scalars) or of many (arrays, broadcast together)."""
    if np.ndim(tau) == 0 and np.ndim(e) == 0 and np.ndim(kappa) == 0:
        return _native.risk(float(tau), float(e), float(kappa), config=_config(config))  # type: ignore[arg-type]
    t, ee, k = np.broadcast_arrays(np.asarray(tau, np.float64), np.asarray(e, np.float64), np.asarray(kappa, np.float64))
    out = _native.risk_batch(t.ravel(), ee.ravel(), k.ravel(), config=_config(config))
    return out.reshape(t.shape)


def weights(phase: str | int, xi: float, *, config: ConfigLike = None) -> np.ndarray:
    """W_g(ξ), float64 [2, 2]."""
    return _native.weights(phase, float(xi), config=_config(config))


def phi(progress_delta_mm: float, tau: float, deviation_mm: float, curvature_per_mm: float) -> np.ndarray:
    """Φ = [[Δs, −τ], [−e, −κ²]], float64 [2, 2]."""
    return _native.phi(float(progress_delta_mm), float(tau), float(deviation_mm), float(curvature_per_mm))


def context_reward(probs: ArrayLike, phi: ArrayLike, xi: ArrayLike, *, config: ConfigLike = None) -> float | np.ndarray:
    """Σ_g p_g ⟨W_g(ξ), Φ⟩_F per row (float64 [N]), or a float for one row."""
    p = np.asarray(probs, np.float64)
    f = np.asarray(phi, np.float64)
    x = np.asarray(xi, np.float64)
    if p.ndim == 1:
        return float(_native.context_reward(p[None], f[None], x.reshape(1), config=_config(config))[0])
    return _native.context_reward(p, f, x.reshape(-1), config=_config(config))


def static_reward(phi: ArrayLike, *, config: ConfigLike = None) -> float | np.ndarray:
    """⟨W_static, Φ⟩_F per row (float64 [N]), or a float for one [2, 2] matrix."""
    f = np.asarray(phi, np.float64)
    if f.ndim == 2:
        return float(_native.static_reward(f[None], config=_config(config))[0])
    return _native.static_reward(f, config=_config(config))


def terminal_reward(end: str, *, config: ConfigLike = None) -> float:
    """The terminal term of an end reason (``success``, ``unsafe_force``, ...)."""
    return _native.terminal_reward(end, config=_config(config))


__all__ = ["PHASES", "RewardConfig", "context_reward", "phi", "risk", "static_reward", "terminal_reward", "weights"]
