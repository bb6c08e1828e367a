"""The conversion driver: resume, overwrite, failures, keep-going, parallel == serial, SIGKILL recovery."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hipad_data.cache import ClipStore
from hipad_data.converters.driver import run_conversion
from hipad_data.errors import ConversionError, HipadInputError
from hipad_data.testing.synthetic_source import SeedUnit, convert_seed


def _files(root: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((root / "clips").iterdir())}


def test_converts_and_resumes(tmp_path: Path) -> None:
    units = [SeedUnit(i) for i in range(4)]
    r1 = run_conversion(convert_seed, units, tmp_path, executor="serial")
    assert sorted(r1.converted) == [u.clip_id for u in units] and r1.skipped == []
    r2 = run_conversion(convert_seed, units, tmp_path, executor="serial")
    assert r2.converted == [] and sorted(r2.skipped) == [u.clip_id for u in units]
    r3 = run_conversion(convert_seed, units, tmp_path, executor="serial", overwrite=True)
    assert len(r3.converted) == 4


def test_changed_input_is_reconverted(tmp_path: Path) -> None:
    run_conversion(convert_seed, [SeedUnit(0), SeedUnit(1)], tmp_path, executor="serial")
    r = run_conversion(convert_seed, [SeedUnit(0), SeedUnit(1, n_frames=5)], tmp_path, executor="serial")
    assert r.converted == ["synthetic-0001"] and r.skipped == ["synthetic-0000"]
    assert ClipStore(tmp_path).read("synthetic-0001").n_frames == 5


def test_first_failure_stops_and_leaves_nothing_for_it(tmp_path: Path) -> None:
    units = [SeedUnit(0), SeedUnit(1, fail=True), SeedUnit(2)]
    with pytest.raises(ConversionError, match=r"seed1.json: record synthetic-0001: field x: synthetic failure"):
        run_conversion(convert_seed, units, tmp_path, executor="serial")
    assert sorted(ClipStore(tmp_path).rows()) == ["synthetic-0000"]
    assert sorted(_files(tmp_path)) == ["synthetic-0000.arrow"]


def test_keep_going_collects_failures(tmp_path: Path) -> None:
    units = [SeedUnit(0), SeedUnit(1, fail=True), SeedUnit(2, crash=True), SeedUnit(3)]
    r = run_conversion(convert_seed, units, tmp_path, executor="serial", keep_going=True)
    assert sorted(r.converted) == ["synthetic-0000", "synthetic-0003"]
    assert [(f.clip_id, f.is_input_error) for f in r.failed] == [("synthetic-0001", True), ("synthetic-0002", False)]
    assert "RuntimeError: synthetic bug" in r.failed[1].message and "Traceback" in r.failed[1].detail


def test_duplicate_clip_ids_are_rejected(tmp_path: Path) -> None:
    with pytest.raises(HipadInputError, match="same clip id"):
        run_conversion(convert_seed, [SeedUnit(0), SeedUnit(0)], tmp_path, executor="serial")


def test_process_pool_equals_serial(tmp_path: Path) -> None:
    units = [SeedUnit(i) for i in range(5)]
    run_conversion(convert_seed, units, tmp_path / "a", executor="serial")
    run_conversion(convert_seed, units, tmp_path / "b", workers=2)
    assert _files(tmp_path / "a") == _files(tmp_path / "b")
    assert ClipStore(tmp_path / "a").rows() == ClipStore(tmp_path / "b").rows()


def test_sigkill_midway_then_resume_equals_uninterrupted(tmp_path: Path) -> None:
    killed, clean = tmp_path / "killed", tmp_path / "clean"
    cmd = [sys.executable, str(Path(__file__).with_name("driver_harness.py")), "--clips", "8", "--sleep", "0.4"]
    proc = subprocess.Popen([*cmd, str(killed)], start_new_session=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        done = list((killed / "clips").glob("*.arrow")) if (killed / "clips").exists() else []
        if len(done) >= 3:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = len(list((killed / "clips").glob("*.arrow")))
    assert 3 <= partial < 8, "the kill must land midway"
    subprocess.run([*cmd, str(killed)], check=True, capture_output=True)
    subprocess.run([*cmd, str(clean)], check=True, capture_output=True)
    assert _files(killed) == _files(clean)
    assert ClipStore(killed).rows() == ClipStore(clean).rows()
    leftovers = [p.name for p in killed.rglob("*") if ".tmp-" in p.name]
    assert leftovers == []


def test_stray_temp_files_are_cleaned(tmp_path: Path) -> None:
    run_conversion(convert_seed, [SeedUnit(0)], tmp_path, executor="serial")
    (tmp_path / "clips" / ".synthetic-0001.arrow.tmp-999").write_bytes(b"partial")
    r = run_conversion(convert_seed, [SeedUnit(0), SeedUnit(1)], tmp_path, executor="serial")
    assert r.stale_temp_files_removed == 1 and r.converted == ["synthetic-0001"]
