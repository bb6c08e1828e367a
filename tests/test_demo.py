"""``hipad-data demo`` runs end to end and leaves every promised output."""

from __future__ import annotations

from pathlib import Path

import pyarrow.parquet as pq
from typer.testing import CliRunner

from hipad_data.cli.data_app import app


def test_demo_end_to_end(tmp_path: Path) -> None:
    r = CliRunner().invoke(app, ["demo", "--out", str(tmp_path), "--scenes", "2", "--samples-per-scene", "12",
                                 "--workers", "1"])
    assert r.exit_code == 0, r.output
    assert "every check passes" in r.output
    assert all(f"│ {s}" in r.output for s in ("bench2drive", "mcap", "nuscenes")), r.output  # the info table
    gt = pq.read_table(tmp_path / "GT.parquet")
    # 2 nuScenes scenes, 1 Bench2Drive clip, 1 MCAP clip (the first nuScenes scene through export-mcap)
    assert gt.num_rows == 24 + 40 + 12 and "spatial_2m" in gt.column_names
    assert set(gt.column("source_command").to_pylist()) == {-1, 4}  # Bench2Drive keeps its own command
    assert len(list((tmp_path / "bev").glob("*.png"))) == 4
    assert len(list((tmp_path / "nuscenes" / "samples" / "CAM_FRONT").glob("*.jpg"))) == 24
    report = __import__("json").loads((tmp_path / "eval" / "gt-noise.report.json").read_text())
    assert 0 < report["detection"]["mAP"] <= 1 and report["planning"]["L2"]["avg"] >= 0
    assert (tmp_path / "eval" / "stationary.report.json").exists()
    for table in ("frames", "agents", "map"):
        assert pq.read_table(tmp_path / f"{table}.parquet").num_rows > 0
    # A second run resumes: the converted clips are already complete.
    r = CliRunner().invoke(app, ["demo", "--out", str(tmp_path), "--scenes", "2", "--samples-per-scene", "12",
                                 "--workers", "1", "--no-with-images"])
    # nuScenes units are fingerprinted by content (unchanged: skipped); Bench2Drive ones by file size and mtime,
    # and the demo rewrites those files (reconverted).
    assert r.exit_code == 0 and "(2 already complete)" in r.output, r.output
