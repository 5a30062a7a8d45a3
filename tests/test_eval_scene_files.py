"""`oda eval --scene-file`: the user's own scene files flown like the named scenes (real
env, real flights), and bad files refused naming the file and what is wrong."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from actors.eval.campaign import CampaignRequest, RequestError
from actors.eval.scene_files import SceneFileError, load_scene_files
from common.app.cli import app

runner = CliRunner()
SLALOM = "actors/sim/scenes/slalom.json"


def write(path, **doc):
    base = {"start": [2.0, 0.0, 0.0], "goal": [28.0, 0.0], "columns": [[15.0, 0.0, 0.5]]}
    path.write_text(json.dumps(base | doc))
    return path


def test_scene_files_fly_with_the_same_tables_figures_and_baselines(tmp_path):
    folder = tmp_path / "mine"
    folder.mkdir()
    write(folder / "a.json", name="open", columns=[])
    out = tmp_path / "eval"
    args = ["eval", "--scene-file", SLALOM, "--scene-file", str(folder), "--flights", "1"]
    result = runner.invoke(app, [*args, "--max-steps", "3", "--out", str(out)])
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "results.json").read_text())
    # the files only (no --scenes), in the order given, each with both baselines
    assert [(r["scene"], r["policy"]) for r in doc["rows"]] == [
        ("slalom", "random"), ("slalom", "apf"), ("open", "random"), ("open", "apf"),
    ]  # fmt: skip
    assert doc["meta"]["scene_files"] == {"slalom": SLALOM, "open": str(folder / "a.json")}
    assert f"--scene-file {SLALOM}" in doc["meta"]["command"]
    for scene in ("slalom", "open"):
        assert (out / f"traj_{scene}.png").stat().st_size > 0
        assert f"**scene-{scene}**" in (out / "results.md").read_text()
    # the layout is the file's: no column in "open", slalom's ten
    assert {f["columns"] for f in doc["flights"] if f["scene"] == "open"} == {0}
    assert {f["columns"] for f in doc["flights"] if f["scene"] == "slalom"} == {10}


def test_named_scenes_come_first_and_a_sweep_refuses_files(tmp_path):
    files = tuple(load_scene_files([Path(SLALOM)]).items())
    base = dict(targets=(), baselines=True, flights=1, max_steps=2, depth="gt", out=tmp_path)
    req = CampaignRequest(scenes=("crowded",), density_sweep=False, escape=False,
                          scene_files=files, **base)  # fmt: skip
    assert req.all_scenes == ("crowded", "slalom")
    with pytest.raises(RequestError, match="scene file's layout is fixed"):
        CampaignRequest(scenes=(), density_sweep=True, escape=False, scene_files=files, **base)
    with pytest.raises(RequestError, match="no scene to fly"):
        CampaignRequest(scenes=(), density_sweep=False, escape=False, **base)


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({"goal": [40.0, 0.0]}, "outside the arena"),
        ({"name": "random"}, "built-in scene"),
        ({"name": "a/b"}, "must be letters"),
        ({"columns": [[2.2, 0.0, 0.3]]}, "within 0.5 m of the start"),
    ],
)
def test_a_bad_scene_file_is_an_error_naming_it(tmp_path, doc, message):
    path = write(tmp_path / "bad.json", **doc)
    with pytest.raises(SceneFileError, match=message) as err:
        load_scene_files([path])
    assert str(path) in str(err.value)
    result = runner.invoke(app, ["eval", "--scene-file", str(path), "--out", str(tmp_path)])
    assert result.exit_code == 2 and "--scene-file" in result.output
    assert not (tmp_path / "results.json").exists()  # nothing flown, nothing written


def test_missing_empty_and_clashing_scene_files_are_refused(tmp_path):
    with pytest.raises(SceneFileError, match="does not exist"):
        load_scene_files([tmp_path / "nope.json"])
    with pytest.raises(SceneFileError, match=r"holds no \.json"):
        load_scene_files([tmp_path])
    shutil.copy(SLALOM, tmp_path / "copy.json")
    with pytest.raises(SceneFileError, match="both named 'slalom'"):
        load_scene_files([tmp_path / "copy.json", tmp_path])
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(SceneFileError, match="not valid JSON"):
        load_scene_files([tmp_path / "broken.json"])
