"""Evaluation: ``python -m vlpr_bridge.evaluate --policy runs/NAME/policy.safetensors|expert
--env vlpr/Coronary-v0 --trials 30 --seed 5000 --json``, or on any anatomy file or 3D Slicer folder:
``--anatomy PATH [--target NAME]`` (every trial on that anatomy; the target fixed, else drawn per
trial; `cargo run --release -p vlpr-sim --example anatomy -- inspect PATH` shows what the import did).

Trial k runs one episode with the simulator seed ``seed + k`` (held out from training, whose
episode seeds are hashed from the training seed). The last line printed is one JSON object:
``env``, ``policy``, ``trials``, ``successes``, ``success_rate``, ``steps_mean`` and ``steps_std``
(over successful episodes; null if none), ``contact_fraction`` (mean over episodes of the fraction
of steps with wall contact), ``peak_force_n`` (mean over episodes of the largest contact force) and
``peak_force_max_n`` (the largest over all trials), ``context`` and ``return_mean`` (mean episode
return under that context's reward: ``--context static|rule|oracle``, default static; the policy's
actions do not depend on it), ``obs`` (the observation mode the trials ran with: the policy file's
``obs_mode``, ``route`` for files older than the modes; ``--obs`` for the expert, default local).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from vlpr_bridge.envs import ENV_IDS, OBS_MODES, make_env

SCRIPTED = ("expert", "push")


def run(
    policy: str,
    env_id: str,
    trials: int,
    seed: int,
    context: str = "static",
    reward_config: str | None = None,
    anatomy: str | None = None,
    target: str | None = None,
    obs: str | None = None,
) -> dict[str, Any]:
    """Runs the trials; ``policy`` is a policy file, ``expert`` (the scripted expert) or ``push``
    (push straight: full advance, no rotation). A policy runs in its own observation mode; ``obs``
    must match it if given."""
    from vlpr_bridge import _native
    from vlpr_bridge.envs import DEFAULT_OBS

    kw: dict[str, Any] = {"reward_config": _native.RewardConfig.from_file(reward_config)} if reward_config else {}
    act: Any
    pol = None
    if policy in SCRIPTED:
        mode = obs or DEFAULT_OBS
    else:
        from vlpr_bridge.policy_io import load_policy

        pol, meta = load_policy(policy)
        mode = meta["obs_mode"]
        if obs is not None and obs != mode:
            raise _native.InvalidConfig(f"{policy} was trained with obs={mode!r}, not {obs!r}")
    if anatomy is not None:
        from vlpr_bridge.envs import VlprEnv

        env = VlprEnv(_native.load_anatomy(anatomy), obs=mode, context=context, target=target, **kw)
    else:
        env = make_env(env_id, obs=mode, context=context, **kw)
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
    for k in range(trials):
        obs, _ = env.reset(seed=seed + k)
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
        "trials": trials,
        "successes": n,
        "success_rate": n / trials if trials else 0.0,
        "steps_mean": float(np.mean(succ_steps)) if n else None,
        "steps_std": float(np.std(succ_steps)) if n else None,
        "contact_fraction": float(np.mean(contact_frac)) if trials else 0.0,
        "peak_force_n": float(np.mean(peaks)) if trials else 0.0,
        "peak_force_max_n": float(np.max(peaks)) if trials else 0.0,
        "context": context,
        "obs": mode,
        "return_mean": float(np.mean(returns)) if trials else 0.0,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m vlpr_bridge.evaluate")
    p.add_argument("--policy", required=True, help="a policy.safetensors file, 'expert' (scripted expert) or 'push' (push straight)")
    p.add_argument("--env", choices=ENV_IDS, default="vlpr/Coronary-v0")
    p.add_argument("--trials", type=int, default=30)
    p.add_argument("--seed", type=int, default=5000)
    p.add_argument("--context", choices=["static", "rule", "oracle"], default="static", help="reward reported as return_mean")
    p.add_argument("--reward-config", default=None, help="reward TOML for return_mean (default: the shipped one)")
    p.add_argument("--anatomy", default=None, help="an anatomy .json file or a 3D Slicer folder (instead of --env)")
    p.add_argument("--target", default=None, help="with --anatomy: the target name (default: one drawn per trial)")
    p.add_argument("--obs", choices=OBS_MODES, default=None, help="observation mode (default: the policy's own; local for the scripted ones)")
    p.add_argument("--json", action="store_true", help="print only the JSON line")
    a = p.parse_args(argv)
    if a.target is not None and a.anatomy is None:
        p.error("--target needs --anatomy")
    r = run(a.policy, a.env, a.trials, a.seed, a.context, a.reward_config, a.anatomy, a.target, a.obs)
    if not a.json:
        sm = "n/a" if r["steps_mean"] is None else f"{r['steps_mean']:.1f} ± {r['steps_std']:.1f}"
        print(f"{a.anatomy or a.env} {a.policy}: {r['successes']}/{r['trials']} success, steps {sm}, contact {r['contact_fraction']:.2f}, peak force {r['peak_force_n']:.3f} N")
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
