"""Vessel-map cues for the procedural classifier, from the tip's position and direction and the anatomy only
(what a deployed loop has after the 3D lift), computed offline for recorded samples (docs/RESULTS.md, session 12):
- clearance: the least clearance of the tip and two points straight behind it (one and two distal segments
  along the tip direction) in the union of the anatomy's tubes, less the wire's radius, mm (< ~0.05: contact);
- off_path: the tip's clearance in the union of all tubes minus its clearance in the target path's tubes, mm
  (0 on the path; grows as the tip goes into a branch off it);
- overshoot: on a path branch, the tip's arc along it past the take-off of the next path branch, mm (clipped
  to [-10, 10]; -10 off the path or on the last path branch)."""
import json

import numpy as np

from vlpr_bridge import _native, dataset

WIRE_R = {"0.014": 0.1778, "0.035": 0.4445}
SEG = {"0.014": 2.0, "0.035": 3.0}  # sim.toml's distal segment_mm of each wire


class Map:
    def __init__(self, anatomy, target: int) -> None:
        d = json.loads(anatomy.to_json())
        names = [b["name"] for b in d["branches"]]
        a, b, ra, rb, br, arc = [], [], [], [], [], []
        for k, x in enumerate(d["branches"]):
            p = np.asarray(x["points_mm"], float)
            r = np.asarray(x["radii_mm"], float)
            s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
            a.append(p[:-1]); b.append(p[1:]); ra.append(r[:-1]); rb.append(r[1:]); br.append(np.full(len(p) - 1, k)); arc.append(s[:-1])
        self.a, self.b = np.concatenate(a), np.concatenate(b)
        self.ra, self.rb = np.concatenate(ra), np.concatenate(rb)
        self.branch, self.arc0 = np.concatenate(br), np.concatenate(arc)
        self.ab = self.b - self.a
        self.len = np.linalg.norm(self.ab, axis=1)
        self.L2 = np.maximum(self.len ** 2, 1e-12)
        tb = names.index(d["targets"][target]["branch"])
        lineage = [tb]
        while d["branches"][lineage[-1]]["parent"] is not None:
            lineage.append(names.index(d["branches"][lineage[-1]]["parent"]))
        self.lineage = lineage[::-1]
        self.attach = {k: x["attach_arc_mm"] for k, x in enumerate(d["branches"])}
        self.on_path = np.isin(self.branch, self.lineage)
        self.insertion = np.asarray(d["insertion"]["point_mm"], float)
        self.wr, self.seg = WIRE_R[d["wire"]], SEG[d["wire"]]

    def _clear(self, x: np.ndarray):
        """[M, S] clearance of points x [M, 3] to every segment, and the projection parameter."""
        s = np.clip(((x[:, None, :] - self.a[None]) * self.ab[None]).sum(2) / self.L2[None], 0, 1)
        c = self.a[None] + s[..., None] * self.ab[None]
        return self.ra[None] + s * (self.rb - self.ra)[None] - np.linalg.norm(x[:, None, :] - c, axis=2), s

    def cues(self, tip: np.ndarray, u: np.ndarray) -> np.ndarray:
        """[M, 3] (clearance, off_path, overshoot) of tips [M, 3] with unit directions [M, 3]."""
        m = len(tip)
        pts = np.concatenate([tip - k * self.seg * u for k in range(3)])
        cl, s = self._clear(pts)
        clearance = cl.max(1).reshape(3, m).min(0) - self.wr
        ct, st = cl[:m], s[:m]
        off = ct.max(1) - ct[:, self.on_path].max(1)
        host = ct.argmax(1)
        hb = self.branch[host]
        over = np.full(m, -10.0)
        for j in range(m):
            if hb[j] in self.lineage:
                k = self.lineage.index(hb[j])
                if k + 1 < len(self.lineage):
                    tip_arc = self.arc0[host[j]] + st[j, host[j]] * self.len[host[j]]
                    over[j] = np.clip(tip_arc - self.attach[self.lineage[k + 1]], -10, 10)
        return np.stack([clearance, off, over], 1).astype(np.float32)


def cues_of(episode_seed: np.ndarray, s_pose: np.ndarray) -> np.ndarray:
    """[N, 3] cues of recorded samples (one episode's samples contiguous)."""
    env = _native.Env(kinds=list(dataset.KINDS))
    out = np.empty((len(s_pose), 3), np.float32)
    start = 0
    while start < len(s_pose):
        es = int(episode_seed[start])
        end = start
        while end < len(s_pose) and int(episode_seed[end]) == es:
            end += 1
        env.reset(es)
        mp = Map(env.anatomy, env.target)
        tip = mp.insertion + 100.0 * s_pose[start:end, :3].astype(float)
        u = s_pose[start:end, 3:6].astype(float)
        u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-9)
        out[start:end] = mp.cues(tip, u)
        start = end
    return out
