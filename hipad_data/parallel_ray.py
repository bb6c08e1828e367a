"""The Ray backend of :class:`hipad_data.parallel.Executor`: items run as Ray tasks, locally or on a cluster.

``ray`` (the ``[ray]`` extra) is imported only when a :class:`RayExecutor` is made, so that ``hipad-data --help``
and the other executors never pay for it. Without an address Ray starts on this machine with ``workers`` CPUs
(quiet, no dashboard) and stops again on :meth:`RayExecutor.close`; with one (``auto``, ``host:port`` or
``ray://host:port``) the items run on that cluster. A process that is already connected to Ray (a test's cluster,
a notebook) is reused as it is and left connected.

Every item is one task with ``max_retries``: a worker process that dies (SIGKILL, out of memory, a lost node) is
replaced and the item runs again. An exception raised by the item's function is *not* retried (it would fail
again); it is re-raised in the caller when its item completes, as with the process pool. At most ``2 x`` the
cluster's CPUs items are in flight, so the object store and the driver's memory stay bounded on long item lists.

On a cluster the items' files must be on storage every node mounts at the same path. ``shared_path`` is checked
at start (:func:`check_shared_path`): one task pinned to each live node must read the same bytes there within
``check_timeout_s``; a node that does not see them (or does not answer) is one clear error, never a hang.
"""

from __future__ import annotations

import logging
import os
import socket
import uuid
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, TypeVar

from hipad_data.errors import HipadInputError

T = TypeVar("T")
R = TypeVar("R")

#: Retries of an item whose worker process died (Ray's ``max_retries``); exceptions of the item itself are final.
MAX_RETRIES = 3
#: Seconds the shared-folder check waits for every node's answer before it gives up with an error.
CHECK_TIMEOUT_S = 120.0
#: Seconds to open a TCP connection to ``host:port`` before ``ray.init`` (which itself retries for minutes).
CONNECT_TIMEOUT_S = 10.0
#: Seconds :meth:`RayExecutor.close` waits for cancelled items to stop.
CLOSE_TIMEOUT_S = 60.0
MARKER_PREFIX = ".hipad-ray-check-"


class RayExecutorError(HipadInputError):
    """The Ray cluster cannot run the work: no connection, a node that cannot see the shared folder, an item
    whose worker died more than ``max_retries`` times. One line, exit code 2 in the CLI."""


def import_ray() -> Any:
    """``ray``, or a one-line :class:`MissingDependencyError` naming the ``[ray]`` extra."""
    from hipad_data._optional import require

    return require("ray", "ray", "--executor ray", field="--executor")


def _apply(fn: Callable[[Any], Any], item: Any) -> Any:
    return fn(item)


def _digest(path: str) -> str:
    import hashlib

    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def _probe(path: str) -> tuple[str, str]:
    """Runs on one node: ``(hostname, sha256 of the file at path)``, or ``<reason>`` if it cannot read it."""
    try:
        text = _digest(path)
    except OSError as e:
        text = f"<{e.strerror or e}>"
    return socket.gethostname(), text


class RayExecutor:
    """Items as Ray tasks (see the module docstring): ``workers`` CPUs when Ray starts here, else the cluster's."""

    def __init__(self, workers: int, address: str | None = None, *, shared_path: str | Path | None = None,
                 max_retries: int = MAX_RETRIES, check_timeout_s: float = CHECK_TIMEOUT_S) -> None:
        """Connect to (``address``) or start (``workers`` >= 1 CPUs) Ray; check that every live node sees
        ``shared_path`` (the folder the tasks write, or a file they read) as this process does."""
        ray = import_ray()
        self._ray = ray
        self._owns = False
        if not ray.is_initialized():
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            kwargs: dict[str, Any] = {"logging_level": logging.ERROR, "log_to_driver": False,
                                      "configure_logging": True}
            if address:
                check_reachable(address)
                kwargs["address"] = address
            else:  # "local": a new Ray here, even where RAY_ADDRESS is set or another Ray runs on this machine
                kwargs.update(address="local", num_cpus=max(1, workers), include_dashboard=False)
            try:
                ray.init(**kwargs)
            except (ConnectionError, RuntimeError, ValueError) as e:
                where = f"the Ray cluster at {address}" if address else "a local Ray instance"
                raise RayExecutorError(f"cannot start or reach {where} ({' '.join(str(e).split())[:300]})",
                                       field="--ray-address") from e
            self._owns = True
        self._task = ray.remote(max_retries=max_retries, retry_exceptions=False)(_apply)
        cpus = int(ray.cluster_resources().get("CPU", workers) or workers)
        self._window = 2 * max(1, cpus)
        self._in_flight: list[Any] = []
        if shared_path is not None:
            try:
                check_shared_path(shared_path, timeout_s=check_timeout_s)
            except BaseException:
                self.close()
                raise

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]:
        """``(i, fn(items[i]))`` in completion order; ``fn``'s exception is re-raised here when its item
        completes; an item whose worker died more than ``max_retries`` times raises :class:`RayExecutorError`."""
        ray = self._ray
        fn_ref = ray.put(fn)
        pending: dict[Any, int] = {}
        next_i = 0
        while next_i < len(items) or pending:
            while next_i < len(items) and len(pending) < self._window:
                pending[self._task.remote(fn_ref, items[next_i])] = next_i
                next_i += 1
            self._in_flight = list(pending)
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                i = pending.pop(ref)
                self._in_flight = list(pending)
                yield i, self._get(ref, i)
        self._in_flight = []

    def _get(self, ref: Any, i: int) -> Any:
        ray = self._ray
        try:
            return ray.get(ref)
        except ray.exceptions.RayTaskError as e:  # fn raised: the original exception, as the process pool does
            cause = e.cause if isinstance(getattr(e, "cause", None), BaseException) else None
            if cause is not None:
                raise cause from None
            raise
        except ray.exceptions.RayError as e:  # the worker or its node died on every try
            raise RayExecutorError(f"item {i}: its Ray worker died on every try ({type(e).__name__}; out of "
                                   "memory, or killed): nothing of it was committed") from e

    def close(self, cancel: bool = False) -> None:
        """Cancel the items in flight when ``cancel`` and wait (at most ``CLOSE_TIMEOUT_S``) until they stopped;
        shut Ray down if this executor started it."""
        ray = self._ray
        refs, self._in_flight = self._in_flight, []
        if refs and ray.is_initialized():
            if cancel:
                for ref in refs:
                    ray.cancel(ref)
            ray.wait(refs, num_returns=len(refs), timeout=CLOSE_TIMEOUT_S)
        if self._owns and ray.is_initialized():
            ray.shutdown()
            self._owns = False


def check_reachable(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """A ``host:port`` or ``ray://host:port`` address accepts a TCP connection within ``timeout_s``, else one
    :class:`RayExecutorError` (``ray.init`` would retry for minutes). ``auto`` and other forms are left to Ray."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as e:
        raise RayExecutorError(f"cannot reach the Ray cluster at {address} ({e.strerror or e}): is it running, "
                               "is the address right?", field="--ray-address") from e


def check_shared_path(path: str | Path, *, timeout_s: float = CHECK_TIMEOUT_S) -> int:
    """Every live Ray node sees ``path`` (made absolute) as this process does. A folder (the cache to write):
    the driver writes a random marker file into it, a task pinned to each node reads it back. A file (the cache
    index that gen-gt reads, which may be read-only): each node's copy must have the same sha256.

    Returns the number of nodes checked; raises :class:`RayExecutorError` naming the first node that reads
    something else, or when the answers take longer than ``timeout_s``.
    """
    path = Path(path).absolute()
    if not path.is_dir():
        return _check_file(path, _digest(str(path)), timeout_s)
    marker = path / f"{MARKER_PREFIX}{uuid.uuid4().hex}"
    marker.write_text(marker.name)
    try:
        return _check_file(marker, _digest(str(marker)), timeout_s)
    finally:
        marker.unlink(missing_ok=True)


def _check_file(path: Path, digest: str, timeout_s: float) -> int:
    ray = import_ray()
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    nodes = [n for n in ray.nodes() if n.get("Alive")]
    probe = ray.remote(num_cpus=0, max_retries=0)(_probe)
    refs = {probe.options(scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False))
            .remote(str(path)): n for n in nodes}
    ready, not_ready = ray.wait(list(refs), num_returns=len(refs), timeout=timeout_s)
    if not_ready:
        for ref in not_ready:
            ray.cancel(ref, force=True)
        n = refs[not_ready[0]]
        raise RayExecutorError(f"Ray node {n.get('NodeManagerAddress', '?')} did not answer the shared-storage "
                               f"check within {timeout_s:g} s (busy, or unreachable?)", file=str(path.parent))
    for ref in ready:
        host, seen = ray.get(ref)
        if seen != digest:
            n = refs[ref]
            what = seen if seen.startswith("<") else "another file"
            raise RayExecutorError(
                f"Ray node {n.get('NodeManagerAddress', '?')} ({host}) does not see this folder as the driver does "
                f"({path.name}: {what}): put the cache and the inputs on storage that every node mounts at the "
                "same path", file=str(path.parent))
    return len(nodes)
