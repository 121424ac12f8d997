"""``evaluate --anatomy PATH --target NAME``: a policy (here the expert) on any anatomy file or 3D
Slicer folder (issue 11)."""

from __future__ import annotations

import json
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_evaluate_on_a_slicer_folder_and_a_json_file() -> None:
    from vlpr_bridge import evaluate

    r = evaluate.run("expert", "vlpr/Coronary-v0", 2, 5000, anatomy=str(ROOT / "anatomies/slicer-example"), target="LRA_anterior")
    assert r["trials"] == 2 and r["anatomy"].endswith("slicer-example") and r["target"] == "LRA_anterior"
    assert r["env"] == "anatomy" and 0 <= r["successes"] <= 2
    r = evaluate.run("expert", "vlpr/Coronary-v0", 1, 5000, anatomy=str(ROOT / "anatomies/coronary.json"), target="D1")
    assert r["successes"] == 1


def test_evaluate_cli_with_anatomy(capsys: pytest.CaptureFixture[str]) -> None:
    from vlpr_bridge import evaluate

    assert evaluate.main(["--policy", "expert", "--anatomy", str(ROOT / "anatomies/renal.json"), "--target", "RRA_anterior", "--trials", "1", "--seed", "5000", "--json"]) == 0
    d = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert d["trials"] == 1 and d["successes"] == 1
    with pytest.raises(SystemExit):
        evaluate.main(["--policy", "expert", "--target", "RRA_anterior"])


def test_a_missing_side_file_is_an_error_with_a_template(tmp_path: pathlib.Path) -> None:
    import shutil

    import vlpr_bridge as vb

    d = tmp_path / "case"
    shutil.copytree(ROOT / "anatomies/slicer-example", d)
    (d / "anatomy.toml").unlink()
    with pytest.raises(vb.VlprError) as e:
        vb.load_anatomy(d)
    assert "[insertion]" in str(e.value) and "[[targets]]" in str(e.value)
