"""How far the classifier's inputs carry what the oracle's retraction rules read (docs/RESULTS.md, session 11),
on every step of a seed's held-out Table II episodes: the progress and insertion recovered from s_geo's
remaining path and s_pose's inserted length (the kinematic cues, clipped to ±5 mm) against the simulator's progress_delta_mm and
inserted_delta_mm, and the wall gap under a threshold against the simulator's tip contact.
    PYTHONPATH=py/vlpr_bridge/python python docs/session11/contact_proxy.py [SEED]   (default 1618)"""
import json
import sys

import numpy as np

sys.path.insert(0, "docs/session11")
sys.path.insert(0, "docs/analysis")
from probe_kin import K, held_out  # noqa: E402
from vlpr_bridge.classifier import compact  # noqa: E402

seed = int(sys.argv[1]) if len(sys.argv) > 1 else 1618
f, infos = held_out(seed)
h = compact.dataset_history(f["episode"], f["step"], compact.vec_of(f.arrays), K)
kin = compact.kinematic_features(h, compact.default_kinematics())
P = np.array([i["progress_delta_mm"] for i in infos])
I = np.array([i["inserted_delta_mm"] for i in infos])
C = np.array([bool(i["tip_contact"]) for i in infos])
gap = compact.wall_gap_mm(h)[:, 0]
later = f["step"] > 0
inside = later & (np.abs(P) < 5)  # the cue is clipped to ±5 mm (a projection jump on the path)
out = {"seed": seed, "steps": int(P.size), "steps_progress_beyond_5mm": int((later & ~inside).sum()),
       "progress_abs_error_max_mm": float(np.abs(kin[inside, 0] - P[inside]).max()),
       "insertion_abs_error_max_mm": float(np.abs(kin[later, K] - I[later]).max()),
       "contact_agreement": {str(th): round(float(((gap < th) == C).mean()), 4) for th in (0.3, 0.45, 0.6, 0.8, 1.0)}}
print(json.dumps(out))
