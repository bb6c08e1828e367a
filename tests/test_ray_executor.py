"""``--executor ray``: the same cache and GT as the process pool, on a two-node Ray cluster (``ray.cluster_utils``),
with a worker SIGKILLed mid-conversion (retried) and a driver SIGKILLed midway (resumed), the shared-storage check,
and the CLI starting its own local Ray.

Ray starts slowly on two cores, so one two-node cluster serves the whole module; every in-process run below goes
through it (the executor reuses a connected Ray), the subprocess runs connect to it by address.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

ray = pytest.importorskip("ray", reason="ray is not installed (the [ray] extra): the Ray executor is not tested")

from typer.testing import CliRunner  # noqa: E402

from hipad_data.cache import ClipStore  # noqa: E402
from hipad_data.cli.data_app import app  # noqa: E402
from hipad_data.converters.driver import run_conversion  # noqa: E402
from hipad_data.errors import HipadInputError  # noqa: E402
from hipad_data.parallel_ray import RayExecutor, RayExecutorError, _check_file, check_shared_path  # noqa: E402
from hipad_data.testing.synthetic_source import SeedUnit, convert_seed  # noqa: E402

HARNESS = Path(__file__).with_name("driver_harness.py")


@pytest.fixture(scope="module")
def cluster() -> Iterator[Any]:
    """A head and a worker node, one CPU each, on this machine; this process is connected to it."""
    from ray.cluster_utils import Cluster

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    c.add_node(num_cpus=1)
    ray.init(address=c.address, logging_level=logging.ERROR, log_to_driver=False)
    c.wait_for_nodes()
    try:
        yield c
    finally:
        ray.shutdown()
        c.shutdown()


def _files(root: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((root / "clips").iterdir())}


def _same_cache(a: Path, b: Path) -> None:
    assert _files(a) == _files(b)  # byte-identical clip files
    assert ClipStore(a).rows() == ClipStore(b).rows()  # and index rows
    assert [p.name for p in a.rglob("*") if ".tmp-" in p.name or p.name.startswith(".hipad-ray")] == []


def test_two_nodes_equal_the_process_pool(cluster: Any, tmp_path: Path) -> None:
    assert len([n for n in ray.nodes() if n["Alive"]]) == 2
    units = [SeedUnit(i, sleep_s=0.2) for i in range(6)]
    report = run_conversion(convert_seed, units, tmp_path / "ray", workers=2, executor="ray")
    assert sorted(report.converted) == [u.clip_id for u in units]
    run_conversion(convert_seed, units, tmp_path / "pool", workers=2, executor="process")
    _same_cache(tmp_path / "ray", tmp_path / "pool")
    again = run_conversion(convert_seed, units, tmp_path / "ray", workers=2, executor="ray")  # resume
    assert again.converted == [] and len(again.skipped) == 6


def test_tasks_run_on_both_nodes(cluster: Any) -> None:
    ex = RayExecutor(2)
    try:
        seen = {node for _, node in ex.map_unordered(
            lambda s: (time.sleep(s), ray.get_runtime_context().get_node_id())[1], [0.5] * 6)}
    finally:
        ex.close()
    assert seen == {n["NodeID"] for n in ray.nodes() if n["Alive"]}
    assert ray.is_initialized()  # a Ray this executor did not start stays connected


def test_keep_going_and_first_failure_as_the_process_pool(cluster: Any, tmp_path: Path) -> None:
    units = [SeedUnit(0), SeedUnit(1, fail=True), SeedUnit(2, crash=True), SeedUnit(3)]
    r = run_conversion(convert_seed, units, tmp_path / "ray", executor="ray", keep_going=True)
    p = run_conversion(convert_seed, units, tmp_path / "pool", workers=2, keep_going=True)
    assert sorted(r.converted) == sorted(p.converted) == ["synthetic-0000", "synthetic-0003"]
    assert sorted((f.clip_id, f.message, f.is_input_error) for f in r.failed) == \
        sorted((f.clip_id, f.message, f.is_input_error) for f in p.failed)
    _same_cache(tmp_path / "ray", tmp_path / "pool")


def test_exception_of_the_function_is_reraised_not_retried(cluster: Any) -> None:
    ex = RayExecutor(2)
    try:
        with pytest.raises(ZeroDivisionError):
            list(ex.map_unordered(lambda x: 1 // x, [1, 0]))
    finally:
        ex.close(cancel=True)


def test_sigkilled_worker_is_retried_and_the_cache_equals_an_uninterrupted_run(cluster: Any, tmp_path: Path) -> None:
    pids = tmp_path / "pids"
    pids.mkdir()
    units = [SeedUnit(i, sleep_s=1.5, pid_dir=str(pids)) for i in range(4)]
    result: dict[str, Any] = {}

    def convert() -> None:
        try:
            result["report"] = run_conversion(convert_seed, units, tmp_path / "killed", workers=2, executor="ray")
        except BaseException as e:  # handed to the test thread
            result["error"] = e

    thread = threading.Thread(target=convert)
    thread.start()
    deadline = time.monotonic() + 60
    while not list(pids.iterdir()) and time.monotonic() < deadline:
        time.sleep(0.02)
    victim = next(iter(pids.iterdir()))
    clip_id, pid = victim.name.rsplit(".", 1)
    os.kill(int(pid), signal.SIGKILL)
    thread.join(120)
    assert "error" not in result, result.get("error")
    assert sorted(result["report"].converted) == [u.clip_id for u in units]
    tries = sorted(p.name for p in pids.iterdir() if p.name.startswith(clip_id + "."))
    assert len(tries) >= 2, "the killed unit ran again in another worker"
    run_conversion(convert_seed, [SeedUnit(i) for i in range(4)], tmp_path / "clean", executor="serial")
    _same_cache(tmp_path / "killed", tmp_path / "clean")


def test_a_unit_whose_worker_dies_on_every_try_is_one_error(cluster: Any) -> None:
    ex = RayExecutor(2, max_retries=1)
    try:
        with pytest.raises(RayExecutorError, match=r"item 0: its Ray worker died on every try \(WorkerCrashedError"):
            list(ex.map_unordered(lambda _: os.kill(os.getpid(), signal.SIGKILL), [None]))
    finally:
        ex.close(cancel=True)


def test_sigkilled_driver_resumes_like_the_process_pool(cluster: Any, tmp_path: Path) -> None:
    killed, clean = tmp_path / "killed", tmp_path / "clean"
    cmd = [sys.executable, str(HARNESS), "--clips", "8", "--sleep", "0.6", "--workers", "2", "--executor", "ray",
           "--ray-address", cluster.address]
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    proc = subprocess.Popen([*cmd, str(killed)], start_new_session=True, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        if (killed / "clips").exists() and len(list((killed / "clips").glob("*.arrow"))) >= 2:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = len(list((killed / "clips").glob("*.arrow")))
    assert 2 <= partial < 8, "the kill must land midway"
    out = subprocess.run([*cmd, str(killed)], check=True, capture_output=True, text=True, env=env).stdout
    assert "converted" in out and "skipped 0" not in out  # the complete clips were not redone
    run_conversion(convert_seed, [SeedUnit(i) for i in range(8)], clean, workers=2, executor="process")
    _same_cache(killed, clean)


def test_gen_gt_on_ray_equals_the_process_pool(cluster: Any, nuscenes_cache: ClipStore, tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    import hipad_data.gt.writer as writer
    from hipad_data.gt import load_config

    monkeypatch.setattr(writer, "BATCH_CLIPS", 2)  # several batches, completing in any order
    cfg = load_config(None)
    rows_ray = writer.generate_gt(nuscenes_cache.root, tmp_path / "ray.parquet", cfg, workers=2, executor="ray")
    rows_pool = writer.generate_gt(nuscenes_cache.root, tmp_path / "pool.parquet", cfg, workers=2)
    assert rows_ray == rows_pool and rows_ray[0] > 0
    a, a_agents = writer.read_gt(tmp_path / "ray.parquet")
    b, b_agents = writer.read_gt(tmp_path / "pool.parquet")
    assert a_agents is not None and b_agents is not None

    def strip(t: Any) -> Any:
        meta = {k: v for k, v in (t.schema.metadata or {}).items() if k != writer.META_RUN_ID}
        return t.replace_schema_metadata(meta)

    assert strip(a).equals(strip(b), check_metadata=True)
    assert strip(a_agents).equals(strip(b_agents), check_metadata=True)


def test_gen_gt_cli_on_ray(cluster: Any, small_cache: ClipStore, tmp_path: Path) -> None:
    out = tmp_path / "GT.parquet"
    r = CliRunner().invoke(app, ["gen-gt", "--cache", str(small_cache.root), "--out", str(out), "--executor", "ray",
                                 "--ray-address", cluster.address, "--workers", "2"])
    assert r.exit_code == 0, r.output
    assert out.is_file() and "wrote" in r.output


def test_shared_storage_check(cluster: Any, tmp_path: Path) -> None:
    assert check_shared_path(tmp_path) == 2  # a folder: a marker file, read back on each node, then removed
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "index.parquet").write_bytes(b"index")
    assert check_shared_path(tmp_path / "index.parquet") == 2  # a file: the same sha256 on each node
    # What a node without the shared mount sees: another file, or none at all. One line, naming the folder.
    with pytest.raises(RayExecutorError, match=r"does not see this folder as the driver does \(index.parquet: "
                                               r"another file\): put the cache and the inputs on storage"):
        _check_file(tmp_path / "index.parquet", "0" * 64, 30.0)
    with pytest.raises(RayExecutorError, match=r"missing.parquet: <No such file or directory>"):
        _check_file(tmp_path / "missing.parquet", "0" * 64, 30.0)
    with pytest.raises(RayExecutorError, match=r"did not answer the shared-storage check within 0 s") as e:
        _check_file(tmp_path / "index.parquet", "0" * 64, 0.0)  # a node that never answers: an error, not a hang
    assert "\n" not in str(e.value) and str(tmp_path) in str(e.value)


def test_cli_starts_its_own_local_ray(synth_nuscenes: Any, tmp_path: Path) -> None:
    """No --ray-address: the command starts Ray on this machine with --workers CPUs and stops it again."""
    root = synth_nuscenes[0]
    base = [sys.executable, "-m", "hipad_data.cli.data_app", "convert", "nuscenes", "--dataroot", str(root),
            "--version", "v1.0-mini", "--workers", "2"]
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "RAY_ADDRESS": ""}
    r = subprocess.run([*base, "--out", str(tmp_path / "ray"), "--executor", "ray"], capture_output=True, text=True,
                       env=env, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "5 converted, 0 already complete, 0 failed" in r.stdout
    subprocess.run([*base, "--out", str(tmp_path / "pool")], check=True, capture_output=True, env=env, timeout=300)
    _same_cache(tmp_path / "ray", tmp_path / "pool")


def test_ray_address_needs_the_ray_executor(tmp_path: Path) -> None:
    with pytest.raises(HipadInputError, match="--ray-address needs --executor ray"):
        run_conversion(convert_seed, [], tmp_path / "cache", executor="process", ray_address="auto")
    assert not (tmp_path / "cache").exists()


def test_an_unreachable_address_is_one_error_not_minutes_of_retries() -> None:
    import socket

    from hipad_data.parallel_ray import check_reachable

    with socket.socket() as s:  # a port that nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    for address in (f"127.0.0.1:{port}", f"ray://127.0.0.1:{port}"):
        with pytest.raises(RayExecutorError, match=rf"field --ray-address: cannot reach the Ray cluster at "
                                                   rf"{address} \(Connection refused\)"):
            check_reachable(address, timeout_s=5)
    check_reachable("auto")  # resolved by Ray itself
