"""The paths a command reads and writes, tried as a new user would: a missing ``--out`` folder, a file where a
folder is expected, a missing or non-parquet ``--gt``, a full disk. Each gives one line naming the path and the
option, exit code 2, and nothing on disk; output locations are checked before any computation."""

from __future__ import annotations

import errno
import os
from collections.abc import Callable
from pathlib import Path

import pytest
from cli_checks import assert_nothing_written, assert_one_error_line, files_under
from typer.testing import CliRunner

from hipad_data.cache import ClipStore
from hipad_data.cli.data_app import app as data_app
from hipad_data.cli.eval_app import app as eval_app
from hipad_data.metrics.baselines import make_baseline

runner = CliRunner()


@pytest.fixture(scope="module")
def preds(nuscenes_cache: ClipStore, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("preds") / "stationary.json"
    make_baseline("stationary", nuscenes_cache.root, path)
    return path


def _forbid(monkeypatch: pytest.MonkeyPatch, target: str) -> None:
    """Make ``target`` (module.function) fail the test if called: the command must stop before computing."""
    def boom(*_: object, **__: object) -> None:
        raise AssertionError(f"{target} ran although an output location is bad")

    module, name = target.rsplit(".", 1)
    monkeypatch.setattr(__import__(module, fromlist=[name]), name, boom)


# (case id, args builder (cache, preds, tmp) -> (argv, file, field, words), the function that must not run)
EvalCase = Callable[[Path, Path, Path], tuple[list[str], Path, str, tuple[str, ...]]]
EVAL_CASES: dict[str, EvalCase] = {
    "out-missing-folder": lambda c, p, t: (["--out", str(t / "nope" / "report.json")], t / "nope" / "report.json",
                                           "--out", ("does not exist",)),
    "out-is-a-folder": lambda c, p, t: (["--out", str(t)], t, "--out", ("is a folder",)),
    "out-is-the-predictions": lambda c, p, t: (["--out", str(p)], p, "--out", ("is also an input",)),
    "csv-is-a-file": lambda c, p, t: (["--csv", str(p)], p, "--csv", ("not a folder",)),
    "csv-under-a-file": lambda c, p, t: (["--csv", str(p / "tables")], p / "tables", "--csv", ("not a folder",)),
    "gt-missing": lambda c, p, t: (["--gt", str(t / "GT.parquet")], t / "GT.parquet", "--gt", ("no such",)),
    "gt-is-a-folder": lambda c, p, t: (["--gt", str(t)], t, "--gt", ("is a folder",)),
    "gt-not-parquet": lambda c, p, t: (["--gt", str(p)], p, "--gt", ("not a parquet file",)),
    "pred-missing": lambda c, p, t: (["--pred", str(t / "x.json")], t / "x.json", "--pred", ("no such",)),
    "config-missing": lambda c, p, t: (["--config", str(t / "d.json")], t / "d.json", "--config", ("no such",)),
}


@pytest.mark.parametrize("case", list(EVAL_CASES))
def test_eval_paths_checked_before_evaluating(case: str, nuscenes_cache: ClipStore, preds: Path, tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    _forbid(monkeypatch, "hipad_data.metrics.open_loop.evaluate_open_loop")
    extra, file, field, words = EVAL_CASES[case](nuscenes_cache.root, preds, tmp_path)
    argv = ["--pred", str(preds), "--cache", str(nuscenes_cache.root), *extra]
    before = files_under(tmp_path, preds.parent)
    r = runner.invoke(eval_app, argv)
    assert_one_error_line(r, *words, file=file, field=field)
    assert_nothing_written(before, tmp_path, preds.parent)


def test_eval_full_disk_is_one_line_and_leaves_nothing(nuscenes_cache: ClipStore, preds: Path, tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    def full(_fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)  # the atomic writer fsyncs before renaming: a full disk shows there
    out = tmp_path / "report.json"
    before = files_under(tmp_path)
    r = runner.invoke(eval_app, ["--pred", str(preds), "--cache", str(nuscenes_cache.root), "--metrics",
                                 "planning", "--out", str(out)])
    assert_one_error_line(r, "No space left on device", file=out, field="--out")
    assert_nothing_written(before, tmp_path)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_output_folder(nuscenes_cache: ClipStore, preds: Path, tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        r = runner.invoke(eval_app, ["--pred", str(preds), "--cache", str(nuscenes_cache.root), "--out",
                                     str(ro / "r.json")])
        assert_one_error_line(r, "not writable", file=ro / "r.json", field="--out")
        assert not list(ro.iterdir())
    finally:
        ro.chmod(0o755)


DataCase = Callable[[Path, Path], tuple[list[str], Path, str, str]]
DATA_CASES: dict[str, tuple[DataCase, str]] = {
    "gen-gt-out-missing-folder": (lambda c, t: (
        ["gen-gt", "--cache", str(c), "--out", str(t / "nope" / "GT.parquet")], t / "nope" / "GT.parquet",
        "--out", "does not exist"), "hipad_data.gt.generate_gt"),
    "gen-gt-out-is-a-folder": (lambda c, t: (["gen-gt", "--cache", str(c), "--out", str(t)], t, "--out",
                                             "is a folder"), "hipad_data.gt.generate_gt"),
    "gen-gt-config-missing": (lambda c, t: (
        ["gen-gt", "--cache", str(c), "--out", str(t / "GT.parquet"), "--config", str(t / "gt.toml")],
        t / "gt.toml", "--config", "no such"), "hipad_data.gt.generate_gt"),
    "export-out-missing-folder": (lambda c, t: (
        ["export", str(c), "--table", "frames", "--out", str(t / "nope" / "f.parquet")], t / "nope" / "f.parquet",
        "--out", "does not exist"), "hipad_data.cli.cache_commands.export_table"),
    "baseline-out-missing-folder": (lambda c, t: (
        ["baseline", "--kind", "stationary", "--cache", str(c), "--out", str(t / "nope" / "p.json")],
        t / "nope" / "p.json", "--out", "does not exist"), "hipad_data.metrics.baselines.make_baseline"),
    "baseline-gt-missing": (lambda c, t: (
        ["baseline", "--kind", "stationary", "--cache", str(c), "--out", str(t / "p.json"), "--gt",
         str(t / "GT.parquet")], t / "GT.parquet", "--gt", "no such"), "hipad_data.metrics.baselines.make_baseline"),
    "export-mcap-out-is-a-file": (lambda c, t: (
        ["export-mcap", str(c), "--out", str(c / "index.parquet")], c / "index.parquet", "--out",
        "not a folder"), "hipad_data.export.mcap.export_mcap"),
    "export-mcap-gt-missing": (lambda c, t: (
        ["export-mcap", str(c), "--out", str(t / "logs"), "--gt", str(t / "GT.parquet")], t / "GT.parquet",
        "--gt", "no such"), "hipad_data.export.mcap.export_mcap"),
    "convert-out-is-a-file": (lambda c, t: (
        ["convert", "bench2drive", "--root", str(t), "--out", str(c / "index.parquet")], c / "index.parquet",
        "--out", "not a folder"), "hipad_data.converters.registry.converter"),
    "demo-out-is-a-file": (lambda c, t: (["demo", "--out", str(c / "index.parquet")], c / "index.parquet", "--out",
                                         "not a folder"), "hipad_data.cli.demo_command._run_demo"),
}


@pytest.mark.parametrize("case", list(DATA_CASES))
def test_data_paths_checked_before_computing(case: str, small_cache: ClipStore, tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    build, target = DATA_CASES[case]
    _forbid(monkeypatch, target)
    argv, file, field, words = build(small_cache.root, tmp_path)
    before = files_under(tmp_path, small_cache.root)
    r = runner.invoke(data_app, argv)
    assert_one_error_line(r, words, file=file, field=field)
    assert_nothing_written(before, tmp_path, small_cache.root)


def test_gen_gt_full_disk_leaves_no_gt_file(small_cache: ClipStore, tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    import pyarrow.parquet as pq

    real = pq.write_table

    def full(table: object, where: object, *a: object, **k: object) -> None:
        real(table, where, *a, **k)  # the temp file is written, then the disk is full
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(pq, "write_table", full)
    out = tmp_path / "GT.parquet"
    before = files_under(tmp_path)
    r = runner.invoke(data_app, ["gen-gt", "--cache", str(small_cache.root), "--out", str(out)])
    assert_one_error_line(r, "No space left on device", file=out, field="--out")
    assert_nothing_written(before, tmp_path)


def test_convert_full_disk_is_one_line_and_leaves_no_clip(synth_nuscenes, tmp_path: Path,  # type: ignore[no-untyped-def]
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    def full(_fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    root, specs = synth_nuscenes
    monkeypatch.setattr(os, "fsync", full)
    out = tmp_path / "cache"
    r = runner.invoke(data_app, ["convert", "nuscenes", "--dataroot", str(root), "--version", "v1.0-mini", "--out",
                                 str(out), "--scenes", specs[0].name, "--no-map", "--executor", "serial"])
    assert_one_error_line(r, "No space left on device", file=out)
    assert not list(out.rglob("*.arrow")) and not [p for p in out.rglob("*") if ".tmp" in p.name]
