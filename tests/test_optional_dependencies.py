"""A core install (no extras) scores what needs no extra and says in one line what does: OpenCV ([images])
rasterises the stp3 / uniad / bevplanner grids and the road-boundary rate."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hipad_data.cache import ClipStore
from hipad_data.cli.eval_app import app as eval_app


@pytest.fixture
def no_opencv(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "cv2", None)  # `import cv2` now raises ImportError


@pytest.fixture(scope="module")
def stationary(nuscenes_cache: ClipStore, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from hipad_data.metrics.baselines import make_baseline

    path = tmp_path_factory.mktemp("optional") / "stationary.json"
    make_baseline("stationary", nuscenes_cache.root, path)
    return path


def test_sparsedrive_without_opencv_skips_the_boundary_with_a_note(
        no_opencv: None, nuscenes_cache: ClipStore, stationary: Path, tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    r = CliRunner().invoke(eval_app, ["--pred", str(stationary), "--cache", str(nuscenes_cache.root),
                                      "--metrics", "planning", "--out", str(out)])
    assert r.exit_code == 0, r.output
    report = json.loads(out.read_text())
    assert "boundary" not in report["planning"]
    assert any("road-boundary rate was not computed" in n and "hipad-data[images]" in n for n in report["notes"])
    assert "note: planning: the road-boundary rate was not computed" in r.output


@pytest.mark.parametrize("protocol", ["stp3", "uniad", "bevplanner"])
def test_raster_protocols_without_opencv_are_one_line(no_opencv: None, nuscenes_cache: ClipStore,
                                                      stationary: Path, tmp_path: Path, protocol: str) -> None:
    out = tmp_path / "r.json"
    r = CliRunner().invoke(eval_app, ["--pred", str(stationary), "--cache", str(nuscenes_cache.root),
                                      "--metrics", "planning", "--protocol", protocol, "--out", str(out)])
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert lines == [f"error: field --protocol: the {protocol} protocol (a BEV raster drawn with cv2.fillPoly) "
                     f"needs cv2 (pip install 'hipad-data[images]')"], r.output
    assert not out.exists()


def test_with_opencv_the_boundary_is_scored(nuscenes_cache: ClipStore, stationary: Path, tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    r = CliRunner().invoke(eval_app, ["--pred", str(stationary), "--cache", str(nuscenes_cache.root),
                                      "--metrics", "planning", "--out", str(out)])
    assert r.exit_code == 0, r.output
    report = json.loads(out.read_text())
    assert set(report["planning"]["boundary"]) == {"1s", "2s", "3s", "avg"}
    assert not any("road-boundary" in n for n in report["notes"])
