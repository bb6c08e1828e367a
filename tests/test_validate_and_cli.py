"""``hipad-data validate | info | export`` and the console scripts' contracts."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from hipad_data.cache import ClipStore
from hipad_data.cache.validate import validate_cache
from hipad_data.cli.data_app import app
from hipad_data.clip import Keyframes
from hipad_data.testing.clips import make_clip

runner = CliRunner()


def _rules(root: Path) -> set[str]:
    return {f.rule for f in validate_cache(str(root))[0]}


def test_clean_cache_passes(small_cache: ClipStore) -> None:
    assert validate_cache(str(small_cache.root)) == ([], 3)
    r = runner.invoke(app, ["validate", str(small_cache.root)])
    assert r.exit_code == 0, r.output
    assert "3 clip(s)" in r.output


def test_hand_corrupted_clip_is_named_and_exits_1(small_cache: ClipStore) -> None:
    path = small_cache.clip_path("synthetic-0001")
    data = bytearray(path.read_bytes())
    i = data.find(b"sample0003")  # corrupt a keyframe token inside the arrays
    data[i:i + 6] = b"XXXXXX"
    path.write_bytes(bytes(data))
    r = runner.invoke(app, ["validate", str(small_cache.root)])
    assert r.exit_code == 1
    assert "[cache.checksum-mismatch]" in r.output and str(path) in r.output
    assert "synthetic-0000" not in r.output.replace("synthetic-0001", "")


def test_truncated_clip_is_unreadable(small_cache: ClipStore) -> None:
    path = small_cache.clip_path("synthetic-0002")
    path.write_bytes(path.read_bytes()[:500])
    assert {"cache.checksum-mismatch", "cache.unreadable"} <= _rules(small_cache.root)


def test_orphan_missing_and_temp_files(small_cache: ClipStore) -> None:
    (small_cache.clips_dir / "stray.arrow").write_bytes(small_cache.clip_path("synthetic-0000").read_bytes())
    small_cache.clip_path("synthetic-0002").unlink()
    (small_cache.clips_dir / ".x.arrow.tmp-1").write_bytes(b"")
    assert _rules(small_cache.root) == {"cache.orphan-file", "cache.missing-file", "cache.stray-temp"}


def _write_unchecked(store: ClipStore, clip_id: str, **keyframe_changes: object) -> None:
    clip = make_clip(9, clip_id=clip_id)
    kf = Keyframes.unchecked(**{f.name: getattr(clip.keyframes, f.name) for f in dataclasses.fields(Keyframes)}
                             | keyframe_changes)
    bad = type(clip).unchecked(**{f.name: getattr(clip, f.name) for f in dataclasses.fields(clip)}
                               | {"keyframes": kf})
    store.commit([store.write_clip(bad)])


def test_data_model_rules_are_reported(small_cache: ClipStore) -> None:
    t = make_clip(9).keyframes.timestamp_ns.copy()
    t[4] = t[2]
    _write_unchecked(small_cache, "bad-time", timestamp_ns=t)
    p = make_clip(9).keyframes.ego_translation_m.copy()
    p[1, 0] = np.nan
    _write_unchecked(small_cache, "bad-pose", ego_translation_m=p)
    findings, _ = validate_cache(str(small_cache.root))
    by_clip = {(f.record, f.rule) for f in findings}
    assert ("bad-time", "clip.non-monotonic-time") in by_clip
    assert ("bad-pose", "clip.nan-pose") in by_clip


def test_empty_clip_is_reported(small_cache: ClipStore) -> None:
    clip = make_clip(4, clip_id="empty", n_frames=1, agents_per_frame=0, n_cameras=0)
    kf = Keyframes.unchecked(timestamp_ns=np.zeros(0, np.int64), token=np.zeros(0, "<U1"),
                             ego_translation_m=np.zeros((0, 3)), ego_rotation_wxyz=np.zeros((0, 4)), extra={})
    cams = dataclasses.replace(clip.cameras).empty(0)
    bad = type(clip).unchecked(**{f.name: getattr(clip, f.name) for f in dataclasses.fields(clip)}
                               | {"keyframes": kf, "cameras": cams})
    small_cache.commit([small_cache.write_clip(bad)])
    assert ("empty", "clip.empty") in {(f.record, f.rule) for f in validate_cache(str(small_cache.root))[0]}


def _table_rows(output: str) -> dict[str, list[str]]:
    """Body rows of the rich tables in ``output``: first cell -> the other cells."""
    rows = {}
    for line in output.splitlines():
        if line.startswith("│"):
            cells = [c.strip() for c in line.strip("│").split("│")]
            rows[cells[0]] = cells[1:]
    return rows


def test_info_prints_tables(small_cache: ClipStore) -> None:
    # Expected values from the clips the fixture wrote (make_clip(0..2)), not from the index info reads.
    clips = [make_clip(s) for s in range(3)]
    r = runner.invoke(app, ["info", str(small_cache.root)])
    assert r.exit_code == 0, r.output
    rows = _table_rows(r.output)
    minutes = sum(int(c.keyframes.timestamp_ns[-1] - c.keyframes.timestamp_ns[0]) for c in clips) * 1e-9 / 60
    assert rows["synthetic"] == ["3", str(sum(c.n_frames for c in clips)), str(sum(len(c.ego) for c in clips)),
                                 str(sum(len(c.agents) for c in clips)), str(sum(len(c.map) for c in clips)),
                                 f"{minutes:.1f} min"]
    per_class = Counter(str(x) for c in clips for x in c.agents.category)
    assert {k: v for k, v in rows.items() if k in per_class} == {k: [str(n)] for k, n in per_class.items()}
    assert "all" not in rows  # one source: no total row


def test_info_on_missing_cache_is_one_line_exit_2(tmp_path: Path) -> None:
    r = runner.invoke(app, ["info", str(tmp_path / "nope")])
    assert r.exit_code == 2
    assert r.output.strip().count("\n") == 0 and "index.parquet is missing" in r.output


EXPECTED_COLUMNS = {
    "frames": ["clip_id", "frame_index", "timestamp_ns", "token", "ego_x_m", "ego_y_m", "ego_z_m", "ego_qw",
               "ego_qx", "ego_qy", "ego_qz", "ego_yaw_rad"],
    "ego": ["clip_id", "timestamp_ns", "x_m", "y_m", "z_m", "qw", "qx", "qy", "qz", "yaw_rad", "vx_mps", "vy_mps",
            "speed_mps"],
    "agents": ["clip_id", "frame_index", "token", "track_id", "category", "source_category", "x_m", "y_m", "z_m",
               "length_m", "width_m", "height_m", "yaw_rad", "qw", "qx", "qy", "qz", "vx_mps", "vy_mps",
               "num_lidar_pts", "num_radar_pts", "attribute"],
    "cameras": ["clip_id", "frame_index", "camera", "image_path", "timestamp_ns", "fx", "fy", "cx", "cy"],
    "map": ["clip_id", "element_id", "kind", "points"],
}


@pytest.mark.parametrize("table", list(EXPECTED_COLUMNS))
def test_export_columns_and_values(small_cache: ClipStore, tmp_path: Path, table: str) -> None:
    out = tmp_path / f"{table}.parquet"
    r = runner.invoke(app, ["export", str(small_cache.root), "--table", table, "--out", str(out)])
    assert r.exit_code == 0, r.output
    df = pq.read_table(out).to_pandas()
    names = list(df.columns)
    assert names[: len(EXPECTED_COLUMNS[table])] == EXPECTED_COLUMNS[table]
    clips = [make_clip(s) for s in range(3)]
    if table == "agents":
        assert len(df) == 120
        c = clips[1].agents
        sub = df[df.clip_id == "synthetic-0001"]
        np.testing.assert_array_equal(sub[["length_m", "width_m", "height_m"]].to_numpy(), c.size_m)
        assert list(sub.token.iloc[:5]) == [clips[1].keyframes.token[0]] * 5
    if table == "frames":
        np.testing.assert_array_equal(df.ego_x_m.to_numpy()[:8], clips[0].keyframes.ego_translation_m[:, 0])
    if table == "ego":
        v = clips[0].ego.velocity_mps
        np.testing.assert_allclose(df.speed_mps.to_numpy()[: len(v)], np.hypot(v[:, 0], v[:, 1]))
    if table == "cameras":
        assert len(df) == 3 * (8 * 2 - 1)  # one invalid image per clip is not exported
    if table == "map":
        assert [len(p) for p in df.points[:6]] == list(np.diff(clips[0].map.point_offsets))


def test_export_rejects_unknown_table(small_cache: ClipStore, tmp_path: Path) -> None:
    r = runner.invoke(app, ["export", str(small_cache.root), "--table", "nope", "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and not (tmp_path / "x").exists()


def _documented_commands() -> set[str]:
    """The ``hipad-data`` commands that the README's CLI reference documents (``### `hipad-data CMD ...`)."""
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    return {m.group(1) for m in re.finditer(r"^### `hipad-data ([a-z0-9-]+)", readme, re.M)}


@pytest.mark.parametrize("script", ["hipad-data", "hipad-eval"])
def test_console_scripts_help(script: str) -> None:
    exe = Path(sys.executable).parent / script
    r = subprocess.run([str(exe), "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.lstrip().startswith(f"Usage: {script} "), r.stdout
    if script == "hipad-data":  # every command the README documents is installed, and nothing undocumented
        listed = {m.group(1) for m in re.finditer(r"^│ ([a-z][a-z0-9-]+) ", r.stdout, re.M)}
        assert listed == _documented_commands(), (listed, _documented_commands())
    else:  # one command: its options are listed directly
        assert "--closed-loop" in r.stdout and "--pred" in r.stdout
