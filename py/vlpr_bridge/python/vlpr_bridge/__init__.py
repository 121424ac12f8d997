"""vlpr_bridge: Python front of the VL-PR guidewire-navigation simulator.

`import vlpr_bridge` registers the Gymnasium ids ``vlpr/Coronary-v0``, ``vlpr/Carotid-v0``,
``vlpr/Renal-v0`` and ``vlpr/Mixed-v0`` (a randomised anatomy and target per episode). The native
layer (`vlpr_bridge._native`) wraps `vlpr-sim` and `vlpr-reward`; every error it raises derives from
:class:`VlprError`.
"""

from vlpr_bridge._native import (
    ANATOMY_KINDS,
    END_REASONS,
    ENV_DIM,
    GEO_DIM,
    GOAL_DIM,
    LAYOUT_VERSION,
    OBS_DIM,
    OBS_NAMES,
    PHASES,
    POSE_DIM,
    Anatomy,
    BatchEnv,
    Env,
    InvalidAnatomy,
    InvalidConfig,
    InvalidInput,
    RenderConfig,
    Renderer,
    RewardConfig,
    SimConfig,
    SimulationError,
    StateError,
    VlprError,
    __version__,
    load_anatomy,
)
from vlpr_bridge import reward
from vlpr_bridge.envs import ENV_IDS, VlprEnv, VlprVectorEnv, register_envs

register_envs()

__all__ = [
    "ANATOMY_KINDS",
    "END_REASONS",
    "ENV_DIM",
    "ENV_IDS",
    "GEO_DIM",
    "GOAL_DIM",
    "LAYOUT_VERSION",
    "OBS_DIM",
    "OBS_NAMES",
    "PHASES",
    "POSE_DIM",
    "Anatomy",
    "BatchEnv",
    "Env",
    "InvalidAnatomy",
    "InvalidConfig",
    "InvalidInput",
    "RenderConfig",
    "Renderer",
    "RewardConfig",
    "SimConfig",
    "SimulationError",
    "StateError",
    "VlprEnv",
    "VlprError",
    "VlprVectorEnv",
    "__version__",
    "load_anatomy",
    "register_envs",
    "reward",
]
