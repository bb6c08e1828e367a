"""``hipad-eval open-loop`` / ``closed-loop`` equal the wave-1 forms ``--pred`` / ``--closed-loop`` byte for byte,
and the library writes the report and the ``--csv`` tables (issue 12, item 6)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from hipad_data.cache.store import ClipStore
from hipad_data.cli.eval_app import app
from hipad_data.metrics.baselines import make_baseline
from hipad_data.metrics.report_files import report_bytes, write_tables

runner = CliRunner()
FIXTURES = Path(os.environ["HIPAD_REFERENCE_DIR"]) / "bench2drive" if os.environ.get("HIPAD_REFERENCE_DIR") else None


def _run(argv: list[str]) -> None:
    r = runner.invoke(app, argv)
    assert r.exit_code == 0, r.output


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_open_loop_subcommand_equals_the_wave1_form(nuscenes_cache: ClipStore, tmp_path: Path) -> None:
    preds = tmp_path / "preds.json"
    make_baseline("gt-noise", nuscenes_cache.root, preds, None, source="nuscenes")
    common = ["--pred", str(preds), "--cache", str(nuscenes_cache.root), "--protocol", "uniad"]
    _run([*common, "--out", str(tmp_path / "a.json"), "--csv", str(tmp_path / "a")])
    _run(["open-loop", *common, "--out", str(tmp_path / "b.json"), "--csv", str(tmp_path / "b")])
    a, b = (tmp_path / "a.json").read_bytes(), (tmp_path / "b.json").read_bytes()
    assert a == b and b'"protocol": "uniad"' in a
    assert _files(tmp_path / "a") == _files(tmp_path / "b")
    assert {"planning_per_sample.csv", "detection_boxes.parquet"} <= set(_files(tmp_path / "b"))


@pytest.mark.skipif(FIXTURES is None, reason="HIPAD_REFERENCE_DIR unset (the public Bench2Drive result files)")
def test_closed_loop_subcommand_equals_the_wave1_form(tmp_path: Path) -> None:
    assert FIXTURES is not None
    results, routes = FIXTURES / "VAD.json", FIXTURES / "bench2drive220.xml"
    _run(["--closed-loop", str(results), "--routes", str(routes), "--out", str(tmp_path / "a.json"),
          "--csv", str(tmp_path / "a")])
    _run(["closed-loop", str(results), "--routes", str(routes), "--out", str(tmp_path / "b.json"),
          "--csv", str(tmp_path / "b")])
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    assert _files(tmp_path / "a") == _files(tmp_path / "b")
    rows = pd.read_csv(tmp_path / "b" / "closed_loop_per_route.csv")
    n_records = len(json.loads(results.read_text())["_checkpoint"]["records"])
    assert len(rows) == n_records == 213  # one row per record of the VAD results (7 of the 220 routes have none)


def test_options_before_a_subcommand_are_refused(tmp_path: Path) -> None:
    r = runner.invoke(app, ["--out", str(tmp_path / "r.json"), "closed-loop", str(tmp_path)])
    assert r.exit_code == 2
    assert "put the options after the subcommand: hipad-eval closed-loop --out" in " ".join(r.output.split())


def test_no_mode_is_a_one_line_error() -> None:
    r = runner.invoke(app, [])
    assert r.exit_code == 2 and "give --pred and --cache" in r.output


def test_write_tables_columns_and_rows(tmp_path: Path) -> None:
    written = write_tables({"cols": {"a": [1, 2], "b": ["x", "y"]}, "rows": [{"a": 3, "b": "z"}]}, tmp_path / "t")
    assert [p.name for p in written] == ["cols.parquet", "cols.csv", "rows.parquet", "rows.csv"]
    assert (tmp_path / "t" / "cols.csv").read_text() == "a,b\n1,x\n2,y\n"
    assert pd.read_parquet(tmp_path / "t" / "rows.parquet").to_dict("records") == [{"a": 3, "b": "z"}]
    assert not [p for p in (tmp_path / "t").iterdir() if ".tmp-" in p.name]


def test_report_bytes_writes_nan_as_null() -> None:
    assert report_bytes({"x": float("nan"), "y": (1.5, 2)}) == b'{\n  "x": null,\n  "y": [\n    1.5,\n    2\n  ]\n}'
