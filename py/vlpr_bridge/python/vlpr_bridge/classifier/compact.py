"""The compact multimodal procedural classifier (the default backend).

A small CNN on the 64×64 tip crop I_t and an MLP on (s_pose, g_goal, s_geo), concatenated and fused
by one linear layer into z_t (``z_dim``), then ``p(g | o_t) = Softmax(W z_t + b)``. Saved as
``model.safetensors`` (the state dict) + ``config.json`` (architecture, phases, layout version, the
training data's episode seeds and metrics).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from vlpr_bridge import _native
from vlpr_bridge import layout as _layout
from vlpr_bridge.atomic import atomic_path, atomic_write_text

# The MLP's input is the classifier layout s_pose ‖ g_goal ‖ s_geo (vlpr_bridge.layout "classifier").
VEC_DIM = len(_layout.names(_layout.CLASSIFIER))
# s_geo's next-bifurcation, since-bifurcation and remaining entries within (s_pose, g_goal, s_geo)
EDGE_INDEX = _layout.indices(_layout.CLASSIFIER, ["geo_next_bif", "geo_since_bif", "geo_remaining"])
# s_geo's lumen radius and deviation ratio within (s_pose, g_goal, s_geo), for the wall gap
RADIUS_INDEX, DEVIATION_INDEX = _layout.indices(_layout.CLASSIFIER, ["geo_radius", "geo_deviation_ratio"])
# the vessel-map cues s_map (layout "classifier_map"): wall clearance, off-path depth, overshoot, mm
MAP_DIM = len(_layout.names(_layout.CLASSIFIER_MAP))
MAP_CLEARANCE, MAP_OFF_PATH, MAP_OVERSHOOT = _layout.indices(_layout.CLASSIFIER_MAP, ["map_clearance", "map_off_path", "map_overshoot"])
# the last action within s_pose (exactly (0, 0) at every episode start)
LAST_ACTION_INDEX = _layout.indices(_layout.ROUTE, ["last_a0", "last_a1"], block="s_pose")
PHASES = list(_native.PHASES)


@dataclass
class CompactConfig:
    crop_px: int = 64
    channels: tuple[int, int, int] = (16, 32, 32)
    vec_hidden: int = 64
    z_dim: int = 64
    n_classes: int = 4
    # k > 0: the MLP also sees the k previous steps' (s_pose, g_goal, s_geo) as differences
    # v_t - v_{t-1}, ..., v_{t-k+1} - v_{t-k} (zero before the episode start): stalls and buckling
    # are defined over steps, not by one frame.
    history: int = 0
    # The differences are multiplied by this before the MLP: per-step changes of the normalised
    # features are ~0.001-0.03 (a 0.2 mm stall threshold is 0.002 of remaining/100 mm), too small
    # for the first layer to resolve at unit scale.
    diff_scale: float = 1.0
    # True: the MLP input is standardised per entry, (x - mean) / std with the training set's mean and
    # std (std floored at 0.01), then clipped to ±10; mean and std are buffers saved with the weights.
    # The features differ in scale by three orders (a 0.2 mm stall is 0.05 after diff_scale, a
    # branch count change 6): unit steps let the first layer see every one.
    standardize: bool = False
    # True: the MLP also gets clip(20·(x − 1), −3, 3) of s_geo's three boundary distances x (next
    # bifurcation /10 mm, since the last /5 mm, remaining /15 mm): 1.0 is where the default oracle's
    # label changes, and this puts a unit step at ±0.75 mm around it (a 0.2 mm change is 0.27).
    edges: bool = False
    # False: the image-and-pose-only variant (Table II without s_geo, issue 15): the s_geo entries of
    # the MLP input, their differences and the edge features are zeroed after standardisation, so the
    # model sees only I_t and (s_pose, g_goal) and what the image carries shows in the accuracy.
    geo: bool = True
    # True: the MLP also gets the wall gap of every step of the history, clip(r·(1 − d), −3, 3) mm with
    # r the lumen radius and d the deviation ratio of s_geo: the distance from the tip to the wall of
    # the target path's lumen (the wire's radius, 0.18 or 0.45 mm, where it touches; negative outside).
    # Retraction's "stuck" is contact held over steps, and contact is this gap against the wire's radius:
    # a product of two inputs that the MLP otherwise has to form itself.
    gap: bool = False
    # The kinematic cues (:func:`kinematic_features`), or None: for each of the k steps of the history
    # the progress along the target path and the insertion (mm, both exact from s_geo's remaining path
    # and s_pose's inserted length), the wall gap of each of the k+1 steps, and the margins of the
    # oracle's retraction rules computed from them with the thresholds held here: buckling
    # min(Δins − buckle_insert_mm, buckle_advance_fraction·Δins − Δprog) and stalled contact
    # min(contact_gap_mm − gap, stall_progress_mm − Δprog) per step (> 0 where the rule holds), and the
    # count of consecutive stalled-contact steps, newest first. The thresholds default to the shipped
    # oracle's ([oracle] of crates/reward/reward.toml; the gap under which the tip counts as touching,
    # contact_gap_mm, is the classifier's own, the 0.035" wire's radius plus 0.15 mm). Superset of ``gap``.
    kinematics: dict[str, float] | None = None
    # The vessel-map cues (:func:`map_features`), or None: from s_map (the tip's wall clearance over its
    # distal three segments and its depth off the target path in the union of the anatomy's tubes, and
    # its arc past the next path take-off; features.rs ``map_cues``, computed from the tip pose and the
    # anatomy, so a deployed loop has them from the lifted tip) the clearance and off-path depth of each
    # of the k+1 steps, the overshoot of v_t, the stalled-contact margin min(contact_clearance_mm − c,
    # stall_progress_mm − Δprog) of each of the k steps, and the run of stalled-contact steps. They are
    # what the oracle's "stuck" and "wrong branch" read (the simulator's tip contact and host branch),
    # seen through the vessel map: the clearance agrees with the simulator's tip contact on 93–95% of
    # held-out steps, the off-path depth and overshoot with its wrong-branch flag on 98–99.6%
    # (docs/RESULTS.md, session 12), against 88% for the wall gap of ``gap``/``kinematics``.
    map_cues: dict[str, float] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["channels"] = list(self.channels)
        if self.geo:
            del d["geo"]  # the full model: configs written before the variant existed read the same
        if not self.gap:
            del d["gap"]  # likewise for the models trained before the gap features
        if self.kinematics is None:
            del d["kinematics"]
        if self.map_cues is None:
            del d["map_cues"]
        return d

    @staticmethod
    def from_json(d: Mapping[str, Any]) -> CompactConfig:
        d = dict(d)
        d["channels"] = tuple(d["channels"])
        return CompactConfig(**{k: d[k] for k in ("crop_px", "channels", "vec_hidden", "z_dim", "n_classes")},
                             history=int(d.get("history", 0)), diff_scale=float(d.get("diff_scale", 1.0)),
                             standardize=bool(d.get("standardize", False)), edges=bool(d.get("edges", False)),
                             geo=bool(d.get("geo", True)), gap=bool(d.get("gap", False)),
                             kinematics=({k: float(v) for k, v in d["kinematics"].items()} if d.get("kinematics") is not None else None),
                             map_cues=({k: float(v) for k, v in d["map_cues"].items()} if d.get("map_cues") is not None else None),
                             extra=d.get("extra", {}))

    def __post_init__(self) -> None:
        if self.kinematics is not None:
            if self.gap:
                raise _native.InvalidConfig("kinematics already holds the wall gaps: do not also set gap")
            missing = set(KIN_KEYS) - set(self.kinematics)
            if missing or self.history < 1:
                raise _native.InvalidConfig(f"kinematics needs history >= 1 and the thresholds {KIN_KEYS} (missing {sorted(missing)})")
        if self.map_cues is not None:
            missing = set(MAP_KEYS) - set(self.map_cues)
            if missing or self.history < 1:
                raise _native.InvalidConfig(f"map_cues needs history >= 1 and the thresholds {MAP_KEYS} (missing {sorted(missing)})")


class CompactNet(nn.Module):
    """forward(image uint8/float [N, S, S], vec float [N, 24·(1+history) (+3 with edges)]) → (logits [N, 4], z [N, z_dim])."""

    def __init__(self, cfg: CompactConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or CompactConfig()
        c1, c2, c3 = self.cfg.channels
        self.cnn = nn.Sequential(
            nn.Conv2d(1, c1, 5, stride=2, padding=2), nn.ReLU(),
            nn.Conv2d(c1, c2, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(c2, c3, 3, stride=2, padding=1), nn.ReLU(),
            nn.AdaptiveAvgPool2d(4), nn.Flatten(),
        )
        vin = input_dim(self.cfg.history, self.cfg.edges, self.cfg.gap, self.cfg.kinematics is not None, self.cfg.map_cues is not None)
        if self.cfg.standardize:
            self.register_buffer("vec_mean", torch.zeros(vin))
            self.register_buffer("vec_std", torch.ones(vin))
        if not self.cfg.geo:
            self.register_buffer("vec_mask", torch.as_tensor(geo_mask(self.cfg.history, self.cfg.edges, self.cfg.gap,
                                                                             self.cfg.kinematics is not None,
                                                                             self.cfg.map_cues is not None)))
        self.mlp = nn.Sequential(nn.Linear(vin, self.cfg.vec_hidden), nn.ReLU(),
                                 nn.Linear(self.cfg.vec_hidden, self.cfg.vec_hidden), nn.ReLU())
        self.fuse = nn.Sequential(nn.Linear(c3 * 16 + self.cfg.vec_hidden, self.cfg.z_dim), nn.ReLU())
        self.head = nn.Linear(self.cfg.z_dim, self.cfg.n_classes)

    def encode(self, image: torch.Tensor, vec: torch.Tensor) -> torch.Tensor:
        x = image.float().unsqueeze(1) * (1.0 / 255.0) - 0.5
        return self.encode_cnn(self.cnn(x), vec)

    def set_standardization(self, vec: torch.Tensor) -> None:
        """Sets the input mean and std (floored at 0.01) from MLP inputs ``vec`` [N, D]."""
        if not self.cfg.standardize:
            raise _native.InvalidConfig("set_standardization on a CompactNet built with standardize=False")
        v = vec.double()
        self.vec_mean.copy_(v.mean(dim=0).float())
        self.vec_std.copy_(v.std(dim=0).clamp_min(0.01).float())

    def encode_cnn(self, cnn: torch.Tensor, vec: torch.Tensor) -> torch.Tensor:
        """:meth:`encode` from the image branch's output ``cnn`` [N, c3·16] (a frozen CNN's, computed once)."""
        v = vec.float()
        if self.cfg.standardize:
            v = ((v - self.vec_mean) / self.vec_std).clamp(-10.0, 10.0)
        if not self.cfg.geo:
            v = v * self.vec_mask
        return self.fuse(torch.cat([cnn, self.mlp(v)], dim=-1))

    def forward(self, image: torch.Tensor, vec: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = self.encode(image, vec)
        return self.head(z), z


GEO_INDEX = [i for i, n in enumerate(_layout.names(_layout.CLASSIFIER)) if n in set(_layout.names(_layout.CLASSIFIER, "s_geo"))]


KIN_KEYS = ("stall_progress_mm", "buckle_insert_mm", "buckle_advance_fraction", "contact_gap_mm")
INSERTED_INDEX, REMAINING_INDEX = _layout.indices(_layout.CLASSIFIER, ["inserted", "geo_remaining"])


def default_kinematics() -> dict[str, float]:
    """The kinematic cues' thresholds: the shipped oracle's, and the classifier's contact gap (0.6 mm)."""
    import tomllib

    o = tomllib.loads(_native.DEFAULT_REWARD_TOML)["oracle"]
    return {"stall_progress_mm": float(o["stall_progress_mm"]), "buckle_insert_mm": float(o["buckle_insert_mm"]),
            "buckle_advance_fraction": float(o["buckle_advance_fraction"]), "contact_gap_mm": 0.6}


MAP_KEYS = ("contact_clearance_mm", "stall_progress_mm")


def default_map_cues() -> dict[str, float]:
    """The vessel-map cues' thresholds: the clearance under which the tip counts as touching (0.05 mm,
    where the clearance of the simulator's own distal nodes agrees best with its tip contact: the
    contact force ramps in over the wire's contact onset) and the shipped oracle's stall threshold."""
    import tomllib

    o = tomllib.loads(_native.DEFAULT_REWARD_TOML)["oracle"]
    return {"contact_clearance_mm": 0.05, "stall_progress_mm": float(o["stall_progress_mm"])}


def progress_mm(vecs: np.ndarray) -> np.ndarray:
    """[N, k+1, 24] → [N, k]: the progress along the target path of each of the k steps (newest first),
    mm, from s_geo's remaining path (exact, but for its clamp)."""
    rem = _layout.raw(_layout.CLASSIFIER, "geo_remaining", vecs[..., REMAINING_INDEX])
    return rem[:, 1:] - rem[:, :-1]


def map_dim(history: int) -> int:
    """Width of :func:`map_features` for a history of k steps: 2(k + 1) + 1 + k + 1."""
    return 2 * (history + 1) + 1 + history + 1


def map_features(vecs: np.ndarray, maps: np.ndarray, cues: Mapping[str, float]) -> np.ndarray:
    """([N, k+1, 24], s_map [N, k+1, 3]) → [N, map_dim(k)]: the wall clearances (clipped to ±3 mm) and
    off-path depths (clipped to [0, 5] mm) of the k+1 steps, the overshoot of v_t /10 mm, the
    stalled-contact margin of each of the k steps (clipped to ±3; > 0 where the tip touches by the
    vessel map and the progress stalls) and the run of stalled-contact steps ending at v_t."""
    if maps.shape[:2] != vecs.shape[:2] or maps.shape[2] != MAP_DIM:
        raise _native.InvalidInput(f"s_map history has shape {list(maps.shape)}, expected {[*vecs.shape[:2], MAP_DIM]}")
    prog = progress_mm(vecs)
    c = maps[..., MAP_CLEARANCE]
    stall = np.minimum(cues["contact_clearance_mm"] - c[:, :-1], cues["stall_progress_mm"] - prog)
    run = np.cumprod(stall > 0, axis=1).sum(axis=1, keepdims=True)
    return np.concatenate([np.clip(c, -3.0, 3.0), np.clip(maps[..., MAP_OFF_PATH], 0.0, 5.0), maps[:, :1, MAP_OVERSHOOT] / 10.0,
                           np.clip(stall, -3.0, 3.0), run], axis=-1).astype(np.float32)


def kin_dim(history: int) -> int:
    """Width of :func:`kinematic_features` for a history of k steps: 4k + (k + 1) + 1."""
    return 4 * history + (history + 1) + 1


def kinematic_features(vecs: np.ndarray, kin: Mapping[str, float]) -> np.ndarray:
    """[N, k+1, 24] → [N, 4k + (k+1) + 1]: per step (newest first) the progress along the target path
    and the insertion in mm (clipped to ±5), the k+1 wall gaps (:func:`wall_gap_mm`), the buckling and
    stalled-contact margins (clipped to ±3; > 0 where the oracle's rule would hold with these inputs)
    and the count of consecutive stalled-contact steps ending at v_t (see :class:`CompactConfig`)."""
    ins = _layout.raw(_layout.CLASSIFIER, "inserted", vecs[..., INSERTED_INDEX])
    prog = progress_mm(vecs)
    dins = ins[:, :-1] - ins[:, 1:]
    gap = wall_gap_mm(vecs)
    buck = np.minimum(dins - kin["buckle_insert_mm"], kin["buckle_advance_fraction"] * dins - prog)
    stall = np.minimum(kin["contact_gap_mm"] - gap[:, :-1], kin["stall_progress_mm"] - prog)
    run = np.cumprod(stall > 0, axis=1).sum(axis=1, keepdims=True)
    return np.concatenate([np.clip(prog, -5.0, 5.0), np.clip(dins, -5.0, 5.0), gap, np.clip(buck, -3.0, 3.0),
                           np.clip(stall, -3.0, 3.0), run], axis=-1).astype(np.float32)


def input_dim(history: int, edges: bool, gap: bool = False, kin: bool = False, maps: bool = False) -> int:
    """Width of the MLP input of :func:`history_features`."""
    return (VEC_DIM * (1 + history) + (len(EDGE_INDEX) if edges else 0) + ((1 + history) if gap else 0)
            + (kin_dim(history) if kin else 0) + (map_dim(history) if maps else 0))


def geo_mask(history: int, edges: bool, gap: bool = False, kin: bool = False, maps: bool = False) -> np.ndarray:
    """float32 mask over the MLP input of :func:`history_features`: 0 at every s_geo entry (of v_t and
    of each difference), at the edge features, the wall gaps and the kinematic cues (all made from s_geo,
    but for the insertion, which the differences of s_pose carry anyway), 1 elsewhere."""
    one = np.ones(VEC_DIM, np.float32)
    one[GEO_INDEX] = 0.0
    parts = [one] * (1 + history)
    if edges:
        parts.append(np.zeros(len(EDGE_INDEX), np.float32))
    if gap:
        parts.append(np.zeros(1 + history, np.float32))
    if kin:
        parts.append(np.zeros(kin_dim(history), np.float32))
    if maps:
        parts.append(np.zeros(map_dim(history), np.float32))
    return np.concatenate(parts)


def vec_of(o: Mapping[str, Any]) -> np.ndarray:
    """(s_pose, g_goal, s_geo) concatenated, float32 [N, 24]."""
    return np.concatenate([np.asarray(o["s_pose"], np.float32), np.asarray(o["g_goal"], np.float32),
                           np.asarray(o["s_geo"], np.float32)], axis=-1)


def wall_gap_mm(vecs: np.ndarray) -> np.ndarray:
    """clip(r·(1 − d), −3, 3) in mm of every step of [N, k+1, 24]: the lumen radius r and deviation
    ratio d of s_geo (un-scaled by the layout's own scales), so the tip's distance to the wall."""
    r = _layout.raw(_layout.CLASSIFIER, "geo_radius", vecs[..., RADIUS_INDEX])
    d = _layout.raw(_layout.CLASSIFIER, "geo_deviation_ratio", vecs[..., DEVIATION_INDEX])
    return np.clip(r * (1.0 - d), -3.0, 3.0)


def history_features(vecs: np.ndarray, history: int, diff_scale: float = 1.0, edges: bool = False,
                     gap: bool = False, kin: Mapping[str, float] | None = None, maps: np.ndarray | None = None,
                     map_cues: Mapping[str, float] | None = None) -> np.ndarray:
    """[N, k+1, 24] (v_t, v_{t-1}, ..., v_{t-k}) → [N, 24·(1+k) (+3) (+k+1) (+kin_dim(k))]: v_t, the k
    successive differences each multiplied by ``diff_scale``, with ``edges`` clip(20·(x − 1), −3, 3) of
    v_t's boundary distances (:data:`EDGE_INDEX`), with ``gap`` the wall gap of each of the k+1 steps
    (:func:`wall_gap_mm`), with ``kin`` (the thresholds) the kinematic cues (:func:`kinematic_features`),
    and with ``map_cues`` (the thresholds) the vessel-map cues of the s_map history ``maps`` [N, k+1, 3]
    (:func:`map_features`)."""
    parts = [vecs[:, 0]]
    parts += [(vecs[:, j] - vecs[:, j + 1]) * diff_scale for j in range(history)]
    if edges:
        parts.append(np.clip(20.0 * (vecs[:, 0, EDGE_INDEX] - 1.0), -3.0, 3.0))
    if gap:
        parts.append(wall_gap_mm(vecs))
    if kin is not None:
        parts.append(kinematic_features(vecs, kin))
    if map_cues is not None:
        if maps is None:
            raise _native.InvalidInput("this model reads the vessel-map cues: o_t needs 's_map' (and 'map_history' with 'history')")
        parts.append(map_features(vecs, maps, map_cues))
    return np.concatenate(parts, axis=-1).astype(np.float32)


def dataset_history(episode: np.ndarray, step: np.ndarray, vec: np.ndarray, history: int) -> np.ndarray:
    """[N, k+1, 24] of a recorded dataset (samples of one episode contiguous, in step order); before an
    episode's first step the first observation is repeated (differences 0, as at a reset)."""
    n = vec.shape[0]
    out = np.empty((n, history + 1, vec.shape[1]), np.float32)
    idx = np.arange(n)
    out[:, 0] = vec
    cur = idx.copy()
    for j in range(1, history + 1):
        prev = np.maximum(cur - 1, 0)
        same = (episode[prev] == episode[cur]) & (step[prev] == step[cur] - 1) & (cur > 0)
        cur = np.where(same, prev, cur)
        out[:, j] = vec[cur]
    return out


class CompactClassifier:
    """The callable the env's ``model`` context expects: batch o_t → p(g | o_t) float64 [N, 4].

    With ``history`` k > 0 the classifier is stateful when called without a ``"history"`` entry: it
    keeps the last k observations per batch row (the env's fixed env order) and starts a row afresh
    where ``o["reset"]`` is true or, without that entry, where the last action in s_pose is exactly
    (0, 0), which is how every episode starts. ``reset_state()`` forgets everything.
    """

    def __init__(self, net: CompactNet, meta: dict[str, Any] | None = None) -> None:
        self.net = net.eval()
        self.meta = meta or {}
        self.history = int(net.cfg.history)
        self._hist: np.ndarray | None = None

    def reset_state(self) -> None:
        self._hist = None

    def _vec_hist(self, o: Mapping[str, Any], n: int) -> np.ndarray:
        """[n, k+1, 24 (+3 with the vessel-map cues: s_map appended)] history of this batch."""
        v = vec_of(o).reshape(n, VEC_DIM)
        maps = self.net.cfg.map_cues is not None
        if maps:
            v = np.concatenate([v, np.asarray(o["s_map"], np.float32).reshape(n, MAP_DIM)], axis=1)
        if self.history == 0:
            return v[:, None]
        if "history" in o:
            h = np.asarray(o["history"], np.float32).reshape(n, self.history + 1, VEC_DIM)
            if maps:
                if "map_history" not in o:
                    raise _native.InvalidInput("o_t has 'history' but no 'map_history', which this model's vessel-map cues need")
                h = np.concatenate([h, np.asarray(o["map_history"], np.float32).reshape(n, self.history + 1, MAP_DIM)], axis=2)
            return h
        if "reset" in o:
            new = np.asarray(o["reset"], bool).reshape(n)
        else:
            new = np.all(np.asarray(o["s_pose"], np.float32).reshape(n, -1)[:, LAST_ACTION_INDEX] == 0.0, axis=1)
        if self._hist is None or self._hist.shape[0] != n:
            self._hist = np.repeat(v[:, None], self.history + 1, axis=1)
            new = np.ones(n, bool)
        h = np.concatenate([v[:, None], self._hist[:, :-1]], axis=1)
        h[new] = v[new][:, None]
        self._hist = h
        return h

    @torch.inference_mode()
    def logits(self, o: Mapping[str, Any]) -> torch.Tensor:
        img = torch.as_tensor(np.asarray(o["image"], np.uint8))
        if img.ndim == 2:
            img = img[None]
        n = img.shape[0]
        keys = ("s_pose", "g_goal", "s_geo") + (("s_map",) if self.net.cfg.map_cues is not None else ())
        missing = [k for k in keys if k not in o]
        if missing:
            raise _native.InvalidInput(f"o_t lacks {missing} (this model reads {list(keys)})")
        for k in keys:
            bad = ~np.isfinite(np.asarray(o[k], np.float32).reshape(n, -1)).all(axis=1)
            if bad.any():
                # before the history is touched: a rejected batch changes no state
                raise _native.InvalidInput(f"o_t[{k!r}] is not finite in batch rows {np.flatnonzero(bad).tolist()[:8]}")
        h = self._vec_hist(o, n)
        vec = torch.as_tensor(history_features(h[..., :VEC_DIM], self.history, self.net.cfg.diff_scale,
                                               self.net.cfg.edges, self.net.cfg.gap, self.net.cfg.kinematics,
                                               h[..., VEC_DIM:], self.net.cfg.map_cues))
        return self.net(img, vec)[0]

    def __call__(self, o: Mapping[str, Any]) -> np.ndarray:
        return torch.softmax(self.logits(o).double(), dim=-1).numpy()

    def save(self, out: str | Path, **meta: Any) -> Path:
        return save(self.net, out, **(self.meta | meta))


def save(net: CompactNet, out: str | Path, **meta: Any) -> Path:
    from safetensors.torch import save_file

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "model.safetensors") as tmp:
        save_file({k: v.detach().contiguous() for k, v in net.state_dict().items()}, str(tmp),
                  metadata={"format": "vlpr-phase-classifier", "backend": "compact"})
    cfg = {"backend": "compact", "format_version": 1, "phases": PHASES, "layout": _layout.CLASSIFIER,
           "layout_version": _layout.version(_layout.CLASSIFIER), "architecture": net.cfg.to_json(), **meta}
    if net.cfg.map_cues is not None:
        cfg["map_layout_version"] = _layout.version(_layout.CLASSIFIER_MAP)
    atomic_write_text(out / "config.json", json.dumps(cfg, indent=1, default=str) + "\n")
    return out


def load(path: str | Path) -> CompactClassifier:
    from safetensors.torch import load_file

    path = Path(path)
    cfg = json.loads((path / "config.json").read_text())
    if cfg.get("backend") != "compact":
        raise _native.InvalidConfig(f"{path}: backend {cfg.get('backend')!r} is not 'compact'")
    if cfg.get("phases") != PHASES:
        raise _native.InvalidConfig(f"{path}: phases {cfg.get('phases')} differ from {PHASES}")
    _layout.check(cfg.get("layout_version"), _layout.CLASSIFIER, path=path)
    arch = CompactConfig.from_json(cfg["architecture"])
    if arch.map_cues is not None:
        _layout.check(cfg.get("map_layout_version"), _layout.CLASSIFIER_MAP, path=path)
    net = CompactNet(arch)
    net.load_state_dict(load_file(str(path / "model.safetensors")))
    return CompactClassifier(net, cfg)
