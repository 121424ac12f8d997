"""A Stable-Baselines3 ``VecEnv`` over the Rust-backed :class:`~vlpr_bridge.envs.VlprVectorEnv`.

SB3 expects autoreset in the same step with the last observation in
``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]`` for truncations; both
are given, plus ``infos[i]["is_success"]`` (read by SB3's success-rate logging).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from vlpr_bridge.envs import VlprVectorEnv


class VlprSB3VecEnv(VecEnv):
    """Adapts a :class:`VlprVectorEnv` to SB3's ``VecEnv`` interface."""

    def __init__(self, venv: VlprVectorEnv) -> None:
        self.venv = venv
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: np.ndarray | None = None
        self._base_seed: int | None = None

    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        self._base_seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def reset(self) -> VecEnvObs:
        seed = self._base_seed
        if seed is None and self._seeds and self._seeds[0] is not None:
            seed = int(self._seeds[0])
        obs, _ = self.venv.reset(seed=seed)
        self._base_seed = None
        self._reset_seeds()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait without step_async")
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = []
        for i in range(self.num_envs):
            d: dict[str, Any] = {"is_success": bool(info["success"][i]), "TimeLimit.truncated": bool(truncated[i] and not terminated[i])}
            if info["reset"][i]:
                d["terminal_observation"] = info["final_obs"][i].copy()
            infos.append(d)
        return obs, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any) -> list[Any]:
        return [getattr(self.venv, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render()
        return list(frames) if frames is not None else [None] * self.num_envs
