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
