"""Training: ``python -m vlpr_bridge.train --algo sac|td3|ddpg|ppo --context static|rule|oracle|model
--success-replay 0.3 --env vlpr/Mixed-v0 --steps N --seed S --out runs/NAME``.

SAC is ours (:mod:`vlpr_bridge.sac`, the paper's hyper-parameters, success-biased replay); TD3, DDPG
and PPO are Stable-Baselines3's on the :class:`~vlpr_bridge.sb3.VlprSB3VecEnv` adapter. Every run
writes under ``--out``: TensorBoard scalars (``tb/``), ``progress.csv`` (one row per finished
episode batch: env steps, mean return and success rate of the last 100 episodes), ``config.json``,
checkpoints (SAC: ``checkpoint-{step}.pt`` and ``buffer-{step}.npz`` written as one pair under
``checkpoint.json``; SB3: ``checkpoint_sb3.zip``; every ``--checkpoint-every`` env steps and at the end;
``--resume`` continues from them and refuses arguments that differ from the run's ``config.json``),
``config.json`` (typed arguments, git commit, package version, reward and sim TOML) and at the end ``policy.safetensors``
(:mod:`vlpr_bridge.policy_io`). ``--context model`` needs ``--classifier module:attr`` (a callable,
or a class instantiated without arguments, mapping a batch o_t to p(g | o_t) [N, 4]).
"""

from __future__ import annotations

import argparse
import collections
import csv
import importlib
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

import vlpr_bridge
from vlpr_bridge import policy_io
from vlpr_bridge.atomic import atomic_path, atomic_write_text
from vlpr_bridge.envs import CONTEXTS, DEFAULT_OBS, ENV_IDS, OBS_MODES, layout_version, make_vector_env, obs_dim


def load_classifier(spec: str | None) -> Any:
    if spec is None:
        return None
    mod, _, attr = spec.partition(":")
    obj = getattr(importlib.import_module(mod), attr)
    return obj() if isinstance(obj, type) else obj


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m vlpr_bridge.train", description=__doc__.split("\n\n")[0])
    p.add_argument("--algo", choices=["sac", "td3", "ddpg", "ppo"], default="sac")
    p.add_argument("--context", choices=CONTEXTS, default="oracle")
    p.add_argument("--classifier", default=None, help="module:attr of the phase classifier for --context model")
    p.add_argument("--success-replay", type=float, default=0.3, help="p_succ: fraction of each SAC batch from successful episodes")
    p.add_argument("--env", choices=ENV_IDS, default="vlpr/Mixed-v0")
    p.add_argument("--obs", choices=OBS_MODES, default=DEFAULT_OBS, help="observation mode (local: the paper's state; route: the ablation)")
    p.add_argument("--steps", type=int, default=300_000, help="total env steps")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--learning-starts", type=int, default=5000)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--buffer-size", type=int, default=1_000_000)
    p.add_argument("--updates-per-step", type=float, default=1.0, help="SAC gradient updates per env step")
    p.add_argument("--checkpoint-every", type=int, default=50_000)
    p.add_argument("--no-buffer-checkpoint", action="store_true", help="do not save the replay buffer with SAC checkpoints")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--reward-config", type=Path, default=None, help="reward TOML (default: the shipped crates/reward/reward.toml)")
    p.add_argument("--torch-threads", type=int, default=1)
    p.add_argument("--no-progress", action="store_true")
    return p.parse_args(argv)


def _reward_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    if args.reward_config is None:
        return {}
    return {"reward_config": vlpr_bridge.RewardConfig.from_file(args.reward_config)}


class Log:
    """Episode statistics, TensorBoard and progress.csv."""

    def __init__(self, out: Path, resume: bool) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self.tb = SummaryWriter(str(out / "tb"))
        self.returns: collections.deque[float] = collections.deque(maxlen=100)
        self.successes: collections.deque[float] = collections.deque(maxlen=100)
        self.lengths: collections.deque[float] = collections.deque(maxlen=100)
        path = out / "progress.csv"
        new = not (resume and path.exists())
        self.csv_file = path.open("w" if new else "a", newline="")
        self.csv = csv.writer(self.csv_file)
        if new:
            self.csv.writerow(["env_steps", "episodes", "return_mean", "success_rate", "length_mean", "wall_s"])
        self.episodes = 0
        self.diverged = 0
        self.t0 = time.time()

    def episode(self, ret: float, success: bool, length: int) -> None:
        self.returns.append(ret)
        self.successes.append(float(success))
        self.lengths.append(float(length))
        self.episodes += 1

    def flush(self, step: int, extra: dict[str, float] | None = None) -> None:
        if self.returns:
            r, s, ln = float(np.mean(self.returns)), float(np.mean(self.successes)), float(np.mean(self.lengths))
            self.tb.add_scalar("charts/episode_return", r, step)
            self.tb.add_scalar("charts/success_rate", s, step)
            self.tb.add_scalar("charts/episode_length", ln, step)
            self.csv.writerow([step, self.episodes, f"{r:.4f}", f"{s:.4f}", f"{ln:.2f}", f"{time.time() - self.t0:.1f}"])
            self.csv_file.flush()
        self.tb.add_scalar("charts/diverged_episodes", self.diverged, step)
        for k, v in (extra or {}).items():
            self.tb.add_scalar(k, v, step)

    def close(self) -> None:
        self.tb.close()
        self.csv_file.close()


CHECKPOINT_POINTER = "checkpoint.json"


def write_checkpoint_pair(out: Path, step: int, save_agent: Any, buffer: dict[str, np.ndarray] | None) -> None:
    """Writes the SAC checkpoint and its replay buffer as one pair: ``checkpoint-{step}.pt`` and
    ``buffer-{step}.npz`` (each atomically), then ``checkpoint.json`` naming both (atomically, last),
    then removes the previous pair. A writer killed at any point leaves ``checkpoint.json`` naming a
    complete pair, the old one or the new one."""
    ck, bf = f"checkpoint-{step}.pt", (f"buffer-{step}.npz" if buffer is not None else None)
    with atomic_path(out / ck) as tmp:
        save_agent(tmp)
    if bf is not None and buffer is not None:
        with atomic_path(out / bf, suffix=".npz") as tmp:
            np.savez(tmp, **buffer)
    old = read_checkpoint_pointer(out)
    atomic_write_text(out / CHECKPOINT_POINTER, json.dumps({"step": step, "checkpoint": ck, "buffer": bf}))
    if old is not None:
        for k in ("checkpoint", "buffer"):
            if old.get(k) and old[k] not in (ck, bf):
                (out / old[k]).unlink(missing_ok=True)


def read_checkpoint_pointer(out: Path) -> dict[str, Any] | None:
    """The pair ``checkpoint.json`` names (None where there is none)."""
    f = out / CHECKPOINT_POINTER
    if not f.is_file():
        return None
    d = json.loads(f.read_text())
    return d if isinstance(d, dict) else None


def train_sac(args: argparse.Namespace, classifier: Any) -> Path:
    from tqdm import tqdm

    from vlpr_bridge.sac import SAC, SACConfig, SuccessReplayBuffer

    out: Path = args.out
    venv = make_vector_env(args.env, args.num_envs, obs=args.obs, context=args.context, classifier=classifier, **_reward_kwargs(args))
    cfg = SACConfig(batch_size=args.batch_size, buffer_size=args.buffer_size, success_replay=args.success_replay,
                    learning_starts=args.learning_starts, updates_per_step=args.updates_per_step)
    dim = obs_dim(args.obs)
    agent = SAC(dim, 2, cfg)
    buf = SuccessReplayBuffer(cfg.buffer_size, dim, 2, args.num_envs, seed=args.seed)
    step = 0
    rng = np.random.default_rng(args.seed)
    latest = read_checkpoint_pointer(out) if args.resume else None
    if latest is not None:
        s = torch.load(out / latest["checkpoint"], weights_only=False)
        agent.load_state_dict(s["agent"])
        step = int(s["step"])
        rng.bit_generator.state = s["rng"]
        torch.set_rng_state(s["torch_rng"])
        if latest.get("buffer"):
            buf.load_state_dict(dict(np.load(out / latest["buffer"], allow_pickle=True)) | {"rng": s["buffer_rng"]})
    log = Log(out, args.resume)
    obs, _ = venv.reset(seed=args.seed + step)
    ep_ret = np.zeros(args.num_envs)
    ep_len = np.zeros(args.num_envs, np.int64)
    debt = 0.0
    last: dict[str, float] = {}
    # --context model: how often the classifier's argmax matches the oracle label (envs that did not
    # just reset, whose info["oracle"] is the classified state's), since the last log flush
    agree = np.zeros(2, np.int64)
    next_ckpt = (step // args.checkpoint_every + 1) * args.checkpoint_every
    t_start, step0, upd0 = time.time(), step, agent.updates
    bar = tqdm(total=args.steps, initial=step, disable=args.no_progress, unit="step", dynamic_ncols=True)

    def perf() -> dict[str, float]:
        """Throughput since the start, and the classifier's agreement since the last call."""
        el = max(time.time() - t_start, 1e-9)
        d = {"perf/env_steps_per_s": (step - step0) / el, "perf/updates_per_s": (agent.updates - upd0) / el}
        if agree[1]:
            d["context/model_oracle_agreement"] = agree[0] / agree[1]
            agree[:] = 0
        return d

    def save() -> None:
        state = {"agent": agent.state_dict(), "step": step, "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
                 "buffer_rng": buf.rng.bit_generator.state}
        buffer = None if args.no_buffer_checkpoint else {k: v for k, v in buf.state_dict().items() if k != "rng"}
        write_checkpoint_pair(out, step, lambda p: torch.save(state, p), buffer)

    while step < args.steps:
        if step < cfg.learning_starts:
            act = rng.uniform(-1.0, 1.0, (args.num_envs, 2)).astype(np.float32)
        else:
            act = agent.act(obs)
        nobs, rew, term, trunc, info = venv.step(act)
        done_mask = info["reset"]
        for i in np.flatnonzero(info["diverged"]):
            log.diverged += 1
            print(f"env {int(i)} diverged at env step {step}: episode truncated and reset", file=sys.stderr)
        real_next = nobs.copy()
        real_next[done_mask] = info["final_obs"][done_mask]
        buf.add(obs, act, rew, real_next, term.astype(np.float32))
        if "model_phase" in info:
            keep = ~done_mask
            agree += (int((info["model_phase"][keep] == info["oracle"][keep]).sum()), int(keep.sum()))
        ep_ret += rew
        ep_len += 1
        for i in np.flatnonzero(done_mask):
            buf.end_episode(int(i), bool(info["success"][i]))
            log.episode(float(ep_ret[i]), bool(info["success"][i]), int(ep_len[i]))
            ep_ret[i], ep_len[i] = 0.0, 0
        obs = nobs
        step += args.num_envs
        bar.update(args.num_envs)
        if step >= cfg.learning_starts and len(buf) >= cfg.batch_size:
            debt += args.num_envs * cfg.updates_per_step
            while debt >= 1.0:
                last = agent.update(buf.sample(cfg.batch_size, cfg.success_replay))
                debt -= 1.0
        if done_mask.any() and log.episodes % 20 < done_mask.sum():
            log.flush(step, {f"losses/{k}": v for k, v in last.items()} | perf())
            if log.successes:
                bar.set_postfix(ret=f"{np.mean(log.returns):.1f}", succ=f"{np.mean(log.successes):.2f}")
        if step >= next_ckpt:
            save()
            next_ckpt += args.checkpoint_every
    bar.close()
    save()
    log.flush(step, perf())
    log.close()
    el = max(time.time() - t_start, 1e-9)
    atomic_write_text(out / "throughput.json", json.dumps({"env_steps": step - step0, "updates": agent.updates - upd0, "wall_s": el,
                                                           "env_steps_per_s": (step - step0) / el,
                                                           "updates_per_s": (agent.updates - upd0) / el, "diverged_episodes": log.diverged}))
    return policy_io.export_policy(out / "policy.safetensors", agent.actor.export_linears(), activation="relu", output="tanh",
                                   algo="sac", env_id=args.env, context=args.context, steps=step, obs=args.obs,
                                   extra={"success_replay": str(args.success_replay), "seed": str(args.seed)})


def train_sb3(args: argparse.Namespace, classifier: Any) -> Path:
    from stable_baselines3 import DDPG, PPO, TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import VecMonitor
    from tqdm import tqdm

    from vlpr_bridge.sb3 import VlprSB3VecEnv

    out: Path = args.out
    vec = make_vector_env(args.env, args.num_envs, obs=args.obs, context=args.context, classifier=classifier, **_reward_kwargs(args))
    venv = VecMonitor(VlprSB3VecEnv(vec), info_keywords=("is_success",))
    venv.seed(args.seed)
    ckpt = out / "checkpoint_sb3.zip"
    classes = {"td3": TD3, "ddpg": DDPG, "ppo": PPO}
    cls = classes[args.algo]
    log = Log(out, args.resume)

    class Progress(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.bar = tqdm(total=args.steps, disable=args.no_progress, unit="step", dynamic_ncols=True)
            self.next_ckpt = args.checkpoint_every

        def _on_training_start(self) -> None:
            self.bar.n = self.model.num_timesteps
            self.next_ckpt = (self.model.num_timesteps // args.checkpoint_every + 1) * args.checkpoint_every

        def _on_step(self) -> bool:
            self.bar.update(self.model.num_timesteps - self.bar.n)
            for info in self.locals.get("infos", []):
                ep = info.get("episode")
                if ep is not None:
                    log.episode(float(ep["r"]), bool(info.get("is_success", False)), int(ep["l"]))
                    if log.episodes % 20 == 0:
                        log.flush(self.model.num_timesteps)
            if self.model.num_timesteps >= self.next_ckpt:
                with atomic_path(ckpt, suffix=".zip") as tmp:
                    self.model.save(tmp)
                self.next_ckpt += args.checkpoint_every
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    if args.resume and ckpt.exists():
        model = cls.load(ckpt, env=venv)
        if args.algo != "ppo" and (out / "replay_buffer.pkl").exists():
            model.load_replay_buffer(out / "replay_buffer.pkl")  # type: ignore[union-attr]
    else:
        kw: dict[str, Any] = {"seed": args.seed, "verbose": 0, "tensorboard_log": str(out / "tb"), "device": "cpu"}
        if args.algo in ("td3", "ddpg"):
            kw |= {"learning_starts": args.learning_starts, "batch_size": args.batch_size, "buffer_size": args.buffer_size,
                   "gamma": 0.99, "learning_rate": 3e-4, "tau": 0.005,
                   "action_noise": NormalActionNoise(np.zeros(2), 0.1 * np.ones(2)), "policy_kwargs": {"net_arch": [256, 256]}}
        else:
            kw |= {"n_steps": max(16, min(2048, args.steps // args.num_envs)), "batch_size": 64, "gamma": 0.99, "learning_rate": 3e-4}
        model = cls("MlpPolicy", venv, **kw)
    t0 = time.time()
    # SB3 adds num_timesteps to total_timesteps when it does not reset them: ask for what remains.
    remaining = max(0, args.steps - model.num_timesteps) if args.resume else args.steps
    model.learn(total_timesteps=remaining, callback=Progress(), reset_num_timesteps=not args.resume)
    with atomic_path(ckpt, suffix=".zip") as tmp:
        model.save(tmp)
    if args.algo != "ppo":
        with atomic_path(out / "replay_buffer.pkl", suffix=".pkl") as tmp:
            model.save_replay_buffer(tmp)  # type: ignore[union-attr]
    log.flush(model.num_timesteps)
    log.close()
    atomic_write_text(out / "throughput.json", json.dumps({"env_steps": model.num_timesteps, "wall_s": time.time() - t0,
                                                           "diverged_episodes": vec.diverged_episodes}))
    if args.algo == "ppo":
        pol = model.policy
        linears = policy_io.linears_of(pol.mlp_extractor.policy_net) + [pol.action_net]  # type: ignore[attr-defined,operator]
        activation, output = "tanh", "clip"
    else:
        linears = policy_io.linears_of(model.policy.actor.mu)  # type: ignore[union-attr]
        activation, output = "relu", "tanh"
    return policy_io.export_policy(out / "policy.safetensors", linears, activation=activation, output=output, algo=args.algo,
                                   env_id=args.env, context=args.context, steps=int(model.num_timesteps), obs=args.obs,
                                   extra={"seed": str(args.seed)})


# Arguments that may differ between a run and its --resume: those that do not change what is trained,
# and --steps, the total, which a resume may raise to train on.
RESUME_FREE = ("resume", "no_progress", "torch_threads", "checkpoint_every", "steps")


def run_config(args: argparse.Namespace) -> dict[str, Any]:
    """``config.json``: the arguments with their types (paths as strings, None as null), the git commit,
    the package version and the reward and sim TOML the run used."""
    import subprocess

    from vlpr_bridge import _native

    a = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    repo = Path(__file__).resolve().parents[4]
    try:
        commit = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                                check=False).stdout.strip() or None
        dirty = bool(subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                                    text=True, timeout=10, check=False).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        commit, dirty = None, None
    reward_toml = Path(args.reward_config).read_text() if args.reward_config else _native.DEFAULT_REWARD_TOML
    return {"args": a, "argv": sys.argv, "git_commit": commit, "git_dirty": dirty, "package_version": vlpr_bridge.__version__,
            "layout_version": layout_version(args.obs), "reward_toml": reward_toml,
            # the training env is built with the default SimConfig; its full JSON (the values of sim.toml)
            "sim_config": json.loads(_native.SimConfig().to_json())}


def check_resume(out: Path, args: argparse.Namespace) -> None:
    """Raises ``InvalidConfig`` where ``--resume`` is given arguments that differ from the run's."""
    f = out / "config.json"
    if not f.is_file():
        raise vlpr_bridge.InvalidConfig(f"--resume: {f} does not exist")
    old = json.loads(f.read_text()).get("args")
    if not isinstance(old, dict):
        raise vlpr_bridge.InvalidConfig(f"--resume: {f} has no typed 'args' (written by an older version)")
    new = run_config(args)["args"]
    diff = {k: (old.get(k), new.get(k)) for k in set(old) | set(new) if k not in RESUME_FREE and old.get(k) != new.get(k)}
    if diff:
        raise vlpr_bridge.InvalidConfig(f"--resume with arguments that differ from the checkpoint's run: {diff}")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(max(1, args.torch_threads))
    torch.manual_seed(args.seed)
    if args.context == "model" and args.classifier is None:
        print("--context model needs --classifier module:attr", file=sys.stderr)
        return 2
    classifier = load_classifier(args.classifier)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.resume:
        check_resume(args.out, args)
    else:
        atomic_write_text(args.out / "config.json", json.dumps(run_config(args), indent=2))
    t0 = time.time()
    path = train_sac(args, classifier) if args.algo == "sac" else train_sb3(args, classifier)
    print(json.dumps({"policy": str(path), "algo": args.algo, "context": args.context, "env": args.env, "steps": args.steps, "wall_s": round(time.time() - t0, 1)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
