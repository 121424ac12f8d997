"""Do the classifier's s_geo distances agree with the step info the oracle labels from?

    .venv/bin/python docs/analysis/projection_check.py [--episodes 40 --seed 7]

Runs the noisy scripted expert (σ 0.3) for up to 150 steps per episode and counts the states where
s_geo's next-bifurcation (/10 mm), since-bifurcation (/5 mm) or remaining-path (/15 mm, checked
below 75 mm, where every committed clamp leaves it alone) entry differs from the step info's
distance by more than 0.05 mm. Before commit 0b8e007 the observation projected the tip onto the path
again and such states occurred; since then the count is 0 (and crates/sim/tests/episodes.rs
`s_geo_distances_are_the_step_infos` checks it). Last line: JSON with the counts.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from vlpr_bridge import _native, dataset


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--seed", type=int, default=7)
    a = p.parse_args()
    env = _native.Env(kinds=list(dataset.KINDS))
    states = 0
    bad = {"next_bifurcation": 0, "since_bifurcation": 0, "remaining": 0}
    any_bad = 0
    for ep in range(a.episodes):
        rng = np.random.default_rng(ep)
        _, info = env.reset(dataset.episode_seed(a.seed, ep))
        for _ in range(150):
            g = env.classifier_inputs()["s_geo"]
            nb, sb, rem = info["next_bifurcation_mm"], info["since_bifurcation_mm"], info["remaining_mm"]
            wrong = {"next_bifurcation": nb is not None and nb < 30 and abs(g[2] * 10 - nb) > 0.05,
                     "since_bifurcation": sb is not None and sb < 15 and abs(g[3] * 5 - sb) > 0.05,
                     "remaining": rem < 75 and abs(g[4] * 15 - rem) > 0.05}
            for k, v in wrong.items():
                bad[k] += int(v)
            any_bad += int(any(wrong.values()))
            states += 1
            act = np.clip(env.expert_action() + 0.3 * rng.normal(size=2), -1.0, 1.0)
            _, _, term, trunc, info = env.step(act)
            if term or trunc:
                break
    print(json.dumps({"states": states, "states_disagreeing": any_bad, "per_entry": bad}))


if __name__ == "__main__":
    main()
