"""Table I sweep: the smoke run through Ray Tune, resumption, a trial alone, the aggregation."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import REPO
from vlpr_bridge import table1


def test_wilson_and_threshold() -> None:
    lo, hi = table1.wilson(30, 30)
    assert 0.88 < lo < 0.89 and hi == 1.0
    lo, hi = table1.wilson(0, 30)
    assert lo == 0.0 and 0.11 < hi < 0.12
    curve = [{"env_steps": 10, "success_rate": 0.5}, {"env_steps": 20, "success_rate": 0.9}, {"env_steps": 30, "success_rate": 1.0}]
    assert table1.steps_to_threshold(curve) == 20
    assert table1.steps_to_threshold(curve[:1]) is None
    assert table1.trials_of(["proposed", "manual", "td3"], [1, 2]) == [("manual", 0), ("proposed", 1), ("td3", 1), ("proposed", 2), ("td3", 2)]


@pytest.mark.slow
def test_smoke_sweep_writes_the_table_resumes_and_matches_a_trial_alone(tmp_path: Path) -> None:
    out = tmp_path / "t1"
    assert table1.main(["--smoke", "--out", str(out), "--methods", "manual,sac_standard,ppo", "--seeds", "1", "--difficulty", "hard"]) == 0
    t = json.loads((out / "table1.json").read_text())
    keys = {"method", "anatomy", "tier", "difficulty", "env", "seed", "successes", "trials", "steps_mean", "policy"}
    assert len(t["cells"]) == 3 * 3 and all(keys <= set(c) for c in t["cells"])
    assert {c["method"] for c in t["cells"]} == {"manual", "sac_standard", "ppo"}
    assert {c["anatomy"] for c in t["cells"]} == {"coronary", "carotid", "renal"}
    for c in t["cells"]:
        assert c["tier"] == "sim" and c["difficulty"] == "hard" and c["env"] == f"vlpr/{c['anatomy'].capitalize()}-hard-v0"
        if c["method"] != "manual":
            assert Path(c["policy"]).parent.name == f"{c['method']}-s1" and (Path(c["policy"]).parent / "config.json").is_file()
        else:
            assert c["policy"] == "expert"
    assert (out / "table1.md").read_text().startswith("# Table I")
    assert (out / "learning_curves.png").stat().st_size > 0 and (out / "success_by_anatomy.png").stat().st_size > 0
    sac = json.loads((out / "runs" / "sac_standard-s1" / "result.json").read_text())
    assert [p["env_steps"] for p in sac["curve"]] == [32, 64]
    # Resumption: finished trials are not run again (their result files stay untouched).
    stamp = (out / "runs" / "sac_standard-s1" / "result.json").stat().st_mtime_ns
    assert table1.main(["--smoke", "--out", str(out), "--methods", "manual,sac_standard,ppo", "--seeds", "1", "--difficulty", "hard"]) == 0
    assert (out / "runs" / "sac_standard-s1" / "result.json").stat().st_mtime_ns == stamp
    # The same trial run alone, without Ray, in another folder gives the same result.
    alone = tmp_path / "alone"
    assert table1.main(["--smoke", "--out", str(alone), "--difficulty", "hard", "--trial", "sac_standard:1"]) == 0
    a = json.loads((alone / "runs" / "sac_standard-s1" / "result.json").read_text())
    assert a["curve"] == sac["curve"] and a["cells"] == sac["cells"]
    # As in a clean clone, where only runs/NAME/result.json and policies/NAME are committed: the
    # deployed tier and the aggregation use the committed copy of the policy.
    for f in (out / "runs" / "sac_standard-s1").iterdir():
        if f.is_file() and f.name != "result.json":
            f.unlink()
    # The deployed tier: the same held-out episodes through the daemon and the twin (lockstep camera here).
    twin = tmp_path / "twin.toml"
    twin.write_text("[camera]\nrate_hz = 0.0\n[gap]\nfriction_scale = 1.5\nvessel_radius_scale = 0.9\n")
    dep_args = ["--smoke", "--out", str(out), "--methods", "manual,sac_standard", "--seeds", "1", "--difficulty", "hard",
                "--tier", "deployed", "--deploy-bin", str(REPO / "target" / "release" / "examples" / "deploy"), "--twin-config", str(twin)]
    assert table1.main(dep_args) == 0
    t = json.loads((out / "table1.json").read_text())
    dep = [c for c in t["cells"] if c["tier"] == "deployed"]
    # manual (the expert reads privileged state) has no deployed row; ppo was not asked for.
    assert sorted((c["method"], c["anatomy"]) for c in dep) == sorted(("sac_standard", a) for a in table1.ANATOMIES)
    sim = {(c["method"], c["anatomy"]): c for c in t["cells"] if c["tier"] == "sim"}
    for c in dep:
        assert c["trials"] == 1 and 0 <= c["successes"] <= 1 and c["env"] == sim[(c["method"], c["anatomy"])]["env"]
        assert c["policy"] == sim[(c["method"], c["anatomy"])]["policy"]
    assert (out / "runs" / "sac_standard-s1" / "deployed.json").is_file()
    assert "| deployed | sac_standard |" in (out / "table1.md").read_text()


def test_tiers_table_lists_expert_push_and_trained_rows(tmp_path: Path) -> None:
    from vlpr_bridge import tiers

    t1 = {"settings": {"difficulty": "hard", "budget": 30000},
          "summary": [{"method": "sac_standard", "anatomy": "renal", "seeds": 2, "success_mean": 0.25, "successes": 15, "trials": 60},
                      {"method": "manual", "anatomy": "renal", "seeds": 1, "success_mean": 0.9, "successes": 27, "trials": 30}]}
    (tmp_path / "t.json").write_text(json.dumps(t1))
    trained = tiers.trained_rows(tmp_path / "t.json")
    assert [r["policy"] for r in trained] == ["sac_standard"]
    cells = [{"difficulty": "hard", "anatomy": "renal", "policy": p, "successes": k, "trials": 30} for p, k in (("expert", 27), ("push", 3))]
    md = tiers.markdown(cells, trained)
    assert "| hard | renal | 27/30 | 3/30 | sac_standard 25% (2 seeds, 30000 steps) |" in md
    assert "| hard | coronary | – | – | – |" in md


def test_classifier_provenance_names_the_shipped_weights() -> None:
    import hashlib

    p = table1.classifier_provenance()
    w = Path(p["path"]) / "model.safetensors"  # relative to the working directory when under it
    assert w.is_file() and p["sha256"] == hashlib.sha256(w.read_bytes()).hexdigest()


def test_ordering_ranks_methods_with_seed_bootstrap_intervals() -> None:
    from vlpr_bridge import table1

    def cells(method: str, rates: list[list[int]], tier: str = "sim") -> list[dict]:
        return [{"method": method, "tier": tier, "seed": s + 1, "anatomy": a, "successes": k, "trials": 30}
                for s, row in enumerate(rates) for a, k in zip(table1.ANATOMIES, row)]

    cs = (cells("proposed", [[27, 28, 29], [26, 27, 30], [28, 29, 28]])
          + cells("sac_standard", [[10, 12, 8], [9, 11, 14], [12, 8, 10]])
          + cells("wo_mllm", [[0, 30, 0], [30, 0, 30], [15, 15, 15]])
          + cells("td3", [[10, 10, 10]])[:2])  # no renal cell: not ranked
    o = table1.ordering(cs, "sim", draws=2000)
    assert [r["method"] for r in o["ranking"]] == ["proposed", "wo_mllm", "sac_standard"]
    assert [r["rank"] for r in o["ranking"]] == [1, 2, 3]
    top = o["ranking"][0]
    assert abs(top["success"] - (27 + 26 + 28 + 28 + 27 + 29 + 29 + 30 + 28) / 270) < 1e-12
    assert top["ci95"][0] < top["success"] < top["ci95"][1]
    diff = {d["method"]: d for d in o["differences"]}
    assert diff["sac_standard"]["p_greater"] == 1.0 and diff["sac_standard"]["ci95"][0] > 0.4
    # a method whose seeds disagree wildly gets a wide interval, so the difference to it is uncertain
    wide = next(r for r in o["ranking"] if r["method"] == "wo_mllm")
    assert wide["ci95"][1] - wide["ci95"][0] > 2 * (top["ci95"][1] - top["ci95"][0])
    assert table1.ordering(cs, "sim", draws=2000) == o  # deterministic
    assert table1.ordering(cs, "deployed")["ranking"] == []
    md = "\n".join(table1._ordering_markdown(o))
    assert "| 1 | proposed | 3 |" in md and "sac_standard" in md


def test_a_methods_reward_config_reaches_training(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from vlpr_bridge import _native, train

    seen: list[list[str]] = []
    monkeypatch.setattr(train, "main", lambda argv: seen.append(list(argv)) or 0)
    cfg = {"train_env": "vlpr/Mixed-easy-v0", "obs": "local", "seed": 1, "num_envs": 2, "learning_starts": 10,
           "updates_per_step": 0.5, "batch_size": 8, "buffer_size": 100}
    for method, spec in table1.METHODS.items():
        if spec["algo"] == "expert":
            continue
        seen.clear()
        table1._train_chunk(cfg, spec, tmp_path / method, 10)
        argv = seen[0]
        if spec.get("reward_config"):
            path = Path(argv[argv.index("--reward-config") + 1])
            assert path.is_file() and path.parent == REPO / "crates" / "reward"
            w0 = _native.RewardConfig.from_file(str(path))  # a valid reward file
            assert w0 is not None
        else:
            assert "--reward-config" not in argv
    assert set(table1.PAPER_ROWS) <= set(table1.METHODS) and not any(table1.METHODS[m].get("reward_config") for m in table1.PAPER_ROWS)
    assert {m for m, s in table1.METHODS.items() if s.get("reward_config")} == {"proposed_w0", "oracle_w0", "proposed_w0_xi0", "proposed_w0_lowxi"}
    shared = (REPO / "crates" / "reward" / "reward-shared-w0.toml").read_text()
    import tomllib

    t = tomllib.loads(shared)
    for phase in ("cruise", "bifurcation", "final_align"):
        assert t["weights"][phase] == t["static_weights"]
    assert t["weights"]["retraction"] == t["static_weights"] | {"prog": 0.0}
    xi0 = tomllib.loads((REPO / "crates" / "reward" / "reward-shared-w0-xi0.toml").read_text())
    assert xi0["weights"] == t["weights"] and xi0["risk"] == {"lambda_tau": 0.0, "lambda_e": 0.0, "lambda_kappa": 0.0}
    low = tomllib.loads((REPO / "crates" / "reward" / "reward-shared-w0-lowxi.toml").read_text())
    assert low["weights"] == t["weights"] and low["risk"] == {k: v / 4 for k, v in t["risk"].items()}
    assert _native.risk(50.0, 3.0, 0.5, config=_native.RewardConfig.from_file(str(REPO / "crates" / "reward" / "reward-shared-w0-xi0.toml"))) == 0.0
    # Missing file: a clear error before training starts.
    monkeypatch.setitem(table1.METHODS, "broken", {"algo": "sac", "context": "oracle", "success_replay": 0.3, "reward_config": "nope.toml"})
    with pytest.raises(FileNotFoundError, match="nope.toml"):
        table1._train_chunk(cfg, table1.METHODS["broken"], tmp_path / "broken", 10)


def test_the_table_names_proposed_trials_run_with_another_classifier() -> None:
    """table1.md says which `proposed` trials ran with a classifier other than today's default (each
    trial's result.json records the SHA-256 of the one it ran with)."""
    t = json.loads((REPO / "docs" / "table1" / "table1.json").read_text())
    s = dict(t["settings"])
    sha = s["classifier"]["sha256"]
    t["settings"] = s | {"classifier_of_trials": {"proposed-s1": sha, "proposed-s2": "0" * 64}}
    md = table1.markdown(t)
    assert "trials proposed-s2 ran with another classifier" in md and "proposed-s1" not in md.split("| tier |")[0]
    t["settings"] = s | {"classifier_of_trials": {"proposed-s1": sha}}
    assert "another classifier" not in table1.markdown(t)


def _fake_deploy(tmp_path: Path, ends: list[str]) -> Path:
    """A stand-in deploy binary that reports the given episode ends, one per call, in order."""
    state = tmp_path / "calls"
    state.write_text("0")
    script = tmp_path / "deploy"
    script.write_text(
        "#!/usr/bin/env python3\n"
        "import json, pathlib\n"
        f"s = pathlib.Path({str(state)!r}); n = int(s.read_text()); s.write_text(str(n + 1))\n"
        f"ends = {ends!r}\n"
        "end = ends[min(n, len(ends) - 1)]\n"
        "ok = end == 'Success'\n"
        "print(json.dumps({'end': end, 'steps': 10, 'peak_force_n': 0.1, 'contact_steps': 5}))\n"
        "print(json.dumps({'successes': int(ok), 'steps_mean': 10.0 if ok else 0.0, 'latency_ms_p99': 1.0}))\n"
    )
    script.chmod(0o755)
    return script


def test_a_deployed_episode_that_times_out_is_run_again_not_counted(tmp_path: Path) -> None:
    args = ("pol.safetensors", tmp_path / "a" / "anatomy.json", "LAD", 7, Path("twin.toml"))
    (tmp_path / "a").mkdir()
    # Two stalls, then the episode runs: it counts as what it was.
    bin1 = _fake_deploy(tmp_path, ["Timeout", "Timeout", "Success"])
    ep = table1._deploy_episode(*args, bin1, 60.0)
    assert ep["success"] and ep["end"] == "Success"
    assert (tmp_path / "calls").read_text() == "3"
    # A stall every time: the sweep stops, naming it, instead of recording a failure.
    bin2 = _fake_deploy(tmp_path, ["Timeout"])
    with pytest.raises(RuntimeError, match="Timeout 3 times"):
        table1._deploy_episode(*args, bin2, 60.0)
