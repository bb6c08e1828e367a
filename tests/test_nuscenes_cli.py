"""``hipad-data convert nuscenes``: selection, and bad input (one line, exit 2, nothing for the bad scene)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hipad_data.cache import ClipStore
from hipad_data.cli.data_app import app

runner = CliRunner()


def _convert(root: Path, out: Path, *extra: str):  # type: ignore[no-untyped-def]
    return runner.invoke(app, ["convert", "nuscenes", "--dataroot", str(root), "--version", "v1.0-mini",
                               "--out", str(out), *extra])


@pytest.fixture
def broken(synth_nuscenes, tmp_path: Path) -> Path:  # type: ignore[no-untyped-def]
    root, _ = synth_nuscenes
    dst = tmp_path / "data"
    shutil.copytree(root, dst, ignore=shutil.ignore_patterns("can_bus"))
    return dst


def _one_line_error(result) -> str:  # type: ignore[no-untyped-def]
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.output.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1, result.output
    return lines[0]


@pytest.mark.parametrize(("split", "expected"), [("mini_val", {"scene-0103", "scene-0916"}),
                                                 ("synth_val", {"scene-0103", "scene-0061"})])
def test_split_selection(synth_nuscenes, tmp_path: Path, split: str, expected: set[str]) -> None:  # type: ignore[no-untyped-def]
    root, _ = synth_nuscenes
    r = _convert(root, tmp_path / "c", "--split", split)
    assert r.exit_code == 0, r.output
    assert {row.scene_name for row in ClipStore(tmp_path / "c").rows().values()} == expected


def test_scene_selection_and_unknown_names(synth_nuscenes, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    root, _ = synth_nuscenes
    r = _convert(root, tmp_path / "c", "--scenes", "scene-0553")
    assert r.exit_code == 0 and ClipStore(tmp_path / "c").clip_ids() == ["nuscenes-scene-0553"]
    assert "scene-9999" in _one_line_error(_convert(root, tmp_path / "d", "--scenes", "scene-9999"))
    assert "does not belong to v1.0-mini" in _one_line_error(_convert(root, tmp_path / "e", "--split", "val"))
    assert "unknown split" in _one_line_error(_convert(root, tmp_path / "f", "--split", "nope"))


def test_missing_table(broken: Path, tmp_path: Path) -> None:
    (broken / "v1.0-mini" / "ego_pose.json").unlink()
    line = _one_line_error(_convert(broken, tmp_path / "c"))
    assert "ego_pose.json" in line and "missing nuScenes table" in line
    assert not (tmp_path / "c").exists()


def test_truncated_json(broken: Path, tmp_path: Path) -> None:
    path = broken / "v1.0-mini" / "sample_annotation.json"
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    line = _one_line_error(_convert(broken, tmp_path / "c"))
    assert "sample_annotation.json" in line and "truncated" in line
    assert not (tmp_path / "c").exists()


def test_dangling_token_fails_only_its_scene(broken: Path, tmp_path: Path) -> None:
    table = broken / "v1.0-mini" / "sample_annotation.json"
    anns = json.loads(table.read_text())
    samples = {s["token"]: s for s in json.loads((broken / "v1.0-mini" / "sample.json").read_text())}
    scenes = {s["token"]: s["name"] for s in json.loads((broken / "v1.0-mini" / "scene.json").read_text())}
    bad = anns[10]
    bad["instance_token"] = "0" * 32
    bad_scene = scenes[samples[bad["sample_token"]]["scene_token"]]
    table.write_text(json.dumps(anns))
    line = _one_line_error(_convert(broken, tmp_path / "c"))
    assert f"record {bad['token']}" in line and "field instance_token" in line and "sample_annotation.json" in line
    written = ClipStore(tmp_path / "c").clip_ids() if (tmp_path / "c" / "index.parquet").exists() else []
    assert f"nuscenes-{bad_scene}" not in written
    assert not (tmp_path / "c" / "clips" / f"nuscenes-{bad_scene}.arrow").exists()
    r = _convert(broken, tmp_path / "k", "--keep-going")
    assert r.exit_code == 2 and f"failed nuscenes-{bad_scene}" in r.output
    assert len(ClipStore(tmp_path / "k").clip_ids()) == 4


@pytest.mark.parametrize("field", ["calibrated_sensor_token", "ego_pose_token"])
def test_dangling_sample_data_token_fails_only_its_scene(broken: Path, tmp_path: Path, field: str) -> None:
    """A sample_data record (a LIDAR_TOP sweep) pointing at no calibrated_sensor / ego_pose record: one line naming
    sample_data.json, that record and the field; the other scenes convert (--keep-going)."""
    table = broken / "v1.0-mini" / "sample_data.json"
    rows = json.loads(table.read_text())
    samples = {s["token"]: s for s in json.loads((broken / "v1.0-mini" / "sample.json").read_text())}
    scenes = {s["token"]: s["name"] for s in json.loads((broken / "v1.0-mini" / "scene.json").read_text())}
    sensors = {s["token"] for s in json.loads((broken / "v1.0-mini" / "sensor.json").read_text())
               if s["channel"] == "LIDAR_TOP"}
    lidar = {c["token"] for c in json.loads((broken / "v1.0-mini" / "calibrated_sensor.json").read_text())
             if c["sensor_token"] in sensors}
    bad = next(r for r in rows if r["calibrated_sensor_token"] in lidar)
    bad[field] = "0" * 32
    bad_scene = scenes[samples[bad["sample_token"]]["scene_token"]]
    table.write_text(json.dumps(rows))
    line = _one_line_error(_convert(broken, tmp_path / "c"))
    assert f"record {bad['token']}" in line and f"field {field}" in line and "sample_data.json" in line, line
    r = _convert(broken, tmp_path / "k", "--keep-going")
    assert r.exit_code == 2 and f"failed nuscenes-{bad_scene}" in r.output
    assert f"nuscenes-{bad_scene}" not in ClipStore(tmp_path / "k").clip_ids()
    assert len(ClipStore(tmp_path / "k").clip_ids()) == 4


def test_dangling_sample_token_is_a_file_error(broken: Path, tmp_path: Path) -> None:
    table = broken / "v1.0-mini" / "sample_data.json"
    records = json.loads(table.read_text())
    records[3]["sample_token"] = "f" * 32
    table.write_text(json.dumps(records, indent=0))
    line = _one_line_error(_convert(broken, tmp_path / "c"))
    assert "sample_data.json" in line and "field sample_token" in line and records[3]["token"] in line


def test_resume_skips_complete_scenes(synth_nuscenes, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    root, _ = synth_nuscenes
    assert _convert(root, tmp_path / "c", "--scenes", "scene-0103").exit_code == 0
    r = _convert(root, tmp_path / "c")
    assert "4 converted, 1 already complete" in r.output


# ---- one bad record per file, written with the generator's real layout then broken --------------------------------
Case = tuple[Path, str, str, str, str | None]  # file, record, field, words, scene (None: a file error)


def _table(root: Path, name: str) -> list[dict]:  # type: ignore[type-arg]
    return json.loads((root / "v1.0-mini" / f"{name}.json").read_text())


def _save(root: Path, name: str, records: list) -> None:  # type: ignore[type-arg]
    (root / "v1.0-mini" / f"{name}.json").write_text(json.dumps(records))


def _tp(root: Path, name: str) -> Path:
    return root / "v1.0-mini" / f"{name}.json"


def _scene_of_sample(root: Path, sample_token: str) -> str:
    scene_token = next(s["scene_token"] for s in _table(root, "sample") if s["token"] == sample_token)
    return next(s["name"] for s in _table(root, "scene") if s["token"] == scene_token)


def _scene_without_first_sample(root: Path) -> Case:
    scenes = _table(root, "scene")
    del scenes[1]["first_sample_token"]
    _save(root, "scene", scenes)
    return _tp(root, "scene"), scenes[1]["token"], "first_sample_token", "missing field", None


def _scene_name_twice(root: Path) -> Case:
    scenes = _table(root, "scene")
    scenes[2]["name"] = scenes[0]["name"]  # both would write one clip: one scene would be lost
    _save(root, "scene", scenes)
    return _tp(root, "scene"), scenes[2]["token"], "name", "is used twice", None


def _string_timestamp(root: Path) -> Case:
    samples = _table(root, "sample")
    samples[4]["timestamp"] = str(samples[4]["timestamp"])
    _save(root, "sample", samples)
    return _tp(root, "sample"), samples[4]["token"], "timestamp", "expected an integer", None


def _rotation_of_three(root: Path) -> Case:
    calib = _table(root, "calibrated_sensor")
    calib[2]["rotation"] = calib[2]["rotation"][:3]
    _save(root, "calibrated_sensor", calib)
    return _tp(root, "calibrated_sensor"), calib[2]["token"], "rotation", "expected 4 numbers", None


def _string_intrinsic(root: Path) -> Case:
    calib = _table(root, "calibrated_sensor")
    cam = next(c for c in calib if c["camera_intrinsic"])
    cam["camera_intrinsic"] = "identity"
    _save(root, "calibrated_sensor", calib)
    sd = next(r for r in _table(root, "sample_data") if r["calibrated_sensor_token"] == cam["token"])
    return (_tp(root, "calibrated_sensor"), cam["token"], "camera_intrinsic", "3x3 matrix",
            _scene_of_sample(root, sd["sample_token"]))


def _negative_box_size(root: Path) -> Case:
    anns = _table(root, "sample_annotation")
    anns[7]["size"] = [0, -2, 1]
    _save(root, "sample_annotation", anns)
    return _tp(root, "sample_annotation"), anns[7]["token"], "size", "must be finite and >= 0", _scene_of_sample(
        root, anns[7]["sample_token"])


def _zero_ego_rotation(root: Path) -> Case:
    poses = _table(root, "ego_pose")
    poses[5]["rotation"] = [0, 0, 0, 0]
    _save(root, "ego_pose", poses)
    sd = next(r for r in _table(root, "sample_data") if r["ego_pose_token"] == poses[5]["token"])
    return _tp(root, "ego_pose"), poses[5]["token"], "rotation", "zero quaternion", _scene_of_sample(
        root, sd["sample_token"])


def _string_sample_data_time(root: Path) -> Case:
    # A large table, typed by Arrow: its rejection must still name the record and the field.
    records = _table(root, "sample_data")
    records[9]["timestamp"] = "soon"
    _save(root, "sample_data", records)
    return _tp(root, "sample_data"), records[9]["token"], "timestamp", "expected an integer", None


def _can_bus_string_time(root: Path) -> Case:
    path = next(iter(sorted((root / "can_bus").glob("*_pose.json"))))
    msgs = json.loads(path.read_text())
    msgs[3]["utime"] = str(msgs[3]["utime"])  # numpy would parse "1532..." as a number
    path.write_text(json.dumps(msgs))
    return path, "message 3", "utime", "expected an integer", path.name.removesuffix("_pose.json")


def _map_node_string(root: Path) -> Case:
    path = next(iter(sorted((root / "maps" / "expansion").glob("*.json"))))
    doc = json.loads(path.read_text())
    doc["node"][0]["x"] = "east"
    path.write_text(json.dumps(doc))
    return path, doc["node"][0]["token"], "node", "malformed record", None


BAD_INPUTS = {"scene-without-first-sample-token": _scene_without_first_sample,
              "scene-name-twice": _scene_name_twice,
              "sample-timestamp-string": _string_timestamp,
              "calibrated-rotation-of-3": _rotation_of_three,
              "camera-intrinsic-string": _string_intrinsic,
              "box-size-negative": _negative_box_size,
              "ego-rotation-zero": _zero_ego_rotation,
              "sample-data-timestamp-string": _string_sample_data_time,
              "can-bus-time-string": _can_bus_string_time,
              "map-node-string": _map_node_string}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_record_is_one_line_naming_file_record_field(synth_nuscenes, tmp_path: Path, case: str) -> None:  # type: ignore[no-untyped-def]
    from cli_checks import assert_one_error_line

    root = tmp_path / "data"
    shutil.copytree(synth_nuscenes[0], root)
    file, record, field, words, scene = BAD_INPUTS[case](root)
    out = tmp_path / "c"
    r = _convert(root, out, "--executor", "serial", *(["--scenes", scene] if scene else []))
    line = assert_one_error_line(r, words, file=file, record=record, field=field)
    assert "non-finite" not in line  # a zero quaternion used to be reported as a NaN after normalising
    if scene is None:  # a bad file fails the run before anything is written
        assert not out.exists()
    else:  # a bad record of one scene fails that scene's clip: nothing of it on disk
        assert not list(out.rglob("*.arrow")) and not [p for p in out.rglob("*") if ".tmp" in p.name]
        assert ClipStore(out).clip_ids() == []


def test_empty_selection_is_one_line(broken: Path, tmp_path: Path) -> None:
    from cli_checks import assert_one_error_line

    splits = broken / "v1.0-mini" / "splits.json"
    splits.write_text(json.dumps({**json.loads(splits.read_text()), "nothing": []}))
    r = _convert(broken, tmp_path / "c", "--split", "nothing")
    assert_one_error_line(r, "no scene matches", file=broken / "v1.0-mini" / "scene.json", field="--split/--scenes")
    assert not (tmp_path / "c").exists()


def test_part_validation_error_names_the_clip_and_the_source(broken: Path, tmp_path: Path) -> None:
    """A rule of the data model (here: keyframe times strictly increasing) broken by the input is reported with
    the clip id and the table folder it came from, not only as ``Keyframes.timestamp_ns``."""
    from cli_checks import assert_one_error_line

    samples = _table(broken, "sample")
    first = next(s for s in samples if s["prev"] == "")
    second = next(s for s in samples if s["token"] == first["next"])
    second["timestamp"] = first["timestamp"]
    _save(broken, "sample", samples)
    scene = _scene_of_sample(broken, first["token"])
    out = tmp_path / "c"
    r = _convert(broken, out, "--no-map", "--executor", "serial", "--scenes", scene)
    assert_one_error_line(r, f"not strictly increasing at row 1 (token {second['token']})",
                          file=broken / "v1.0-mini", record=f"nuscenes-{scene}", field="Keyframes.timestamp_ns")
    assert not list(out.rglob("*.arrow"))
