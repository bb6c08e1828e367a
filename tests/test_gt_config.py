"""GTConfig: mode fields are enums, every field is checked on construction, and each bad ``gen-gt --config``
value is one line naming the file and the field, exit 2, nothing written."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from hipad_data.cache.store import ClipStore
from hipad_data.cli.data_app import app
from hipad_data.errors import HipadInputError
from hipad_data.gt import GTConfig, SpatialSpec, TemporalSpec, load_config
from hipad_data.gt.config import Frame, Preset, SpatialMode

runner = CliRunner()

T2 = '[[temporal]]\nname = "temporal_2hz"\nhz = 2.0\nn = 6\n'
T5 = '[[temporal]]\nname = "temporal_5hz"\nhz = 5.0\nn = 6\n'

# (TOML text, the field the error must name). Each value is wrong in type or range; the comment says why.
BAD = [
    ('max_gap_s = "x"\n', "max_gap_s"),  # issue 11: a string
    ("max_gap_s = -1.0\n", "max_gap_s"),  # issue 11: exited 0 with every point invalid
    ("agent_future_hz = 0.0\n", "agent_future_hz"),  # issue 11: exited 0 with every point invalid
    ("style_bins_mps = []\n", "style_bins_mps"),  # issue 11: no bin
    ("max_gap_s = 0.0\n", "max_gap_s"),  # a gap of 0 s invalidates every point
    ("max_gap_s = nan\n", "max_gap_s"),
    ("agent_max_gap_s = inf\n", "agent_max_gap_s"),
    ("command_lateral_m = true\n", "command_lateral_m"),  # bool where a number is expected
    ("nearest_tolerance = 0\n", "nearest_tolerance"),
    ("nearest_min_offset_m = -0.1\n", "nearest_min_offset_m"),
    ("style_epsilon_s = -1e-4\n", "style_epsilon_s"),
    ("agent_future_steps = 0\n", "agent_future_steps"),
    ("agent_future_steps = 12.5\n", "agent_future_steps"),
    ("agent_future_steps = true\n", "agent_future_steps"),
    ('spatial_mode = "arcs"\n', "spatial_mode"),
    ('frame = "world"\n', "frame"),
    ('preset = "bevformer"\n', "preset"),
    ("as_offsets = 1\n", "as_offsets"),
    ('style_bins_mps = "0.4"\n', "style_bins_mps"),
    ("style_bins_mps = [0.0, 3.0, 0.4]\n", "style_bins_mps"),  # not increasing
    ("style_bins_mps = [0.0, 0.4, 0.4]\n", "style_bins_mps"),  # an empty bin
    ("style_bins_mps = [-1.0, 0.4, 3.0]\n", "style_bins_mps[0]"),
    ('style_bins_mps = [0.0, "slow", 3.0]\n', "style_bins_mps[1]"),
    ('style_names = ["parking", "normal"]\n', "style_names"),  # 2 names for 3 bins
    ('style_names = ["a", "a", "b"]\n', "style_names"),
    ('style_names = ["a", "", "b"]\n', "style_names[1]"),
    ('style_source = "temporal_10hz"\n', "style_source"),  # not a configured temporal granularity
    ('command_source = "spatial_2m"\n', "command_source"),  # spatial, not temporal
    ("command_source = 5\n", "command_source"),
    ("temporal = []\n", "temporal"),  # style and command need one
    ("temporal = 5\n", "temporal"),
    ("temporal = [5]\n", "temporal[0]"),
    (T2 + T5.replace("n = 6", "n = 0"), "temporal[1].n"),
    (T2.replace("n = 6", "n = 6.0") + T5, "temporal[0].n"),
    (T2.replace("n = 6", "n = true") + T5, "temporal[0].n"),
    (T2.replace("hz = 2.0", 'hz = "2"') + T5, "temporal[0].hz"),
    (T2.replace("hz = 2.0", "hz = -2.0") + T5, "temporal[0].hz"),
    (T2.replace('"temporal_2hz"', '""') + T5, "temporal[0].name"),
    (T2.replace('"temporal_2hz"', "7") + T5, "temporal[0].name"),
    (T2.replace("n = 6\n", "") + T5, "temporal[0].n"),  # missing key
    (T2 + "step_s = 0.5\n" + T5, "temporal[0].step_s"),  # unknown key
    (T2 + T2 + T5, "temporal/spatial"),  # duplicate names
    (T2 + T5 + '[[spatial]]\nname = "temporal_5hz"\nspacing_m = 2.0\nn = 6\n', "temporal/spatial"),
    (T2 + T5 + '[[spatial]]\nname = "token"\nspacing_m = 2.0\nn = 6\n', "temporal/spatial"),  # a GT column
    (T2 + T5 + '[[spatial]]\nname = "s"\nspacing_m = -2.0\nn = 6\n', "spatial[0].spacing_m"),
    (T2 + T5 + '[[spatial]]\nname = "s"\nspacing_m = 0.0\nn = 6\n', "spatial[0].spacing_m"),
    (T2 + T5 + '[[spatial]]\nname = "s"\nspacing_m = 2.0\nn = -1\n', "spatial[0].n"),
    ("max_gap = 1.0\n", "max_gap"),  # unknown key
]


@pytest.mark.parametrize(("text", "field"), BAD, ids=[f"{f}:{t.splitlines()[-1]}" for t, f in BAD])
def test_bad_config_value_is_one_line_exit_2_nothing_written(text: str, field: str, small_cache: ClipStore,
                                                            tmp_path: Path) -> None:
    cfg = tmp_path / "gt.toml"
    cfg.write_text(text)
    out_dir = tmp_path / "gt"
    out_dir.mkdir()
    r = runner.invoke(app, ["gen-gt", "--cache", str(small_cache.root), "--out", str(out_dir / "GT.parquet"),
                            "--config", str(cfg)])
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"error: {cfg}: field {field}: "), r.output
    assert list(out_dir.iterdir()) == []


@pytest.mark.parametrize(("text", "line"), [
    ('max_gap_s = "x"\n', "field max_gap_s: must be a finite number > 0 (s), got 'x'"),
    ("max_gap_s = -1.0\n", "field max_gap_s: must be a finite number > 0 (s), got -1.0"),
    ("agent_future_hz = 0.0\n", "field agent_future_hz: must be a finite number > 0 (Hz), got 0.0"),
    ("style_bins_mps = []\n", "field style_bins_mps: must be a non-empty list of finite speeds >= 0 (m/s), got []"),
])
def test_issue_bullets_exact_line(text: str, line: str, small_cache: ClipStore, tmp_path: Path) -> None:
    cfg = tmp_path / "gt.toml"
    cfg.write_text(text)
    r = runner.invoke(app, ["gen-gt", "--cache", str(small_cache.root), "--out", str(tmp_path / "GT.parquet"),
                            "--config", str(cfg)])
    assert r.exit_code == 2
    assert r.output.strip() == f"error: {cfg}: {line}"
    assert not (tmp_path / "GT.parquet").exists() and not (tmp_path / "GT.agents.parquet").exists()


def test_modes_are_str_enums_that_keep_string_comparisons_and_json() -> None:
    cfg = GTConfig(spatial_mode="nearest", frame="lidar", preset="vad")  # type: ignore[arg-type]
    assert cfg.spatial_mode is SpatialMode.NEAREST and cfg.spatial_mode == "nearest"
    assert cfg.frame is Frame.LIDAR and f"{cfg.frame} frame" == "lidar frame"
    assert cfg.preset is Preset.SPARSEDRIVE  # vad and uniad build the same GT: stored as sparsedrive
    assert GTConfig(preset="").preset is None and GTConfig().effective_frame is Frame.EGO  # type: ignore[arg-type]
    assert cfg.effective_frame is Frame.LIDAR
    doc = json.loads(cfg.to_json())
    assert (doc["spatial_mode"], doc["frame"], doc["preset"]) == ("nearest", "lidar", "sparsedrive")
    assert json.loads(GTConfig().to_json())["preset"] is None


def test_construction_checks_every_field() -> None:
    with pytest.raises(HipadInputError, match="must be a finite number > 0") as e:
        GTConfig(max_gap_s=-1.0)
    assert e.value.field == "max_gap_s" and e.value.file == ""
    with pytest.raises(HipadInputError) as e:
        dataclasses.replace(GTConfig(), agent_future_hz=math.nan)  # replace runs the same checks
    assert e.value.field == "agent_future_hz"
    with pytest.raises(HipadInputError) as e:
        TemporalSpec("t", 2.0, 0)
    assert e.value.field == "n"
    with pytest.raises(HipadInputError) as e:
        SpatialSpec("s", True, 6)  # type: ignore[arg-type]
    assert e.value.field == "spacing_m"
    with pytest.raises(HipadInputError) as e:
        GTConfig(temporal=(("t", 2.0, 6),))  # type: ignore[arg-type]
    assert e.value.field == "temporal[0]"
    # numpy scalars and ints are numbers; lists become tuples; TOML integers become floats where floats are meant
    cfg = GTConfig(max_gap_s=np.float64(0.5), agent_future_steps=np.int64(4), style_bins_mps=[0, 1, 2])  # type: ignore[arg-type]
    assert cfg.max_gap_s == 0.5 and type(cfg.max_gap_s) is float and cfg.agent_future_steps == 4
    assert cfg.style_bins_mps == (0.0, 1.0, 2.0) and all(type(b) is float for b in cfg.style_bins_mps)
    assert GTConfig().validate() == GTConfig()


def test_style_and_command_source_name_a_configured_temporal_granularity(tmp_path: Path) -> None:
    p = tmp_path / "gt.toml"
    p.write_text('style_source = "t10"\ncommand_source = "t10"\n[[temporal]]\nname = "t10"\nhz = 10\nn = 30\n')
    cfg = load_config(p)
    assert cfg.temporal == (TemporalSpec("t10", 10.0, 30),) and cfg.style_source == cfg.command_source == "t10"
    with pytest.raises(HipadInputError, match=r"the name of a temporal granularity \(t10\)") as e:
        dataclasses.replace(cfg, command_source="temporal_2hz")
    assert e.value.field == "command_source"


def test_cli_enum_options(small_cache: ClipStore, tmp_path: Path) -> None:
    out = tmp_path / "GT.parquet"
    r = runner.invoke(app, ["gen-gt", "--cache", str(small_cache.root), "--out", str(out), "--spatial-mode",
                            "nearest", "--preset", "uniad", "--no-agents"])
    assert r.exit_code == 0, r.output
    assert "lidar frame" in r.output and "spatial nearest, preset sparsedrive" in r.output
    meta = json.loads(pq.ParquetFile(out).schema_arrow.metadata[b"hipad.gt_config"])
    assert (meta["spatial_mode"], meta["preset"], meta["frame"]) == ("nearest", "sparsedrive", "ego")
    r = runner.invoke(app, ["gen-gt", "--cache", str(small_cache.root), "--out", str(tmp_path / "x.parquet"),
                            "--frame", "world"])
    text = " ".join(r.output.replace("│", " ").split())
    assert r.exit_code == 2 and "'world' is not one of 'ego', 'lidar'" in text, r.output
    assert not (tmp_path / "x.parquet").exists()
