"""Gymnasium environments on the Rust simulator, with the context reward computed in Rust.

Ids (registered by ``import vlpr_bridge``): ``vlpr/Coronary-v0``, ``vlpr/Carotid-v0``,
``vlpr/Renal-v0`` (the reference anatomy, or a randomised instance per episode with
``randomize_anatomy=True``; a target drawn per episode unless ``target`` is given) and
``vlpr/Mixed-v0`` (a randomised anatomy of any kind and a random target per episode).

Difficulty tiers (randomised anatomies, a random target per episode, ``difficulty`` fixed by the
id): ``vlpr/{Coronary,Carotid,Renal,Mixed}-{easy,hard}-v0``. ``easy`` is the randomisation of the
ids above; ``hard`` has acute and retrograde take-offs that a straight push does not enter
(``vlpr_sim::anatomy::Difficulty``; measured in docs/RESULTS.md, issue 15).

Keyword options: ``obs`` in ``local | route`` (default ``local``, the paper's state s_t = [s_env,
s_pose]: local vessel geometry, tip pose and the goal relative to the tip, nothing of the route;
``route`` is the first layout, whose s_env samples the target path ahead of the tip, kept as an
ablation and for the policies trained with it; the layouts are :func:`obs_names`); ``context`` in ``static | rule | oracle | model``; ``classifier`` for ``model``: a
callable that takes a batch o_t = ``{"image": uint8 [N, S, S], "s_pose": float32 [N, 12], "g_goal":
float32 [N, 4], "s_geo": float32 [N, 8]}`` and returns p(g | o_t) as [N, 4] (rows summing to 1, in
the order of :data:`vlpr_bridge.PHASES`); ``render_mode="rgb_array"`` (the fluoroscopy frame as
H×W×3 uint8); ``sim_config``, ``reward_config``, ``render_config``; ``state`` in ``sim | perception``
(single env only): with ``perception`` the observation is computed from the perception estimate on
the rendered frame (:class:`vlpr_bridge.perception.Perception`: detection, tracking, registration to
the vessel map) and the robot's own state (inserted length, accumulated rotation, last action), not
from the simulator's tip; ``info["perception"]`` carries the estimate's confidence, mode and tip.

Reward of the step t → t+1: ``r_t = Σ_g p(g | o_t) ⟨W_g(ξ_t), Φ_{t+1}⟩_F + terminal`` (``static``:
⟨W_static, Φ⟩_F + terminal). For ``oracle``/``rule`` p(g | o_t) is the one-hot label of state t; for
``model`` the classifier is called on each new observation and its output weights the next step.
``info`` carries ``phi`` [2, 2], ``xi``, ``probs`` (the p(g | o_t) used), ``oracle`` and ``rule``
(phase indices of the state after the step), ``contact``, ``success`` and every simulator field.
With ``model``, ``info["model_phase"]`` is the classifier's argmax on that state (the vector env: on the
state each env shows now, so for the envs that just autoreset it is the new episode's first state
while ``oracle`` is the final one's; compare where ``info["reset"]`` is false).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from vlpr_bridge import _native

Classifier = Callable[[Mapping[str, np.ndarray]], Any]
CONTEXTS = ("static", "rule", "oracle", "model")
OBS_MODES = ("local", "route")
DEFAULT_OBS = "local"
STATES = ("sim", "perception")
# Observations are normalised (lengths /10 to /100 mm, ratios clamped); no entry comes near this.
OBS_BOUND = 100.0
DIFFICULTIES = ("easy", "hard")
_BASE_IDS = {"vlpr/Coronary-v0": "coronary", "vlpr/Carotid-v0": "carotid", "vlpr/Renal-v0": "renal", "vlpr/Mixed-v0": "mixed"}
# id -> (anatomy, difficulty): the tier ids always randomise the anatomy
TIER_IDS = {f"vlpr/{a.capitalize()}-{d}-v0": (a, d) for d in DIFFICULTIES for a in ("coronary", "carotid", "renal", "mixed")}
_ANATOMY_OF = dict(_BASE_IDS) | {k: a for k, (a, _) in TIER_IDS.items()}
ENV_IDS = tuple(_ANATOMY_OF)


def tier_env_id(anatomy: str, difficulty: str) -> str:
    """The env id of an anatomy (``coronary|carotid|renal|mixed``) in a difficulty tier."""
    if difficulty not in DIFFICULTIES:
        raise _native.InvalidConfig(f"unknown difficulty {difficulty!r} (expected one of {DIFFICULTIES})")
    return f"vlpr/{anatomy.capitalize()}-{difficulty}-v0"


def _check_obs(obs: str) -> str:
    if obs not in OBS_MODES:
        raise _native.InvalidConfig(f"unknown observation mode {obs!r} (expected one of {OBS_MODES})")
    return obs


def obs_names(obs: str = DEFAULT_OBS) -> list[str]:
    """Names of the flat observation's entries of a mode, in order (its layout has the mode's name)."""
    from vlpr_bridge import layout

    return layout.names(_check_obs(obs))


def obs_dim(obs: str = DEFAULT_OBS) -> int:
    """Length of the flat observation of a mode."""
    return len(obs_names(obs))


def layout_version(obs: str = DEFAULT_OBS) -> str:
    """Layout version of a mode (exported policies carry it)."""
    from vlpr_bridge import layout

    return layout.version(_check_obs(obs))


def observation_space(obs: str = DEFAULT_OBS) -> spaces.Box:
    """Single-env observation space of a mode: float32 [obs_dim(obs)] (layout :func:`obs_names`)."""
    return spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(obs_dim(obs),), dtype=np.float32)


def _sim_config(sim_config: _native.SimConfig | None, obs: str) -> _native.SimConfig:
    return (sim_config or _native.SimConfig()).with_observation(_check_obs(obs))


def action_space() -> spaces.Box:
    """Single-env action space: (translate, rotate) in [-1, 1]²."""
    return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


def _scenario(anatomy: str | _native.Anatomy, randomize_anatomy: bool, difficulty: str = "easy") -> dict[str, Any]:
    if difficulty not in DIFFICULTIES:
        raise _native.InvalidConfig(f"unknown difficulty {difficulty!r} (expected one of {DIFFICULTIES})")
    if isinstance(anatomy, _native.Anatomy):
        if randomize_anatomy or difficulty != "easy":
            raise _native.InvalidConfig("randomize_anatomy and a difficulty tier need a kind name, not an Anatomy")
        return {"anatomy": anatomy}
    if anatomy == "mixed":
        return {"kinds": list(_native.ANATOMY_KINDS), "difficulty": difficulty}
    if anatomy not in _native.ANATOMY_KINDS:
        raise _native.InvalidConfig(f"unknown anatomy {anatomy!r} (expected one of {list(_native.ANATOMY_KINDS)} or 'mixed')")
    if randomize_anatomy or difficulty != "easy":
        return {"kinds": [anatomy], "difficulty": difficulty}
    return {"anatomy": anatomy}


def _native_context(context: str, classifier: Classifier | None) -> str:
    if context not in CONTEXTS:
        raise _native.InvalidConfig(f"unknown context {context!r} (expected one of {CONTEXTS})")
    if context == "model":
        if classifier is None or not callable(classifier):
            raise _native.InvalidConfig("context 'model' needs a callable classifier")
        return "external"
    return context


def _probs_of(classifier: Classifier, inputs: Mapping[str, np.ndarray], n: int) -> np.ndarray:
    out = classifier(inputs)
    if hasattr(out, "detach"):
        out = out.detach().cpu().numpy()
    p = np.asarray(out, dtype=np.float64)
    if p.shape != (n, 4):
        raise _native.InvalidInput(f"classifier returned shape {p.shape}, expected ({n}, 4)")
    return p


def _gray_to_rgb(pixels: np.ndarray) -> np.ndarray:
    return np.repeat(pixels[..., None], 3, axis=2)


class VlprEnv(gym.Env[np.ndarray, np.ndarray]):
    """One guidewire navigation environment (see the module docs for the options)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        anatomy: str | _native.Anatomy = "coronary",
        *,
        obs: str = DEFAULT_OBS,
        context: str = "static",
        classifier: Classifier | None = None,
        randomize_anatomy: bool = False,
        difficulty: str = "easy",
        target: int | str | None = None,
        render_mode: str | None = None,
        sim_config: _native.SimConfig | None = None,
        reward_config: _native.RewardConfig | None = None,
        render_config: _native.RenderConfig | None = None,
        state: str = "sim",
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise _native.InvalidConfig(f"unknown render_mode {render_mode!r}")
        if state not in STATES:
            raise _native.InvalidConfig(f"unknown state {state!r} (expected one of {STATES})")
        self.render_mode = render_mode
        self.state = state
        self._render_config = render_config
        self._perception: _native.Perception | None = None
        self._rotation_deg = 0.0
        self.context = context
        self.classifier = classifier
        self.obs_mode = _check_obs(obs)
        self._env = _native.Env(
            **_scenario(anatomy, randomize_anatomy, difficulty),
            target=target,
            context=_native_context(context, classifier),
            sim_config=_sim_config(sim_config, obs),
            reward_config=reward_config,
            render_config=render_config,
        )
        self.observation_space = observation_space(obs)
        self.action_space = action_space()
        self._probs: np.ndarray | None = None

    @property
    def native(self) -> _native.Env:
        """The native environment."""
        return self._env

    def _classify(self, new_episode: bool) -> None:
        if self.classifier is not None and self.context == "model":
            x = self._env.classifier_inputs()
            batch = {k: v[None] for k, v in x.items()}
            # Where an episode starts, so that a classifier with a temporal history starts afresh.
            batch["reset"] = np.array([new_episode])
            self._probs = _probs_of(self.classifier, batch, 1)[0]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts an episode; ``seed`` is the simulator's episode seed (else one drawn from ``np_random``)."""
        super().reset(seed=seed)
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**63 - 1))
        obs, info = self._env.reset(episode_seed)
        self._classify(True)
        if self.state == "perception":
            anatomy, target = self._env.anatomy, self._env.target
            if anatomy is None or target is None:
                raise _native.SimulationError("env has no world after reset")
            # The view and the vessel map of this episode's anatomy (a randomised one changes per episode).
            self._perception = _native.Perception(anatomy, target, render_config=self._render_config)
            self._rotation_deg = 0.0
            obs = self._perceive(info, (0.0, 0.0))
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64)
        obs, reward, terminated, truncated, info = self._env.step(a, probs=self._probs)
        self._classify(False)
        if self._probs is not None and self.context == "model":
            info["model_phase"] = int(np.argmax(self._probs))
        if self.state == "perception":
            self._rotation_deg += float(np.degrees(info["rotate_delta_rad"]))
            clipped = np.clip(a, -1.0, 1.0)
            obs = self._perceive(info, (float(clipped[0]), float(clipped[1])))
        return obs, reward, terminated, truncated, info

    def _perceive(self, info: dict[str, Any], last_action: tuple[float, float]) -> np.ndarray:
        """The observation from the perception estimate on the rendered frame and the robot state."""
        if self._perception is None:
            raise _native.SimulationError("perception used before reset")
        frame = self._env.render_frame()["pixels"]
        out = self._perception.process(frame, inserted_mm=float(info["inserted_mm"]), rotation_deg=self._rotation_deg, last_action=last_action, obs=self.obs_mode)
        info["perception"] = {k: out[k] for k in ("confidence", "mode", "detected", "tip_px", "tip_mm", "measured", "lift_confidence")}
        return np.asarray(out["obs"], dtype=np.float32)

    def expert_action(self) -> np.ndarray:
        """The scripted expert's action for the current state."""
        return self._env.expert_action()

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        if self.render_mode != "rgb_array":
            return None
        return _gray_to_rgb(self._env.render_frame()["pixels"])


class VlprVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """N environments stepped by the Rust batch env in one call (GIL released, rayon across envs).

    Autoreset happens in the same step (``AutoresetMode.SAME_STEP``): an env that ended returns the
    first observation of its next episode, its last one is in ``info["final_obs"][i]`` with
    ``info["_final_obs"][i]`` (= ``info["reset"][i]``) set; the other info arrays describe the step
    just taken. Env i's k-th episode uses the seed ``episode_seed(seed, i, k)`` of vlpr-sim. An env
whose simulation diverges ends its episode as truncated (``info["diverged"][i]``, end ``diverged``),
is counted in :attr:`diverged_episodes` and autoresets; the other envs are unaffected.
    """

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int = 8,
        anatomy: str | _native.Anatomy = "coronary",
        *,
        obs: str = DEFAULT_OBS,
        context: str = "static",
        classifier: Classifier | None = None,
        randomize_anatomy: bool = False,
        difficulty: str = "easy",
        target: int | str | None = None,
        render_mode: str | None = None,
        sim_config: _native.SimConfig | None = None,
        reward_config: _native.RewardConfig | None = None,
        render_config: _native.RenderConfig | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise _native.InvalidConfig(f"unknown render_mode {render_mode!r}")
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.context = context
        self.classifier = classifier
        self.obs_mode = _check_obs(obs)
        self._batch = _native.BatchEnv(
            self.num_envs,
            **_scenario(anatomy, randomize_anatomy, difficulty),
            target=target,
            context=_native_context(context, classifier),
            sim_config=_sim_config(sim_config, obs),
            reward_config=reward_config,
            render_config=render_config,
        )
        self.single_observation_space = observation_space(obs)
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._probs: np.ndarray | None = None

    @property
    def native(self) -> _native.BatchEnv:
        """The native batch environment."""
        return self._batch

    def _classify(self, new_episode: np.ndarray) -> None:
        if self.classifier is not None and self.context == "model":
            x = dict(self._batch.classifier_inputs())
            # Which envs start an episode (all at reset; the autoreset ones after a step), so that a
            # classifier with a temporal history starts those afresh.
            x["reset"] = np.asarray(new_episode, bool).reshape(self.num_envs)
            self._probs = _probs_of(self.classifier, x, self.num_envs)

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Resets every env; ``seed`` (an int, or a list whose first entry is used) is the base seed."""
        if isinstance(seed, (list, tuple)):
            seed = seed[0] if seed else None
        if seed is not None:
            self._np_random, self._np_random_seed = gym.utils.seeding.np_random(int(seed))
        base = int(seed) if seed is not None else int(self.np_random.integers(0, 2**63 - 1))
        obs, info = self._batch.reset(base)
        self._classify(np.ones(self.num_envs, bool))
        return obs, info

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self._batch.step(np.asarray(actions, dtype=np.float64), probs=self._probs)
        info["_final_obs"] = info["reset"]
        self._classify(info["reset"])
        if self._probs is not None and self.context == "model":
            info["model_phase"] = np.argmax(self._probs, axis=1).astype(np.int64)
        return obs, reward, terminated, truncated, info

    @property
    def diverged_episodes(self) -> int:
        """Episodes that ended by a simulator divergence, over all envs."""
        return int(self._batch.diverged_episodes)

    def expert_actions(self) -> np.ndarray:
        """The scripted expert's actions for the current states, [N, 2]."""
        return self._batch.expert_actions()

    def render(self) -> tuple[np.ndarray, ...] | None:
        if self.render_mode != "rgb_array":
            return None
        return tuple(_gray_to_rgb(self._batch.render_frame(i)["pixels"]) for i in range(self.num_envs))


def make_env(env_id: str, **kwargs: Any) -> VlprEnv:
    """The single env of a registered id, without Gymnasium's wrappers (an unknown id: ``InvalidConfig``)."""
    kw = _defaults(env_id, kwargs)
    return VlprEnv(_ANATOMY_OF[env_id], **kw)


def make_vector_env(env_id: str, num_envs: int, **kwargs: Any) -> VlprVectorEnv:
    """The Rust-backed vector env of a registered id (an unknown id: ``InvalidConfig``)."""
    kw = _defaults(env_id, kwargs)
    return VlprVectorEnv(num_envs, _ANATOMY_OF[env_id], **kw)


def _id_kwargs(env_id: str) -> dict[str, Any]:
    if env_id in TIER_IDS:
        anatomy, difficulty = TIER_IDS[env_id]
        return {"randomize_anatomy": True, "difficulty": difficulty}
    return {}


def _defaults(env_id: str, kwargs: dict[str, Any]) -> dict[str, Any]:
    if env_id not in _ANATOMY_OF:
        raise _native.InvalidConfig(f"unknown env id {env_id!r} (expected one of {ENV_IDS})")
    kw = _id_kwargs(env_id) | dict(kwargs)
    if _ANATOMY_OF[env_id] == "mixed":
        kw.pop("randomize_anatomy", None)  # Mixed-v0 (and its tiers) always draw a randomised anatomy
    return kw


def _vector_entry(anatomy: str, extra: dict[str, Any]) -> Callable[..., VlprVectorEnv]:
    def make(num_envs: int = 1, **kwargs: Any) -> VlprVectorEnv:
        kwargs.setdefault("anatomy", anatomy)
        return VlprVectorEnv(num_envs, **(extra | kwargs))

    return make


def register_envs() -> None:
    """Registers every id of :data:`ENV_IDS` (idempotent)."""
    for env_id, anatomy in _ANATOMY_OF.items():
        if env_id in gym.registry:
            continue
        extra = _id_kwargs(env_id)
        gym.register(
            id=env_id,
            entry_point="vlpr_bridge.envs:VlprEnv",
            vector_entry_point=_vector_entry(anatomy, extra),
            kwargs={"anatomy": anatomy} | extra,
            disable_env_checker=False,
        )
