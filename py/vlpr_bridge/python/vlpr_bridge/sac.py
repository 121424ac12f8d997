"""Soft Actor-Critic (Haarnoja et al. 2018) with success-biased replay, in torch.

The paper's hyper-parameters are the defaults of :class:`SACConfig`: γ 0.99, Adam lr 3e-4, batch
256, buffer 1e6, Polyak τ 0.005, automatic entropy temperature with target −dim A, two hidden layers
of 256 (ReLU) for the actor and for each of the two Q networks (clipped double Q).

Success-biased replay (:class:`SuccessReplayBuffer`): a fraction ``p_succ`` of every batch is drawn
from transitions of episodes that ended in success (the rest uniformly from the whole buffer); a
transition joins the success pool when its episode ends successfully. Until a success exists the
whole batch is uniform.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


@dataclass
class SACConfig:
    gamma: float = 0.99
    lr: float = 3e-4
    batch_size: int = 256
    buffer_size: int = 1_000_000
    tau: float = 0.005
    hidden: int = 256
    success_replay: float = 0.3
    learning_starts: int = 5000
    updates_per_step: float = 1.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def mlp(inp: int, out: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, out))


class Actor(nn.Module):
    """Squashed Gaussian policy; the deterministic action is tanh(mean)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int) -> None:
        super().__init__()
        self.trunk = nn.Sequential(nn.Linear(obs_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU())
        self.mean = nn.Linear(hidden, act_dim)
        self.log_std = nn.Linear(hidden, act_dim)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.trunk(obs)
        return self.mean(h), torch.clamp(self.log_std(h), LOG_STD_MIN, LOG_STD_MAX)

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self(obs)
        std = log_std.exp()
        u = mean + std * torch.randn_like(mean)
        a = torch.tanh(u)
        logp = (-0.5 * ((u - mean) / std) ** 2 - log_std - 0.5 * np.log(2 * np.pi)).sum(-1)
        logp = logp - (2 * (np.log(2) - u - F.softplus(-2 * u))).sum(-1)
        return a, logp

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self(obs)[0])

    def export_linears(self) -> list[nn.Linear]:
        return [self.trunk[0], self.trunk[2], self.mean]  # type: ignore[list-item]


class SuccessReplayBuffer:
    """FIFO replay of (o, a, r, o', terminated) with a pool of successful-episode transitions."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, num_envs: int, seed: int = 0) -> None:
        self.capacity = int(capacity)
        self.obs = np.zeros((self.capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((self.capacity, obs_dim), np.float32)
        self.act = np.zeros((self.capacity, act_dim), np.float32)
        self.rew = np.zeros(self.capacity, np.float32)
        self.done = np.zeros(self.capacity, np.float32)
        self.added = 0  # total transitions ever added (global counter)
        self.success_ids = np.zeros(0, np.int64)  # global counters of successful transitions, ascending
        self._n_success = 0
        self._pending: list[list[int]] = [[] for _ in range(num_envs)]
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return min(self.added, self.capacity)

    def add(self, obs: np.ndarray, act: np.ndarray, rew: np.ndarray, next_obs: np.ndarray, terminated: np.ndarray) -> None:
        n = len(obs)
        ids = self.added + np.arange(n)
        slot = ids % self.capacity
        self.obs[slot], self.act[slot], self.rew[slot] = obs, act, rew
        self.next_obs[slot], self.done[slot] = next_obs, terminated
        for i in range(n):
            self._pending[i].append(int(ids[i]))
        self.added += n

    def end_episode(self, env: int, success: bool) -> None:
        ids = self._pending[env]
        self._pending[env] = []
        if success and ids:
            need = self._n_success + len(ids)
            if need > len(self.success_ids):
                grown = np.zeros(max(need, 2 * len(self.success_ids), 1024), np.int64)
                grown[: self._n_success] = self.success_ids[: self._n_success]
                self.success_ids = grown
            self.success_ids[self._n_success : need] = ids
            self._n_success = need
            self.success_ids[: self._n_success].sort()

    def valid_success(self) -> np.ndarray:
        s = self.success_ids[: self._n_success]
        lo = np.searchsorted(s, self.added - self.capacity, side="left")
        return s[lo:]

    def sample(self, batch: int, p_succ: float) -> dict[str, np.ndarray]:
        succ = self.valid_success()
        k = int(round(p_succ * batch)) if len(succ) else 0
        uni = self.rng.integers(0, len(self), batch - k)  # every stored slot is valid
        idx = np.concatenate([uni, succ[self.rng.integers(0, len(succ), k)] % self.capacity]) if k else uni
        return {"obs": self.obs[idx], "act": self.act[idx], "rew": self.rew[idx], "next_obs": self.next_obs[idx], "done": self.done[idx]}

    def state_dict(self) -> dict[str, Any]:
        n = len(self)
        return {
            "obs": self.obs[:n], "next_obs": self.next_obs[:n], "act": self.act[:n], "rew": self.rew[:n], "done": self.done[:n],
            "added": self.added, "success_ids": self.success_ids[: self._n_success], "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, s: dict[str, Any]) -> None:
        n = len(s["obs"])
        self.obs[:n], self.next_obs[:n], self.act[:n], self.rew[:n], self.done[:n] = s["obs"], s["next_obs"], s["act"], s["rew"], s["done"]
        self.added = int(s["added"])
        ids = np.asarray(s["success_ids"], np.int64)
        self.success_ids, self._n_success = ids.copy(), len(ids)
        self.rng.bit_generator.state = s["rng"]


class SAC:
    """The agent: actor, two Q networks with targets, temperature."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: SACConfig, device: str = "cpu") -> None:
        self.cfg = cfg
        self.device = torch.device(device)
        self.actor = Actor(obs_dim, act_dim, cfg.hidden).to(self.device)
        self.q1 = mlp(obs_dim + act_dim, 1, cfg.hidden).to(self.device)
        self.q2 = mlp(obs_dim + act_dim, 1, cfg.hidden).to(self.device)
        self.q1_t = mlp(obs_dim + act_dim, 1, cfg.hidden).to(self.device)
        self.q2_t = mlp(obs_dim + act_dim, 1, cfg.hidden).to(self.device)
        self.q1_t.load_state_dict(self.q1.state_dict())
        self.q2_t.load_state_dict(self.q2.state_dict())
        self.log_alpha = torch.zeros(1, requires_grad=True, device=self.device)
        self.target_entropy = -float(act_dim)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.q_opt = torch.optim.Adam(list(self.q1.parameters()) + list(self.q2.parameters()), lr=cfg.lr)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.lr)
        self.updates = 0

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        o = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        a = self.actor.deterministic(o) if deterministic else self.actor.sample(o)[0]
        return a.cpu().numpy()

    def update(self, b: dict[str, np.ndarray]) -> dict[str, float]:
        t = {k: torch.as_tensor(v, device=self.device) for k, v in b.items()}
        o, a, r, o2, d = t["obs"], t["act"], t["rew"], t["next_obs"], t["done"]
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            a2, logp2 = self.actor.sample(o2)
            oa2 = torch.cat([o2, a2], -1)
            q_t = torch.min(self.q1_t(oa2), self.q2_t(oa2)).squeeze(-1) - alpha * logp2
            y = r + self.cfg.gamma * (1.0 - d) * q_t
        oa = torch.cat([o, a], -1)
        q1, q2 = self.q1(oa).squeeze(-1), self.q2(oa).squeeze(-1)
        q_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)
        self.q_opt.zero_grad(set_to_none=True)
        q_loss.backward()
        self.q_opt.step()
        for p in (*self.q1.parameters(), *self.q2.parameters()):
            p.requires_grad_(False)
        pa, logp = self.actor.sample(o)
        opa = torch.cat([o, pa], -1)
        actor_loss = (alpha * logp - torch.min(self.q1(opa), self.q2(opa)).squeeze(-1)).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        for p in (*self.q1.parameters(), *self.q2.parameters()):
            p.requires_grad_(True)
        alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_opt.step()
        with torch.no_grad():
            for net, tgt in ((self.q1, self.q1_t), (self.q2, self.q2_t)):
                for p, pt in zip(net.parameters(), tgt.parameters()):
                    pt.mul_(1.0 - self.cfg.tau).add_(p, alpha=self.cfg.tau)
        self.updates += 1
        return {"q_loss": q_loss.item(), "actor_loss": actor_loss.item(), "alpha": alpha.item(), "q_mean": q1.mean().item()}

    def state_dict(self) -> dict[str, Any]:
        return {
            "actor": self.actor.state_dict(), "q1": self.q1.state_dict(), "q2": self.q2.state_dict(),
            "q1_t": self.q1_t.state_dict(), "q2_t": self.q2_t.state_dict(), "log_alpha": self.log_alpha.detach().clone(),
            "actor_opt": self.actor_opt.state_dict(), "q_opt": self.q_opt.state_dict(), "alpha_opt": self.alpha_opt.state_dict(),
            "updates": self.updates,
        }

    def load_state_dict(self, s: dict[str, Any]) -> None:
        for k in ("actor", "q1", "q2", "q1_t", "q2_t"):
            getattr(self, k).load_state_dict(s[k])
        with torch.no_grad():
            self.log_alpha.copy_(s["log_alpha"])
        for k in ("actor_opt", "q_opt", "alpha_opt"):
            getattr(self, k).load_state_dict(s[k])
        self.updates = int(s["updates"])
