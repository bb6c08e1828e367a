"""The one atomic writer (hipad_data._atomic) and its users: a failed write leaves the old file (or none) and no
temp file; GT.parquet and GT.agents.parquet are committed together and a reader never pairs files of two runs."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from hipad_data import _atomic
from hipad_data._atomic import atomic_open, atomic_paths, atomic_write_bytes
from hipad_data.cache import store as store_module
from hipad_data.cache.store import ClipStore
from hipad_data.cli.data_app import app
from hipad_data.errors import HipadInputError
from hipad_data.gt import GTConfig, generate_gt
from hipad_data.gt.writer import META_RUN_ID, agents_path, read_gt

runner = CliRunner()


def _temps(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if ".tmp-" in p.name]


def _fail_replace(monkeypatch: pytest.MonkeyPatch, on_call: int,
                  error: BaseException | None = None) -> list[tuple[str, str]]:
    """Make the ``on_call``-th ``os.replace`` (1-based) raise ``error`` (ENOSPC); return the renames."""
    real = os.replace
    calls: list[tuple[str, str]] = []

    def replace(src: Any, dst: Any) -> None:
        if len(calls) + 1 == on_call:
            calls.append(("FAILED", str(dst)))
            raise error or OSError(28, "No space left on device")
        calls.append((str(src), str(dst)))
        real(src, dst)

    monkeypatch.setattr(_atomic.os, "replace", replace)
    return calls


def test_write_replace_and_failure_keep_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    p = tmp_path / "report.json"
    atomic_write_bytes(p, b"one")
    atomic_write_bytes(p, b"two")
    assert p.read_bytes() == b"two" and not _temps(tmp_path)
    _fail_replace(monkeypatch, 1)
    with pytest.raises(HipadInputError, match="No space left on device") as e:
        atomic_write_bytes(p, b"three")
    assert e.value.file == str(p)
    assert p.read_bytes() == b"two" and not _temps(tmp_path)


def test_an_error_while_writing_leaves_nothing(tmp_path: Path) -> None:
    p = tmp_path / "table.parquet"
    with pytest.raises(ZeroDivisionError), atomic_open(p) as f:
        f.write(b"half a file")
        _ = 1 / 0
    assert not p.exists() and not _temps(tmp_path)
    with pytest.raises(RuntimeError), atomic_paths([tmp_path / "a", tmp_path / "b"]) as (ta, tb):
        ta.write_bytes(b"a")
        tb.write_bytes(b"b")
        raise RuntimeError("before the commit")
    assert list(tmp_path.iterdir()) == []


def test_a_missing_output_folder_is_one_error_before_anything_is_written(tmp_path: Path) -> None:
    p = tmp_path / "missing" / "out.bin"
    with pytest.raises(HipadInputError, match="the output folder does not exist") as e:
        atomic_write_bytes(p, b"x")
    assert e.value.file == str(p) and list(tmp_path.iterdir()) == []


def test_the_directory_is_fsynced_after_the_rename(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    events: list[str] = []
    real_replace, real_fsync_dir = os.replace, _atomic.fsync_dir
    monkeypatch.setattr(_atomic.os, "replace", lambda a, b: (events.append(f"rename {Path(b).name}"),
                                                             real_replace(a, b))[1])
    def fsync_dir(d: Path) -> None:
        events.append(f"fsync {d}")
        real_fsync_dir(d)

    monkeypatch.setattr(_atomic, "fsync_dir", fsync_dir)
    monkeypatch.setattr(store_module, "fsync_dir", fsync_dir)
    atomic_write_bytes(tmp_path / "x", b"1")
    assert events == ["rename x", f"fsync {tmp_path}"]
    events.clear()
    atomic_write_bytes(tmp_path / "y", b"1", sync_dir=False)  # clip files: the index commit fsyncs the folder
    assert events == ["rename y"]
    events.clear()
    store = ClipStore(tmp_path / "cache", create=True)
    store.write_index({})
    assert events == [f"fsync {store.clips_dir}", "rename index.parquet", f"fsync {store.root}"]


def test_every_writer_goes_through_the_atomic_writer(small_cache: ClipStore, tmp_path: Path,  # type: ignore[no-untyped-def]
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """With the rename failing, no writer leaves its output or a temp file: none writes to the final name."""
    from hipad_data.export.tables import export_table
    from hipad_data.metrics.baselines import make_baseline

    out = tmp_path / "out"
    out.mkdir()
    clip = small_cache.read(small_cache.clip_ids()[0])
    index_before = small_cache.index_path.read_bytes()
    writers: dict[str, Any] = {
        "export": lambda: export_table(small_cache, "frames", out / "frames.parquet"),
        "baseline": lambda: make_baseline("stationary", small_cache.root, out / "preds.json"),
        "clip file": lambda: small_cache.write_clip(clip, "x"),
        "index": lambda: small_cache.commit([]),
        "gen-gt": lambda: generate_gt(small_cache.root, out / "GT.parquet", GTConfig()),
    }
    pytest.importorskip("mcap_protobuf")
    from hipad_data.export.mcap import write_clip_mcap

    writers["export-mcap"] = lambda: write_clip_mcap(clip, out / "clip.mcap")
    for name, write in writers.items():
        monkeypatch.setattr(_atomic.os, "replace", _failing)
        with pytest.raises(HipadInputError, match="cannot write the output"):
            write()
        assert list(out.iterdir()) == [], name
        assert not _temps(small_cache.root), name
    assert small_cache.index_path.read_bytes() == index_before


def _failing(src: Any, dst: Any) -> None:
    raise OSError(5, "Input/output error")


def _gt_out(tmp_path: Path) -> Path:
    (tmp_path / "gt").mkdir()
    return tmp_path / "gt" / "GT.parquet"


def _run_id(path: Path) -> str:
    return pq.ParquetFile(path).schema_arrow.metadata[META_RUN_ID].decode()


def _config_of(path: Path) -> str:
    return str(pq.ParquetFile(path).schema_arrow.metadata[b"hipad.gt_config"].decode())


def test_gt_pair_failed_second_rename_rolls_the_first_back(small_cache: ClipStore, tmp_path: Path,  # type: ignore[no-untyped-def]
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    out = _gt_out(tmp_path)
    generate_gt(small_cache.root, out, GTConfig())
    run_a = _run_id(out)
    assert _run_id(agents_path(out)) == run_a
    before = {p: p.read_bytes() for p in (out, agents_path(out))}
    # Run B: the first rename (the agents file) succeeds, the second (GT.parquet, the commit point) fails.
    calls = _fail_replace(monkeypatch, 2)
    with pytest.raises(HipadInputError, match="No space left on device") as e:
        generate_gt(small_cache.root, out, GTConfig(max_gap_s=0.3))
    assert e.value.file == str(out)
    assert [Path(d).name for _, d in calls[:2]] == ["GT.agents.parquet", "GT.parquet"] and calls[1][0] == "FAILED"
    assert len(calls) == 3 and Path(calls[2][1]) == agents_path(out)  # the rollback: run A's agents file back
    assert {p: p.read_bytes() for p in (out, agents_path(out))} == before
    assert sorted(out.parent.iterdir()) == [agents_path(out), out]  # no temp file, no backup link left
    assert read_gt(out)[1] is not None and '"max_gap_s": 1.0' in _config_of(out)


def test_gt_pair_interrupted_between_the_renames_is_never_paired(small_cache: ClipStore, tmp_path: Path,  # type: ignore[no-untyped-def]
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """A kill between the two renames (simulated: an exception that is not an OSError, so no rollback) leaves a
    new agents file beside the old GT.parquet; their run ids differ and read_gt refuses the pair."""
    out = _gt_out(tmp_path)
    generate_gt(small_cache.root, out, GTConfig())
    run_a = _run_id(out)
    _fail_replace(monkeypatch, 2, KeyboardInterrupt())
    with pytest.raises(KeyboardInterrupt):
        generate_gt(small_cache.root, out, GTConfig(max_gap_s=0.3))
    monkeypatch.undo()
    assert not _temps(tmp_path)
    assert _run_id(out) == run_a and '"max_gap_s": 1.0' in _config_of(out)  # GT.parquet: run A's, whole
    run_b = _run_id(agents_path(out))
    assert run_b != run_a and '"max_gap_s": 0.3' in _config_of(agents_path(out))
    with pytest.raises(HipadInputError, match="written by another gen-gt run") as e:
        read_gt(out)
    assert e.value.file == str(agents_path(out)) and e.value.field == "hipad.gt_run_id"
    frames, none = read_gt(out, agents=False)  # GT.parquet alone is complete and usable
    assert none is None and frames.num_rows == sum(small_cache.read(c).n_frames for c in small_cache.clip_ids())
    generate_gt(small_cache.root, out, GTConfig())  # a rerun repairs the pair
    assert read_gt(out)[1] is not None and _run_id(out) not in (run_a, run_b)


def test_no_agents_run_leaves_a_stale_agents_file_that_cannot_be_paired(small_cache, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = _gt_out(tmp_path)
    assert runner.invoke(app, ["gen-gt", "--cache", str(small_cache.root), "--out", str(out)]).exit_code == 0
    assert read_gt(out)[1] is not None
    r = runner.invoke(app, ["gen-gt", "--cache", str(small_cache.root), "--out", str(out), "--no-agents"])
    assert r.exit_code == 0, r.output
    with pytest.raises(HipadInputError, match="another gen-gt run"):
        read_gt(out)


def test_gen_gt_cli_rename_failure_is_one_line(small_cache, tmp_path: Path,  # type: ignore[no-untyped-def]
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    out = _gt_out(tmp_path)
    _fail_replace(monkeypatch, 2)
    r = runner.invoke(app, ["gen-gt", "--cache", str(small_cache.root), "--out", str(out)])
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert lines == [f"error: {out}: field --out: cannot write the output (No space left on device)"], r.output
    assert list(out.parent.iterdir()) == []  # the agents file renamed first was rolled back: nothing written
