"""Evaluation: ``python -m vlpr_bridge.evaluate --policy runs/NAME/policy.safetensors|expert
--env vlpr/Coronary-v0 --anatomies random|reference --trials 30 --seed 5000 --json``, or on any anatomy file or 3D Slicer folder:
``--anatomy PATH [--target NAME]`` (every trial on that anatomy; the target fixed, else drawn per
trial; `cargo run --release -p vlpr-sim --example anatomy -- inspect PATH` shows what the import did).

Trial k runs one episode with the simulator seed ``seed + k``. ``--anatomies random`` (the default)
draws each trial's anatomy from that seed (a randomised instance of the env's kind; ``vlpr/Mixed-v0``
also draws the kind), and checks, before running, that none of these anatomies is one the policy was
trained on: the training run's episode seeds are rebuilt from its ``config.json`` (seed, number of
envs, steps) and their anatomy draws compared (kind and generator seed); a run that cannot be
rebuilt (no config, ``--resume``) is refused. A policy trained on a single-kind id saw only that
kind's reference anatomy, which is no generator draw. ``--anatomies reference`` evaluates on the
kind's fixed reference instance (for the coronary policies: their training anatomy; held out are
then only the insertion jitter, the initial rotation and the target draw).

The last line printed is one JSON object: ``env``, ``policy``, ``anatomies``, ``trials``,
``successes``, ``success_rate``, ``success_ci95`` (Wilson score interval), ``steps_mean`` and
``steps_std`` (over successful episodes; null if none), ``contact_fraction`` (mean over episodes of
the fraction of steps with wall contact), ``peak_force_n`` (mean over episodes of the largest contact
force) and ``peak_force_max_n`` (the largest over all trials), ``diverged`` (episodes that ended by
a simulator divergence; counted as failures), ``ends`` (end reasons), ``context`` and
``return_mean`` (mean episode return under that context's reward: ``--context static|rule|oracle``,
default static; the policy's actions do not depend on it), ``obs`` (the observation mode the trials
ran with: the policy file's ``obs_mode``, ``route`` for files older than the modes; ``--obs`` for the
scripted policies, default local). ``--policy`` is a policy file, ``expert`` (the scripted expert) or
``push`` (push straight: full advance, no rotation). The difficulty-tier ids
(``vlpr/*-easy|hard-v0``) always draw randomised anatomies, so they take ``--anatomies random`` only.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from vlpr_bridge import _native
from vlpr_bridge.envs import _ANATOMY_OF, DEFAULT_OBS, ENV_IDS, OBS_MODES, TIER_IDS, make_env

ANATOMIES = ("random", "reference")
SCRIPTED = ("expert", "push")


def wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval of k successes in n trials (95 % for the default z)."""
    if n <= 0:
        return (0.0, 1.0)
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def _kinds_of(env_id: str) -> list[str]:
    a = _ANATOMY_OF[env_id]
    return list(_native.ANATOMY_KINDS) if a == "mixed" else [a]


def training_anatomies(policy: str | Path) -> set[tuple[str, int]]:
    """The (kind, generator seed) of every randomised anatomy the policy's training run drew (empty
    for a run on a single-kind id, whose only anatomy is the reference). Raises ``InvalidConfig`` where
    the run cannot be rebuilt from its ``config.json``."""
    cfg_file = Path(policy).parent / "config.json"
    if not cfg_file.is_file():
        raise _native.InvalidConfig(f"{cfg_file}: no training config beside the policy, so held-out anatomies cannot be checked")
    raw = json.loads(cfg_file.read_text())
    cfg = raw.get("args", raw)  # typed config.json (args) or the older flat one of strings
    if str(cfg.get("resume", False)) not in ("False", "false", "0"):
        raise _native.InvalidConfig(f"{cfg_file}: a resumed run's episode seeds cannot be rebuilt")
    env_id = str(cfg["env"])
    randomized = _ANATOMY_OF.get(env_id) == "mixed" or env_id in TIER_IDS
    if not randomized and str(cfg.get("randomize_anatomy", False)) in ("False", "false", "0"):
        return set()
    seed, n, steps = int(cfg["seed"]), int(cfg["num_envs"]), int(cfg["steps"])
    # every env steps once per batch step, so it runs at most steps / n + 1 episodes
    seeds = _native.episode_seeds(seed, n, steps // n + 1)
    kinds, aseeds = _native.anatomy_draws(_kinds_of(env_id), seeds)
    return set(zip(kinds, aseeds))


def run(policy: str, env_id: str, trials: int, seed: int, context: str = "static", reward_config: str | None = None,
        anatomies: str = "random", state: str = "sim", render_config: str | None = None,
        anatomy: str | None = None, target: str | None = None, obs: str | None = None) -> dict[str, Any]:
    """Runs the trials; ``policy`` is a policy file, ``expert`` (the scripted expert) or ``push``
    (push straight: full advance, no rotation). A policy runs in its own observation mode; ``obs``
    must match it if given (the scripted ones run in ``obs``, default local)."""
    if anatomies not in ANATOMIES:
        raise _native.InvalidConfig(f"unknown --anatomies {anatomies!r} (expected one of {ANATOMIES})")
    if obs is not None and obs not in OBS_MODES:
        raise _native.InvalidConfig(f"unknown observation mode {obs!r} (expected one of {OBS_MODES})")
    pol = None
    if policy in SCRIPTED:
        mode = obs or DEFAULT_OBS
    else:
        from vlpr_bridge.policy_io import load_policy

        pol, meta = load_policy(policy)
        mode = meta["obs_mode"]
        if obs is not None and obs != mode:
            raise _native.InvalidConfig(f"{policy} was trained with obs={mode!r}, not {obs!r}")
    kw: dict[str, Any] = {"reward_config": _native.RewardConfig.from_file(reward_config)} if reward_config else {}
    if state != "sim":
        kw["state"] = state
    if render_config:
        kw["render_config"] = _native.RenderConfig.from_file(render_config)
    mixed = _ANATOMY_OF.get(env_id) == "mixed"
    if anatomies == "reference" and mixed:
        raise _native.InvalidConfig("vlpr/Mixed-v0 has no reference anatomy: evaluate a single-kind id with --anatomies reference")
    if anatomies == "reference" and anatomy is None and env_id in TIER_IDS:
        raise _native.InvalidConfig(f"{env_id} is a difficulty tier, which always draws randomised anatomies: use --anatomies random")
    eval_seeds = [seed + k for k in range(trials)]
    if anatomy is not None:
        # an anatomy file or Slicer folder: every trial runs on it (no held-out draw to check)
        from vlpr_bridge.envs import VlprEnv

        env = VlprEnv(_native.load_anatomy(anatomy), obs=mode, context=context, target=target, **kw)
    elif anatomies == "random":
        if not mixed and env_id not in TIER_IDS:
            kw["randomize_anatomy"] = True
        drawn = set(zip(*_native.anatomy_draws(_kinds_of(env_id), eval_seeds)))
        if policy not in SCRIPTED:
            overlap = drawn & training_anatomies(policy)
            if overlap:
                raise _native.InvalidConfig(f"{len(overlap)} evaluation anatomies were drawn in training: {sorted(overlap)[:4]}")
    if anatomy is None:
        env = make_env(env_id, obs=mode, context=context, **kw)
    act: Any
    if policy == "expert":
        act = lambda _obs: env.expert_action()  # noqa: E731
    elif policy == "push":
        act = lambda _obs: np.array([1.0, 0.0], np.float32)  # noqa: E731
    else:
        assert pol is not None
        act = pol.act
    succ_steps: list[int] = []
    contact_frac: list[float] = []
    peaks: list[float] = []
    returns: list[float] = []
    ends: dict[str, int] = {}
    for k in range(trials):
        obs, _ = env.reset(seed=eval_seeds[k])
        steps = contacts = 0
        peak = ret = 0.0
        while True:
            obs, r, term, trunc, info = env.step(act(obs))
            ret += float(r)
            steps += 1
            contacts += int(info["contact"])
            peak = max(peak, float(info["max_contact_force_n"]))
            if term or trunc:
                break
        ends[str(info["end"])] = ends.get(str(info["end"]), 0) + 1
        if info["success"]:
            succ_steps.append(steps)
        contact_frac.append(contacts / steps)
        peaks.append(peak)
        returns.append(ret)
    n = len(succ_steps)
    extra = {"anatomy": anatomy, "target": target} if anatomy is not None else {}
    return {
        **extra,
        "env": env_id if anatomy is None else "anatomy",
        "policy": policy,
        "anatomies": anatomies,
        "trials": trials,
        "successes": n,
        "success_rate": n / trials if trials else 0.0,
        "success_ci95": list(wilson(n, trials)),
        "steps_mean": float(np.mean(succ_steps)) if n else None,
        "steps_std": float(np.std(succ_steps)) if n else None,
        "contact_fraction": float(np.mean(contact_frac)) if trials else 0.0,
        "peak_force_n": float(np.mean(peaks)) if trials else 0.0,
        "peak_force_max_n": float(np.max(peaks)) if trials else 0.0,
        "diverged": ends.get("diverged", 0),
        "ends": ends,
        "context": context,
        "obs": mode,
        "return_mean": float(np.mean(returns)) if trials else 0.0,
        "state": state,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m vlpr_bridge.evaluate")
    p.add_argument("--policy", required=True, help="a policy.safetensors file, 'expert' (scripted expert) or 'push' (push straight)")
    p.add_argument("--env", choices=ENV_IDS, default="vlpr/Coronary-v0")
    p.add_argument("--anatomies", choices=ANATOMIES, default="random",
                   help="random: a held-out randomised anatomy per trial (checked against the training run); reference: the fixed one")
    p.add_argument("--trials", type=int, default=30)
    p.add_argument("--seed", type=int, default=5000)
    p.add_argument("--context", choices=["static", "rule", "oracle"], default="static", help="reward reported as return_mean")
    p.add_argument("--reward-config", default=None, help="reward TOML for return_mean (default: the shipped one)")
    p.add_argument("--state", choices=["sim", "perception"], default="sim", help="observation from the simulator's tip, or from perception on the rendered frame")
    p.add_argument("--render-config", default=None, help="render TOML (the frames perception sees)")
    p.add_argument("--anatomy", default=None, help="an anatomy .json file or a 3D Slicer folder (instead of --env)")
    p.add_argument("--target", default=None, help="with --anatomy: the target name (default: one drawn per trial)")
    p.add_argument("--obs", choices=OBS_MODES, default=None, help="observation mode (default: the policy's own; local for the scripted ones)")
    p.add_argument("--json", action="store_true", help="print only the JSON line")
    a = p.parse_args(argv)
    if a.target is not None and a.anatomy is None:
        p.error("--target needs --anatomy")
    r = run(a.policy, a.env, a.trials, a.seed, a.context, a.reward_config, a.anatomies, a.state, a.render_config, a.anatomy, a.target, a.obs)
    if not a.json:
        sm = "n/a" if r["steps_mean"] is None else f"{r['steps_mean']:.1f} ± {r['steps_std']:.1f}"
        lo, hi = r["success_ci95"]
        print(f"{a.anatomy or a.env} {a.policy} ({'file' if a.anatomy else a.anatomies} anatomies): {r['successes']}/{r['trials']} success (95% CI {lo:.2f}-{hi:.2f}), "
              f"{r['diverged']} diverged, steps {sm}, contact {r['contact_fraction']:.2f}, peak force {r['peak_force_n']:.3f} N")
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
