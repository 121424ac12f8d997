"""vlpr_bridge: Python front of the VL-PR guidewire-navigation simulator.

`import vlpr_bridge` registers the Gymnasium ids ``vlpr/Coronary-v0``, ``vlpr/Carotid-v0``,
``vlpr/Renal-v0`` and ``vlpr/Mixed-v0`` (a randomised anatomy and target per episode), and the
difficulty tiers ``vlpr/{Coronary,Carotid,Renal,Mixed}-{easy,hard}-v0``. The native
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
    LOCAL_LAYOUT_VERSION,
    LOCAL_OBS_DIM,
    LOCAL_OBS_NAMES,
    OBS_DIM,
    OBS_MODES,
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
from vlpr_bridge.envs import DIFFICULTIES, ENV_IDS, VlprEnv, VlprVectorEnv, obs_dim, obs_names, register_envs, tier_env_id

register_envs()

__all__ = [
    "ANATOMY_KINDS",
    "DIFFICULTIES",
    "END_REASONS",
    "ENV_DIM",
    "ENV_IDS",
    "GEO_DIM",
    "GOAL_DIM",
    "LAYOUT_VERSION",
    "LOCAL_LAYOUT_VERSION",
    "LOCAL_OBS_DIM",
    "LOCAL_OBS_NAMES",
    "OBS_DIM",
    "OBS_MODES",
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
    "obs_dim",
    "obs_names",
    "register_envs",
    "reward",
    "tier_env_id",
]
