"""A generic parallel map: executors run a picklable function over picklable items and yield results as they
complete.

The lowest layer (DESIGN.md): it knows nothing of clips, converters or ground truth. The conversion driver
(``converters.driver``) and ``gen-gt`` (``gt.writer``) only need :class:`Executor`; a Ray backend implements the
same two methods (``map_unordered`` over ``ray.remote`` tasks, ``close``) without any change to either: it is
:class:`hipad_data.parallel_ray.RayExecutor`, imported only when ``ray`` is asked for.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, Protocol, TypeVar

from hipad_data._enums import ModeEnum
from hipad_data.errors import HipadInputError

T = TypeVar("T")
R = TypeVar("R")


class Executor(Protocol):
    """Runs ``fn(item)`` for each item; yields ``(position, result)`` in completion order."""

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]:
        """``(i, fn(items[i]))`` for every ``i``, each exactly once, in completion order."""
        ...

    def close(self, cancel: bool = False) -> None:
        """Release the workers; ``cancel`` drops the items not started yet (after a failure)."""
        ...


class SerialExecutor:
    """In-process, in order: for ``--workers 1`` and for debugging."""

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]:
        """``(i, fn(items[i]))`` in item order, computed lazily in this process."""
        for i, item in enumerate(items):
            yield i, fn(item)

    def close(self, cancel: bool = False) -> None:
        """Nothing to release."""
        return None


class ProcessExecutor:
    """A process pool. At most ``2 * workers`` items are in flight, so memory stays bounded on long unit lists.

    Workers start with ``forkserver`` (a clean interpreter: no inherited threads such as the progress bar's, no
    copy of the parent's loaded tables) and are recycled after ``max_tasks_per_child`` units to cap leaks.
    """

    def __init__(self, workers: int, max_tasks_per_child: int | None = 64) -> None:
        """``workers`` processes (>= 1), each replaced after ``max_tasks_per_child`` items (None: never)."""
        ctx = mp.get_context("forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn")
        kwargs: dict[str, Any] = {"max_workers": workers, "mp_context": ctx}
        if sys.version_info >= (3, 11) and max_tasks_per_child:
            kwargs["max_tasks_per_child"] = max_tasks_per_child
        self._pool = ProcessPoolExecutor(**kwargs)
        self._window = 2 * workers

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]:
        """``(i, fn(items[i]))`` in completion order; a worker's exception is re-raised here when its item
        completes."""
        pending: dict[Future[R], int] = {}
        next_i = 0
        while next_i < len(items) or pending:
            while next_i < len(items) and len(pending) < self._window:
                pending[self._pool.submit(fn, items[next_i])] = next_i
                next_i += 1
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                yield pending.pop(fut), fut.result()

    def close(self, cancel: bool = False) -> None:
        """Wait for the items in flight (dropping the queued ones when ``cancel``) and stop the workers."""
        self._pool.shutdown(wait=True, cancel_futures=cancel)


class ExecutorKind(ModeEnum):
    """``--executor``: ``process`` (a process pool; in-process when workers == 1), ``serial`` (in-process, in
    order, for debugging), ``ray`` (Ray tasks, on this machine or on the cluster at ``--ray-address``)."""

    PROCESS = "process"
    SERIAL = "serial"
    RAY = "ray"


def check_executor(kind: ExecutorKind | str, ray_address: str | None = None) -> ExecutorKind:
    """The executor kind, or a one-line input error: an unknown kind, ``ray`` without the ``[ray]`` extra, or a
    ``ray_address`` with another kind.

    Callers run this before they touch any output (a cache, a GT file), so that a bad ``--executor`` fails
    cleanly instead of after the cache folder was created.
    """
    try:
        k = ExecutorKind(kind)
    except ValueError:
        raise HipadInputError(f"unknown executor {kind!r} (choose process, serial or ray)",
                              field="--executor") from None
    if ray_address and k is not ExecutorKind.RAY:
        raise HipadInputError(f"--ray-address needs --executor ray (not {k.value})", field="--ray-address")
    if k is ExecutorKind.RAY:
        from hipad_data.parallel_ray import import_ray

        import_ray()
    return k


def make_executor(kind: ExecutorKind | str, workers: int, *, ray_address: str | None = None,
                  shared_path: str | Path | None = None) -> Executor:
    """An executor of ``kind`` with ``workers`` processes: ``process`` (default; serial when workers <= 1),
    ``serial``, or ``ray`` (Ray tasks: ``workers`` CPUs of a local Ray, or the cluster at ``ray_address``, whose
    nodes must all see ``shared_path``, the folder the tasks write or a file they read). Other kinds raise as in
    :func:`check_executor`."""
    k = check_executor(kind, ray_address)
    if k is ExecutorKind.RAY:
        from hipad_data.parallel_ray import RayExecutor

        return RayExecutor(workers, ray_address, shared_path=shared_path)
    if k is ExecutorKind.SERIAL or workers <= 1:
        return SerialExecutor()
    return ProcessExecutor(workers)
