"""Per-pixel SNR of the wire's line response, plain and averaged along the line over 2k+1 px
(session 15, issue 12: the harder look). One rendered frame per anatomy and look, 30 expert steps.

    PYTHONPATH=py/vlpr_bridge/python .venv/bin/python docs/session15/line_snr.py
"""
import json

import numpy as np

from vlpr_bridge._native import Env, RenderConfig

LOOKS = {"default": None,
         "hard": {"noise_sigma": 9.0, "vessel_contrast": 0.2, "wire_contrast": 0.4, "blur_radius_px": 2, "distractor_count": 8},
         "gap": {"noise_sigma": 5.0, "vessel_contrast": 0.3, "distractor_count": 6}}


def shift(a, dx, dy):
    return np.roll(np.roll(a, dy, 0), dx, 1)


def response(img, d, k):
    dd = max(1, round(d / np.sqrt(2)))
    best = np.zeros_like(img)
    for (px, py), (ux, uy) in [((d, 0), (0, 1)), ((0, d), (1, 0)), ((dd, dd), (1, -1)), ((dd, -dd), (1, 1))]:
        a = sum(shift(img, -t * ux, -t * uy) for t in range(-k, k + 1)) / (2 * k + 1)
        b = np.minimum(shift(a, -px, -py), shift(a, px, py))
        best = np.maximum(best, np.where(b > a, 1 - a / np.maximum(b, 1e-6), 0))
    return best


def dilate(m, n):
    for _ in range(n):
        m = m | np.roll(m, 1, 0) | np.roll(m, -1, 0) | np.roll(m, 1, 1) | np.roll(m, -1, 1)
    return m


for anatomy in ["carotid", "renal", "coronary"]:
    for name, look in LOOKS.items():
        rc = RenderConfig.from_json(json.dumps(look)) if look else None
        env = Env(anatomy, target=0, render_config=rc) if rc else Env(anatomy, target=0)
        env.reset(seed=3)
        for _ in range(30):
            env.step(env.expert_action())
        f = env.render_frame()
        img, wire = f["pixels"].astype(np.float64), f["mask"] > 0
        bg = ~dilate(wire, 6)
        row = {"anatomy": anatomy, "look": name}
        for k in [0, 2, 3, 5]:
            r = response(img, 4 if name == "hard" else 3, k)
            row[f"snr_k{k}"] = round(float((np.median(r[wire]) - r[bg].mean()) / r[bg].std()), 2)
        print(json.dumps(row))
