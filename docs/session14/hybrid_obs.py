"""Which part of the perceived tip state costs a policy its success? (issue 13 diagnostic)

Runs a policy in the env with ``state="perception"`` on a reference anatomy, every target, the
given episode seeds, and feeds it the observation of a hybrid tip state: the perceived estimate
with some of its parts replaced by the simulator's own (`Perception.observation_for`).

Swaps: ``none`` (perception state, as deployed), ``all`` (ground-truth tip state), ``depth`` (the
tip's coordinate along the camera's view), ``inplane`` (its two image-plane coordinates),
``tip_dir``, ``bend_dir``, and ``+``-joined sets of them (``depth+tip_dir``).

    python docs/session14/hybrid_obs.py --policy P --anatomy renal --seeds 7 8 --swap none all depth

Prints one JSON line per episode and a summary line per swap, with the perceived tip's median 3D
error and its depth and in-plane parts.
"""
from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np

from vlpr_bridge import _native
from vlpr_bridge.envs import VlprEnv
from vlpr_bridge.policy_io import load_policy

PARTS = ("depth", "inplane", "tip_dir", "bend_dir")


class _Truth:
    """Wraps the native env: keeps the simulator's tip state of the last step or reset."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.info = inner, {}

    def __getattr__(self, k: str) -> Any:
        return getattr(self.inner, k)

    def reset(self, *a: Any, **k: Any) -> Any:
        r = self.inner.reset(*a, **k)
        self.info = r[1]
        return r

    def step(self, *a: Any, **k: Any) -> Any:
        r = self.inner.step(*a, **k)
        self.info = r[4]
        return r


class _Env(VlprEnv):
    """The env with the perceived directions of the last frame kept (``_last_dirs``), and the
    registration config of ``REGISTRATION_TOML`` (None: the default)."""

    registration_toml: str | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = super().reset(seed=seed, options=options)
        if self.registration_toml is not None:
            a, t = self._env.anatomy, self._env.target
            self._perception = _native.Perception(a, t, render_config=self._render_config,
                                                  registration_toml=self.registration_toml)
            obs = self._perceive(info, (0.0, 0.0))
        return obs, info

    def _perceive(self, info: dict[str, Any], last_action: tuple[float, float]) -> np.ndarray:
        assert self._perception is not None
        frame = self._env.render_frame()["pixels"]
        out = self._perception.process(frame, inserted_mm=float(info["inserted_mm"]), rotation_deg=self._rotation_deg,
                                       last_action=last_action, obs=self.obs_mode)
        info["perception"] = {k: out[k] for k in ("confidence", "tip_mm")}
        self._last_dirs = (np.asarray(out["tip_dir"], float), np.asarray(out["bend_dir"], float))
        return np.asarray(out["obs"], dtype=np.float32)


def episode(pol: Any, mode: str, anatomy: str, target: int, seed: int, swap: set[str], rc: Any,
            randomize: bool = False, sc: Any = None) -> dict[str, Any]:
    env = _Env(anatomy, obs=mode, state="perception", target=target, render_config=rc, randomize_anatomy=randomize,
               sim_config=sc)
    truth = _Truth(env.native)
    env._env = truth  # type: ignore[assignment]
    obs, info = env.reset(seed=seed)
    steps, err3, errd, erri, errb, errt, errm = 0, [], [], [], [], [], []
    last = (0.0, 0.0)
    while True:
        if swap:
            perc = env._perception
            assert perc is not None
            view = np.asarray(perc.view_dir)
            p, t = info["perception"], truth.info
            ptip, ttip = np.asarray(p["tip_mm"], float), np.asarray(t["tip_mm"], float)
            e = ttip - ptip
            tip = ptip.copy()
            if "depth" in swap:
                tip += view * (e @ view)
            if "inplane" in swap:
                tip += e - view * (e @ view)
            pdir, pbend = env._last_dirs
            tdir = np.asarray(t["tip_dir"], float) if "tip_dir" in swap else pdir
            tbend = np.asarray(t["bend_dir"], float) if "bend_dir" in swap else pbend
            obs = perc.observation_for(tip, tdir, tbend, inserted_mm=float(t["inserted_mm"]), last_action=last, obs=mode)
        a = np.asarray(pol.act(np.asarray(obs, np.float32)), np.float32).reshape(-1)
        last = (float(np.clip(a[0], -1, 1)), float(np.clip(a[1], -1, 1)))
        obs, _r, term, trunc, info = env.step(a)
        steps += 1
        p, t = info["perception"], truth.info
        e = np.asarray(t["tip_mm"], float) - np.asarray(p["tip_mm"], float)
        view = np.asarray(env._perception.view_dir)  # type: ignore[union-attr]
        err3.append(float(np.linalg.norm(e)))
        errd.append(float(abs(e @ view)))
        erri.append(float(np.linalg.norm(e - view * (e @ view))))
        td, pd_ = np.asarray(t["tip_dir"], float), env._last_dirs[0]
        errt.append(float(np.degrees(np.arccos(np.clip(td @ pd_ / np.linalg.norm(pd_), -1, 1)))))
        # the bend's roll about the true tip direction: both bends projected off it
        tb = np.asarray(t["bend_dir"], float)
        pb = env._last_dirs[1] - td * (env._last_dirs[1] @ td)
        tb = tb - td * (tb @ td)
        if np.linalg.norm(pb) > 1e-6 and np.linalg.norm(tb) > 1e-6:
            errb.append(float(np.degrees(np.arccos(np.clip(pb @ tb / np.linalg.norm(pb) / np.linalg.norm(tb), -1, 1)))))
            # the true bend mirrored through the image plane (the depth sign one view cannot see)
            mb = np.asarray(t["bend_dir"], float)
            mb = mb - 2 * view * (mb @ view)
            mb = mb - td * (mb @ td)
            if np.linalg.norm(mb) > 1e-6:
                errm.append(float(np.degrees(np.arccos(np.clip(pb @ mb / np.linalg.norm(pb) / np.linalg.norm(mb), -1, 1)))))
        if term or trunc:
            break
    return {"target": target, "seed": seed, "success": bool(info.get("success", False)), "steps": steps,
            "end": str(info.get("end")), "err3d_mm_median": float(np.median(err3)),
            "err_depth_mm_median": float(np.median(errd)), "err_inplane_mm_median": float(np.median(erri)),
            "tip_dir_err_deg_median": float(np.median(errt)), "bend_roll_err_deg_median": float(np.median(errb)),
            "bend_roll_err_deg_p90": float(np.percentile(errb, 90)),
            "mirrored_share": float(np.mean(np.asarray(errm[:len(errb)]) < np.asarray(errb[:len(errm)]))) if errm else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", required=True)
    ap.add_argument("--anatomy", required=True)
    ap.add_argument("--seeds", type=int, nargs="+", required=True)
    ap.add_argument("--targets", type=int, nargs="*", help="target indices (default: all)")
    ap.add_argument("--swap", nargs="+", default=["none", "all"])
    ap.add_argument("--render-config")
    ap.add_argument("--sim-config", help="a sim.toml for the simulated world (e.g. a straighter wire tip)")
    ap.add_argument("--registration-toml", help="a RegistrationConfig TOML file for the perception's lift")
    ap.add_argument("--randomize", action="store_true", help="randomised anatomies of the kind (one per seed)")
    a = ap.parse_args()
    if a.registration_toml:
        with open(a.registration_toml) as f:
            _Env.registration_toml = f.read()
    pol, meta = load_policy(a.policy)
    mode = meta["obs_mode"]
    rc = _native.RenderConfig.from_file(a.render_config) if a.render_config else None
    sc = _native.SimConfig.from_file(a.sim_config) if a.sim_config else None
    targets = a.targets if a.targets else list(range(_n_targets(a.anatomy)))
    for spec in a.swap:
        swap = set() if spec == "none" else set(PARTS) if spec == "all" else set(spec.split("+"))
        if not swap <= set(PARTS):
            raise SystemExit(f"unknown swap {spec!r} (parts: {PARTS}, or none / all)")
        rows = []
        for ti in targets:
            for s in a.seeds:
                r = {"swap": spec, **episode(pol, mode, a.anatomy, ti, s, swap, rc, a.randomize, sc)}
                rows.append(r)
                print(json.dumps(r), flush=True)
        print(json.dumps({"summary": spec, "anatomy": a.anatomy, "successes": sum(r["success"] for r in rows),
                          "trials": len(rows), "steps_mean": float(np.mean([r["steps"] for r in rows if r["success"]] or [np.nan])),
                          "err3d_mm_median": float(np.median([r["err3d_mm_median"] for r in rows])),
                          "err_depth_mm_median": float(np.median([r["err_depth_mm_median"] for r in rows])),
                          "bend_roll_err_deg_median": float(np.median([r["bend_roll_err_deg_median"] for r in rows])),
                          "tip_dir_err_deg_median": float(np.median([r["tip_dir_err_deg_median"] for r in rows]))}), flush=True)


def _n_targets(anatomy: str) -> int:
    env = VlprEnv(anatomy)
    env.reset(seed=0)
    a = env.native.anatomy
    assert a is not None
    return len(a.target_names)


if __name__ == "__main__":
    main()
