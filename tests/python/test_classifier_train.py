"""Training options of the compact backend: the per-class sampling boost."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vlpr_bridge import dataset
from vlpr_bridge.classifier.__main__ import main
from vlpr_bridge.classifier.compact import CompactConfig
from vlpr_bridge.classifier.compact_train import train_compact
from vlpr_bridge.classifier.loss import LossWeights
from vlpr_bridge.classifier.training import TrainConfig


def test_class_boost_is_recorded_and_validated(tmp_path: Path) -> None:
    parts = list(dataset.record_episodes(range(6), seed=4, max_steps=20))
    ds = dataset.load(dataset.write(tmp_path / "d", parts, command="test"))
    cfg = TrainConfig(steps=3, batch_pairs=8, class_boost=(1.0, 1.0, 3.0, 1.0))
    summary = train_compact(ds, tmp_path / "m", cfg, LossWeights(), arch=CompactConfig(history=1, diff_scale=25.0), progress=False)
    assert summary["train_config"]["class_boost"] == (1.0, 1.0, 3.0, 1.0)
    arch = json.loads((tmp_path / "m" / "config.json").read_text())["architecture"]
    assert arch["diff_scale"] == 25.0 and arch["history"] == 1
    with pytest.raises(SystemExit, match="4 positive numbers"):
        main(["train", "--data", str(tmp_path / "d"), "--out", str(tmp_path / "m2"), "--class-boost", "1,1"])


def test_standardization_uses_the_training_inputs_and_survives_save_load(tmp_path: Path) -> None:
    import numpy as np
    import torch

    from vlpr_bridge.classifier import compact, load_classifier

    parts = list(dataset.record_episodes(range(4), seed=9, max_steps=25))
    ds = dataset.load(dataset.write(tmp_path / "d", parts, command="test"))
    arch = CompactConfig(history=2, diff_scale=25.0, standardize=True, edges=True, vec_hidden=32, z_dim=16)
    train_compact(ds, tmp_path / "m", TrainConfig(steps=2, batch_pairs=8), LossWeights(), arch=arch, progress=False)
    clf = load_classifier(tmp_path / "m")
    assert clf.net.cfg.standardize and clf.net.cfg.vec_hidden == 32
    hist = compact.dataset_history(ds["episode"], ds["step"], compact.vec_of(ds.arrays), 2)
    vec = compact.history_features(hist, 2, 25.0, edges=True).astype(np.float64)
    assert vec.shape[1] == 3 * compact.VEC_DIM + 3
    np.testing.assert_allclose(clf.net.vec_mean.numpy(), vec.mean(axis=0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(clf.net.vec_std.numpy(), np.maximum(vec.std(axis=0, ddof=1), 0.01), rtol=1e-4, atol=1e-6)
    # inputs far outside the training range are clipped, not passed on as huge activations
    x = torch.as_tensor(vec[:3] + 1e6, dtype=torch.float32)
    v = ((x - clf.net.vec_mean) / clf.net.vec_std).clamp(-10.0, 10.0)
    assert float(v.abs().max()) == 10.0
    d = ds.with_history(2)
    p1 = clf(d.inputs(np.arange(10)))
    p2 = load_classifier(tmp_path / "m")(d.inputs(np.arange(10)))
    np.testing.assert_allclose(p1, p2)
    with pytest.raises(Exception, match="standardize=False"):
        compact.CompactNet(CompactConfig()).set_standardization(torch.zeros(3, compact.VEC_DIM))


def test_edge_features_are_sharp_around_the_oracle_boundaries() -> None:
    import numpy as np

    from vlpr_bridge.classifier import compact

    v = np.zeros((4, 1, compact.VEC_DIM), np.float32)
    v[:, 0, compact.EDGE_INDEX[2]] = [0.5, 0.99, 1.01, 4.0]  # remaining /15 mm: 7.5, 14.85, 15.15, 60 mm
    e = compact.history_features(v, 0, edges=True)[:, -3:]
    np.testing.assert_allclose(e[:, 2], [-3.0, -0.2, 0.2, 3.0], atol=1e-5)
    np.testing.assert_allclose(compact.history_features(v, 0)[:, :compact.VEC_DIM], v[:, 0])


def test_train_defaults_are_the_shipped_recipe(tmp_path: Path) -> None:
    from vlpr_bridge.classifier import default_model_path

    parts = list(dataset.record_episodes(range(3), seed=6, max_steps=15))
    dataset.write(tmp_path / "d", parts, command="test")
    assert main(["train", "--data", str(tmp_path / "d"), "--out", str(tmp_path / "m"), "--steps", "2", "--no-progress"]) == 0
    mine = json.loads((tmp_path / "m" / "config.json").read_text())
    shipped = json.loads((default_model_path() / "config.json").read_text())
    assert mine["architecture"] == shipped["architecture"]
    keep = ("batch_pairs", "lr", "weight_decay", "class_boost", "balance", "val_fraction")
    assert {k: mine["training"]["train_config"][k] for k in keep} == {k: shipped["training"]["train_config"][k] for k in keep}
    assert shipped["training"]["train_config"]["steps"] == 12000


def test_image_and_pose_only_variant_ignores_s_geo(tmp_path: Path) -> None:
    import numpy as np

    from vlpr_bridge.classifier import compact, load_classifier

    mask = compact.geo_mask(2, True)
    assert mask.shape == (3 * compact.VEC_DIM + 3,)
    assert mask.sum() == 3 * (compact.VEC_DIM - len(compact.GEO_INDEX)) and len(compact.GEO_INDEX) == 8
    parts = list(dataset.record_episodes(range(4), seed=5, max_steps=25))
    ds = dataset.load(dataset.write(tmp_path / "d", parts, command="test"))
    main(["train", "--data", str(tmp_path / "d"), "--out", str(tmp_path / "m"), "--no-geo", "--steps", "2", "--batch-pairs", "8",
          "--history", "2", "--vec-hidden", "16", "--z-dim", "8", "--threads", "1", "--no-progress"])
    clf = load_classifier(tmp_path / "m")
    assert not clf.net.cfg.geo
    d = ds.with_history(2)
    x = d.inputs(np.arange(12))
    scrambled = dict(x)
    rng = np.random.default_rng(0)
    scrambled["s_geo"] = rng.normal(size=np.shape(x["s_geo"])).astype(np.float32) * 5
    hist = np.array(x["history"])  # (s_pose, g_goal, s_geo) of steps t..t-k: scramble s_geo in each
    hist[:, :, compact.GEO_INDEX] = rng.normal(size=hist[:, :, compact.GEO_INDEX].shape) * 5
    scrambled["history"] = hist.astype(np.float32)
    np.testing.assert_allclose(clf(x), clf(scrambled), rtol=1e-6)
    # the full model does see s_geo
    train_compact(ds, tmp_path / "full", TrainConfig(steps=2, batch_pairs=8), LossWeights(),
                  arch=CompactConfig(history=2, diff_scale=25.0, vec_hidden=16, z_dim=8), progress=False)
    full = load_classifier(tmp_path / "full")
    assert not np.allclose(full(x), full(scrambled))


def test_wall_gap_is_the_tips_distance_to_the_lumen_wall() -> None:
    import numpy as np

    from vlpr_bridge.classifier import compact

    v = np.zeros((3, 2, compact.VEC_DIM), np.float32)
    # s_geo stores the radius /5 mm and the deviation ratio as is: r = 2 mm at d = 0, 0.75, 1.5 (step t),
    # and r = 4 mm at d = 0.5 (step t-1)
    v[:, 0, compact.RADIUS_INDEX] = 0.4
    v[:, 0, compact.DEVIATION_INDEX] = [0.0, 0.75, 1.5]
    v[:, 1, compact.RADIUS_INDEX] = 0.8
    v[:, 1, compact.DEVIATION_INDEX] = 0.5
    np.testing.assert_allclose(compact.wall_gap_mm(v), [[2.0, 2.0], [0.5, 2.0], [-1.0, 2.0]], atol=1e-6)
    x = compact.history_features(v, 1, 25.0, edges=True, gap=True)
    assert x.shape == (3, compact.input_dim(1, True, True)) == (3, 2 * compact.VEC_DIM + 3 + 2)
    np.testing.assert_allclose(x[:, -2:], compact.wall_gap_mm(v), atol=1e-6)
    # without the option the input is what the models trained before it was added read
    np.testing.assert_array_equal(compact.history_features(v, 1, 25.0, edges=True), x[:, :-2])
    # the gap is made from s_geo, so the image-and-pose-only variant masks it too
    mask = compact.geo_mask(1, True, True)
    assert mask.shape == (x.shape[1],) and not mask[-2:].any()


def test_gap_option_round_trips_and_old_configs_read_without_it(tmp_path: Path) -> None:
    import numpy as np

    from vlpr_bridge.classifier import compact, load_classifier

    assert "gap" not in CompactConfig().to_json() and not CompactConfig.from_json(CompactConfig().to_json()).gap
    assert CompactConfig.from_json(CompactConfig(gap=True).to_json()).gap
    parts = list(dataset.record_episodes(range(3), seed=8, max_steps=20))
    ds = dataset.load(dataset.write(tmp_path / "d", parts, command="test"))
    arch = CompactConfig(history=2, diff_scale=25.0, standardize=True, edges=True, gap=True, vec_hidden=16, z_dim=8)
    train_compact(ds, tmp_path / "m", TrainConfig(steps=2, batch_pairs=8), LossWeights(), arch=arch, progress=False)
    clf = load_classifier(tmp_path / "m")
    assert clf.net.cfg.gap and clf.net.mlp[0].in_features == compact.input_dim(2, True, True)
    d = ds.with_history(2)
    x = d.inputs(np.arange(8))
    moved = dict(x)
    hist = np.array(x["history"])
    hist[:, :, compact.DEVIATION_INDEX] += 0.5  # nearer the wall: the gap moves, so the output does
    moved["history"] = hist.astype(np.float32)
    assert not np.allclose(clf(x), clf(moved))


def test_kinematic_cues_are_the_oracles_rules_on_the_classifiers_inputs() -> None:
    import numpy as np

    from vlpr_bridge import layout
    from vlpr_bridge.classifier import compact

    kin = compact.default_kinematics()
    assert kin["stall_progress_mm"] == 0.2 and kin["buckle_insert_mm"] == 0.5 and kin["buckle_advance_fraction"] == 0.25

    def stored(name: str, mm: np.ndarray) -> np.ndarray:
        return mm / layout.raw(layout.CLASSIFIER, name, 1.0)  # the layout's scales are divisions

    k = 3
    v = np.zeros((3, k + 1, compact.VEC_DIM), np.float32)
    v[:, :, compact.RADIUS_INDEX] = stored("geo_radius", np.full(k + 1, 2.0))
    t = np.arange(k + 1)[::-1]  # v_t first: step counts k, k-1, ..., 0
    # row 0: 1 mm inserted per step, the tip does not move (buckling); 2 mm from the wall
    v[0, :, compact.INSERTED_INDEX] = stored("inserted", 10.0 + 1.0 * t)
    v[0, :, compact.REMAINING_INDEX] = stored("geo_remaining", np.full(k + 1, 100.0))
    # row 1: 0.1 mm inserted per step, no progress, 0.3 mm from the wall (stuck for three steps)
    v[1, :, compact.INSERTED_INDEX] = stored("inserted", 10.0 + 0.1 * t)
    v[1, :, compact.REMAINING_INDEX] = stored("geo_remaining", np.full(k + 1, 100.0))
    v[1, :, compact.DEVIATION_INDEX] = 1.0 - 0.3 / 2.0
    # row 2: 1 mm inserted and 1 mm of progress per step, on the centreline (cruise)
    v[2, :, compact.INSERTED_INDEX] = stored("inserted", 10.0 + 1.0 * t)
    v[2, :, compact.REMAINING_INDEX] = stored("geo_remaining", 100.0 - 1.0 * t)
    f = compact.kinematic_features(v, kin)
    assert f.shape == (3, compact.kin_dim(k)) == (3, 4 * k + k + 2)
    prog, dins, gap = f[:, :k], f[:, k:2 * k], f[:, 2 * k:3 * k + 1]
    buck, stall, run = f[:, 3 * k + 1:4 * k + 1], f[:, 4 * k + 1:5 * k + 1], f[:, -1]
    np.testing.assert_allclose(prog, [[0, 0, 0], [0, 0, 0], [1, 1, 1]], atol=1e-4)
    np.testing.assert_allclose(dins, [[1, 1, 1], [0.1, 0.1, 0.1], [1, 1, 1]], atol=1e-4)
    np.testing.assert_allclose(gap, [[2] * 4, [0.3] * 4, [2] * 4], atol=1e-4)
    assert (buck[0] > 0).all() and (buck[1:] < 0).all()
    assert (stall[1] > 0).all() and (stall[[0, 2]] < 0).all()
    np.testing.assert_array_equal(run, [0, 3, 0])
    # the contact broken one step back: the run counts from v_t only
    v[1, 1, compact.DEVIATION_INDEX] = 0.0
    assert compact.kinematic_features(v, kin)[1, -1] == 1
    x = compact.history_features(v, k, 25.0, edges=True, kin=kin)
    assert x.shape == (3, compact.input_dim(k, True, False, True))
    np.testing.assert_array_equal(x[:, -compact.kin_dim(k):], compact.kinematic_features(v, kin))
    np.testing.assert_array_equal(compact.history_features(v, k, 25.0, edges=True), x[:, :-compact.kin_dim(k)])
    assert not compact.geo_mask(k, True, False, True)[-compact.kin_dim(k):].any()


def test_kinematic_progress_and_insertion_equal_the_simulators(tmp_path: Path) -> None:
    """The cues are exact: the progress and insertion of every recorded step, from the classifier's own
    inputs, equal the simulator's progress_delta_mm and inserted_delta_mm (what the oracle's rules read)."""
    import numpy as np

    from vlpr_bridge.classifier import compact

    infos: list[dict] = []
    parts = list(dataset.record_episodes(range(4), seed=31, max_steps=40, on_step=lambda _e, i: infos.append(i)))
    a = dataset.concat(parts)
    assert len(infos) == a["oracle"].size
    h = compact.dataset_history(a["episode"], a["step"], compact.vec_of(a), 1)
    f = compact.kinematic_features(h, compact.default_kinematics())
    later = a["step"] > 0
    p = np.array([i["progress_delta_mm"] for i in infos])
    d = np.array([i["inserted_delta_mm"] for i in infos])
    assert later.sum() > 50
    inside = later & (np.abs(p) < 5) & (np.abs(d) < 5)
    np.testing.assert_allclose(f[inside, 0], p[inside], atol=1e-3)
    np.testing.assert_allclose(f[inside, 1], d[inside], atol=1e-3)


def test_a_frozen_image_branch_trains_only_the_rest(tmp_path: Path) -> None:
    import numpy as np
    import torch

    from vlpr_bridge import _native
    from vlpr_bridge.classifier import compact, load_classifier

    parts = list(dataset.record_episodes(range(3), seed=8, max_steps=20))
    ds = dataset.load(dataset.write(tmp_path / "d", parts, command="test"))
    donor = CompactConfig(history=2, diff_scale=25.0, standardize=True, edges=True, vec_hidden=16, z_dim=8)
    train_compact(ds, tmp_path / "donor", TrainConfig(steps=2, batch_pairs=8), LossWeights(), arch=donor, progress=False)
    arch = CompactConfig(history=2, diff_scale=25.0, standardize=True, edges=True, vec_hidden=16, z_dim=8,
                         kinematics=compact.default_kinematics())
    s = train_compact(ds, tmp_path / "m", TrainConfig(steps=3, batch_pairs=8), LossWeights(), arch=arch, progress=False,
                      init_cnn=tmp_path / "donor")
    assert s["train_config"]["init_cnn"] == str(tmp_path / "donor") and s["train_config"]["cnn_frozen"]
    a, b = load_classifier(tmp_path / "donor"), load_classifier(tmp_path / "m")
    for pa, pb in zip(a.net.cnn.parameters(), b.net.cnn.parameters()):
        assert torch.equal(pa, pb)
    assert b.net.cfg.kinematics == compact.default_kinematics()
    assert b.net.mlp[0].in_features == compact.input_dim(2, True, False, True)
    x = ds.with_history(2).inputs(np.arange(6))
    p = b(x)
    assert p.shape == (6, 4) and np.allclose(p.sum(1), 1.0)
    # the cues move the output: a step of the history pushed to the wall
    moved = dict(x)
    hist = np.array(x["history"])
    hist[:, :, compact.DEVIATION_INDEX] = 0.95
    moved["history"] = hist.astype(np.float32)
    assert not np.allclose(b(x), b(moved))
    # an image branch of another shape is refused by name
    other = CompactConfig(history=2, channels=(8, 16, 16), vec_hidden=16, z_dim=8)
    with pytest.raises(_native.InvalidConfig, match="does not fit"):
        train_compact(ds, tmp_path / "m2", TrainConfig(steps=1, batch_pairs=8), LossWeights(), arch=other, progress=False,
                      init_cnn=tmp_path / "donor")
    with pytest.raises(_native.InvalidConfig, match="not a compact model folder"):
        train_compact(ds, tmp_path / "m3", TrainConfig(steps=1, batch_pairs=8), LossWeights(), arch=arch, progress=False,
                      init_cnn=tmp_path / "nowhere")
    with pytest.raises(_native.InvalidConfig, match="kinematics already holds"):
        CompactConfig(history=2, gap=True, kinematics=compact.default_kinematics())


def test_map_features_are_the_stalled_contact_rule_on_the_vessel_map_cues() -> None:
    import numpy as np

    from vlpr_bridge import layout
    from vlpr_bridge.classifier import compact

    cues = compact.default_map_cues()
    assert cues["stall_progress_mm"] == 0.2 and cues["contact_clearance_mm"] == 0.05
    assert layout.names(layout.CLASSIFIER_MAP) == ["map_clearance", "map_off_path", "map_overshoot"]
    k = 2
    v = np.zeros((2, k + 1, compact.VEC_DIM), np.float32)
    v[:, :, compact.REMAINING_INDEX] = 100.0 / layout.raw(layout.CLASSIFIER, "geo_remaining", 1.0)
    m = np.zeros((2, k + 1, compact.MAP_DIM), np.float32)
    m[0, :, compact.MAP_CLEARANCE] = -0.1  # touching at every step, no progress: stuck
    m[1, :, compact.MAP_CLEARANCE] = 1.5  # clear of the wall
    m[1, :, compact.MAP_OFF_PATH] = 7.0  # deep in a branch off the path (clipped to 5)
    m[:, :, compact.MAP_OVERSHOOT] = [[-10.0, -10.0, -10.0], [6.0, 4.0, 2.0]]
    f = compact.map_features(v, m, cues)
    assert f.shape == (2, compact.map_dim(k)) == (2, 2 * (k + 1) + 1 + k + 1)
    clear, off, over = f[:, :k + 1], f[:, k + 1:2 * (k + 1)], f[:, 2 * (k + 1)]
    stall, run = f[:, 2 * (k + 1) + 1:-1], f[:, -1]
    np.testing.assert_allclose(clear, [[-0.1] * 3, [1.5] * 3], atol=1e-6)
    np.testing.assert_allclose(off, [[0] * 3, [5] * 3])
    np.testing.assert_allclose(over, [-1.0, 0.6], atol=1e-6)  # v_t's, /10 mm
    assert (stall[0] > 0).all() and (stall[1] < 0).all()
    np.testing.assert_array_equal(run, [k, 0])
    x = compact.history_features(v, k, 25.0, edges=True, kin=compact.default_kinematics(), maps=m, map_cues=cues)
    assert x.shape == (2, compact.input_dim(k, True, False, True, True))
    np.testing.assert_array_equal(x[:, -compact.map_dim(k):], f)
    assert not compact.geo_mask(k, True, False, True, True)[-compact.map_dim(k):].any()
    with pytest.raises(Exception, match="s_map"):
        compact.history_features(v, k, 25.0, map_cues=cues)
    with pytest.raises(Exception, match="s_map history has shape"):
        compact.map_features(v, m[:, :, :2], cues)


def test_a_map_cue_model_trains_saves_loads_and_names_what_it_lacks(tmp_path: Path) -> None:
    import numpy as np

    from vlpr_bridge import _native, layout
    from vlpr_bridge.classifier import compact, load_classifier

    parts = list(dataset.record_episodes(range(3), seed=12, max_steps=20))
    assert all(p["s_map"].shape == (p["oracle"].size, _native.MAP_DIM) and np.isfinite(p["s_map"]).all() for p in parts)
    ds = dataset.load(dataset.write(tmp_path / "d", parts, command="test"))
    idx = json.loads((tmp_path / "d" / "index.json").read_text())
    assert idx["map_layout_version"] == layout.version(layout.CLASSIFIER_MAP) and "s_map" in idx["fields"]
    arch = CompactConfig(history=2, diff_scale=25.0, standardize=True, edges=True, vec_hidden=16, z_dim=8,
                         kinematics=compact.default_kinematics(), map_cues=compact.default_map_cues())
    train_compact(ds, tmp_path / "m", TrainConfig(steps=2, batch_pairs=8), LossWeights(), arch=arch, progress=False)
    cfg = json.loads((tmp_path / "m" / "config.json").read_text())
    assert cfg["map_layout_version"] == layout.version(layout.CLASSIFIER_MAP)
    assert cfg["architecture"]["map_cues"] == compact.default_map_cues()
    clf = load_classifier(tmp_path / "m")
    assert clf.net.mlp[0].in_features == compact.input_dim(2, True, False, True, True)
    # the dataset's history path and the stateful path give the same probabilities
    d = ds.with_history(2)
    sel = np.arange(6)
    x = d.inputs(sel)
    assert x["map_history"].shape == (6, 3, _native.MAP_DIM)
    p_hist = clf(x)
    moved = dict(x)
    mh = np.array(x["map_history"])
    mh[:, :, compact.MAP_OFF_PATH] += 3.0
    moved["map_history"] = mh
    assert not np.allclose(p_hist, clf(moved)), "the off-path depth reaches the output"
    no_map = {k: v for k, v in x.items() if k != "map_history"}
    with pytest.raises(_native.InvalidInput, match="map_history"):
        clf(no_map)
    with pytest.raises(_native.InvalidInput, match="s_map"):
        clf({k: v for k, v in x.items() if k not in ("s_map", "map_history", "history")})
    # a map-cue model refuses a dataset recorded without s_map, by name
    old = dataset.Dataset({k: v for k, v in ds.arrays.items() if k not in ("s_map", "map_history")}, dict(ds.meta))
    with pytest.raises(_native.InvalidInput, match="no s_map"):
        train_compact(old, tmp_path / "m2", TrainConfig(steps=1, batch_pairs=8), LossWeights(), arch=arch, progress=False)
    # a model written under another map layout version is refused naming both
    cfg["map_layout_version"] = "classifier_map-00000000"
    (tmp_path / "m" / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(layout.LayoutMismatch, match="classifier_map-00000000"):
        load_classifier(tmp_path / "m")


def test_a_dataset_written_before_s_map_still_loads(tmp_path: Path) -> None:
    import numpy as np

    parts = list(dataset.record_episodes(range(2), seed=5, max_steps=10))
    out = dataset.write(tmp_path / "d", [{k: v for k, v in p.items() if k != "s_map"} for p in parts], command="test")
    idx = json.loads((out / "index.json").read_text())
    assert "s_map" not in idx["fields"] and "map_layout_version" not in idx
    ds = dataset.load(out)
    assert "s_map" not in ds.arrays and ds["oracle"].size == sum(p["oracle"].size for p in parts)
    assert "map_history" not in ds.with_history(2).arrays
    np.testing.assert_array_equal(ds["s_pose"], np.concatenate([p["s_pose"] for p in parts]))
