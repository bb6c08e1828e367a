"""``--executor``: an enum that Typer checks; ``ray`` without the ``[ray]`` extra installed, or ``--ray-address``
with another executor, is one line, exit 2, and no command touches its output before saying so. (The Ray backend
itself: tests/test_ray_executor.py.)"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hipad_data.cache.store import ClipStore
from hipad_data.cli.data_app import app
from hipad_data.converters.driver import run_conversion
from hipad_data.errors import HipadInputError
from hipad_data.parallel import ExecutorKind, ProcessExecutor, SerialExecutor, make_executor
from hipad_data.testing.clips import make_clip

runner = CliRunner()
RAY_LINE = "error: field --executor: --executor ray needs ray (pip install 'hipad-data[ray]')"
ADDRESS_LINE = "error: field --ray-address: --ray-address needs --executor ray (not process)"


@pytest.fixture
def no_ray(monkeypatch: pytest.MonkeyPatch) -> None:
    """An installation without the [ray] extra: ``import ray`` fails."""
    monkeypatch.setitem(sys.modules, "ray", None)


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() if p.is_file() else b"<dir>" for p in folder.rglob("*")}


@pytest.fixture
def inputs(tmp_path: Path, synth_nuscenes) -> dict[str, list[str]]:  # type: ignore[no-untyped-def]
    """Valid inputs for every command, so that only the executor can stop it."""
    from hipad_data.testing.bench2drive import generate as b2d

    pytest.importorskip("mcap_protobuf")
    from hipad_data.export.mcap import write_clip_mcap

    b2d(tmp_path / "b2d", tmp_path / "maps", n_frames=4, images=False)
    write_clip_mcap(make_clip(0), tmp_path / "log.mcap")
    return {"nuscenes": ["convert", "nuscenes", "--dataroot", str(synth_nuscenes[0]), "--version", "v1.0-mini"],
            "bench2drive": ["convert", "bench2drive", "--root", str(tmp_path / "b2d"),
                            "--maps", str(tmp_path / "maps")],
            "mcap": ["convert", "mcap", "--input", str(tmp_path / "log.mcap")]}


@pytest.mark.parametrize("command", ["nuscenes", "bench2drive", "mcap"])
@pytest.mark.parametrize(("args", "line"), [(["--executor", "ray"], RAY_LINE),
                                            (["--ray-address", "auto"], ADDRESS_LINE)])
def test_convert_executor_error_is_one_line_and_touches_nothing(command: str, args: list[str], line: str, inputs,  # type: ignore[no-untyped-def]
                                                                small_cache: ClipStore, tmp_path: Path,
                                                                no_ray: None) -> None:
    for out in (tmp_path / "new-cache", small_cache.root):  # a cache to create, and one to resume
        before = _snapshot(out) if out.exists() else None
        r = runner.invoke(app, [*inputs[command], "--out", str(out), *args, "--workers", "2"])
        assert r.exit_code == 2, r.output
        assert [ln for ln in r.output.splitlines() if ln.strip()] == [line]
        if before is None:
            assert not out.exists()
        else:
            assert _snapshot(out) == before  # not even a lock file or a temp-file sweep


def test_gen_gt_executor_ray_is_one_line_and_writes_nothing(small_cache: ClipStore, tmp_path: Path,
                                                            no_ray: None) -> None:
    out = tmp_path / "gt" / "GT.parquet"
    out.parent.mkdir()
    r = runner.invoke(app, ["gen-gt", "--cache", str(small_cache.root), "--out", str(out), "--executor", "ray"])
    assert r.exit_code == 2, r.output
    assert [ln for ln in r.output.splitlines() if ln.strip()] == [RAY_LINE]
    assert list(out.parent.iterdir()) == []
    r = runner.invoke(app, ["gen-gt", "--cache", str(small_cache.root), "--out", str(out), "--executor", "serial"])
    assert r.exit_code == 0 and out.is_file(), r.output


def test_unknown_executor_is_a_usage_error(small_cache: ClipStore, tmp_path: Path) -> None:
    r = runner.invoke(app, ["gen-gt", "--cache", str(small_cache.root), "--out", str(tmp_path / "GT.parquet"),
                            "--executor", "threads"])
    text = " ".join(r.output.replace("│", " ").split())  # rich draws the usage error in a box
    assert r.exit_code == 2 and "'threads' is not one of 'process', 'serial', 'ray'" in text, r.output
    r = runner.invoke(app, ["gen-gt", "--cache", str(small_cache.root), "--out", str(tmp_path / "GT.parquet"),
                            "--ray-address", "auto"])
    assert r.exit_code == 2 and [ln for ln in r.output.splitlines() if ln.strip()] == [ADDRESS_LINE], r.output
    assert not (tmp_path / "GT.parquet").exists()


def test_library_calls_check_the_kind_before_the_cache_exists(tmp_path: Path, no_ray: None) -> None:
    with pytest.raises(HipadInputError, match=r"--executor ray needs ray \(pip install 'hipad-data\[ray\]'\)"):
        run_conversion(lambda u: make_clip(0), [], tmp_path / "cache", executor="ray")
    with pytest.raises(HipadInputError, match="unknown executor 'threads'"):
        run_conversion(lambda u: make_clip(0), [], tmp_path / "cache", executor="threads")
    assert not (tmp_path / "cache").exists()


def test_make_executor_kinds() -> None:
    assert ExecutorKind("process") is ExecutorKind.PROCESS and ExecutorKind.SERIAL == "serial"
    assert f"{ExecutorKind.SERIAL}" == "serial"
    assert isinstance(make_executor("serial", 4), SerialExecutor)
    assert isinstance(make_executor(ExecutorKind.PROCESS, 1), SerialExecutor)  # one worker: in-process
    ex = make_executor(ExecutorKind.PROCESS, 2)
    try:
        assert isinstance(ex, ProcessExecutor)
    finally:
        ex.close()
