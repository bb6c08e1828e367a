"""The conversion driver: units in, clip files and an index out, resumable, parallel, with a progress bar.

A converter provides small picklable work units (each with a ``clip_id`` and a ``fingerprint`` of its input and
options) and a pure module-level function ``convert(unit) -> Clip`` (or ``Converted``: the clip and the side
files it references, such as extracted images, which the worker writes before the clip file). The driver skips
units whose clip is already complete with the same fingerprint (resume), runs the rest on an executor, where
each worker writes its clip file atomically, and commits the index as results arrive. A unit that fails leaves
nothing on disk.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TypeVar, cast

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from hipad_data.cache.store import ClipStore, IndexRow
from hipad_data.clip import Clip
from hipad_data.converters.side_files import Converted, remove_created, write_side_files
from hipad_data.errors import OUTPUT_ERRNOS, ClipValidationError, ConversionError, HipadInputError
from hipad_data.parallel import Executor, ExecutorKind, check_executor, make_executor

#: Commit the index at least this often (seconds) while a run is going, so that a crash loses little.
INDEX_COMMIT_INTERVAL_S = 5.0


class WorkUnit(Protocol):
    """What a converter hands to the driver; it must be picklable and small.

    A unit may also name its input in a ``source`` (or ``path``) attribute: errors of the clip it produces
    then name that file.
    """

    @property
    def clip_id(self) -> str:
        """The id of the clip this unit produces (unique within a run)."""
        ...

    @property
    def fingerprint(self) -> str:
        """A digest of the unit's input files and options: a complete clip with the same one is skipped."""
        ...


U = TypeVar("U", bound=WorkUnit)


@dataclass(frozen=True, slots=True)
class UnitFailure:
    """A unit that failed: its clip id and the one-line message."""

    clip_id: str
    message: str
    is_input_error: bool  # False: an unexpected exception (a bug), the traceback is in ``detail``
    detail: str = ""


@dataclass(slots=True)
class ConversionReport:
    """What a run did: clip ids converted, skipped (already complete), failed; temp files removed; seconds."""

    converted: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[UnitFailure] = field(default_factory=list)
    stale_temp_files_removed: int = 0
    seconds: float = 0.0


@dataclass(frozen=True, slots=True)
class _Task:
    convert: Callable[[Any], Clip | Converted]
    unit: WorkUnit
    store_root: str




def unit_source(unit: WorkUnit) -> str:
    """The input a unit reads (its ``source`` or ``path`` attribute), '' if it names none."""
    return str(getattr(unit, "source", "") or getattr(unit, "path", "") or "")


def with_clip_context(e: ClipValidationError, unit: WorkUnit) -> ClipValidationError:
    """A data-model violation found while building a clip names the part's field only (``Agents.size_m``):
    add the clip id and the source file, so that the user knows which input to look at."""
    record = unit.clip_id if not e.record or e.record == unit.clip_id else f"{unit.clip_id}/{e.record}"
    return ClipValidationError(e.reason, file=e.file or unit_source(unit), record=record, field=e.field)


def _convert_and_write(task: _Task) -> IndexRow:
    """Convert one unit; then write its side files (extracted images), then its clip file, each atomically.

    The side files are written only once the conversion succeeded, and removed again if the clip file cannot
    be written, so a failed unit leaves nothing on disk."""
    try:
        result = task.convert(task.unit)
    except ClipValidationError as e:
        raise with_clip_context(e, task.unit) from e
    clip = result.clip if isinstance(result, Converted) else result
    if clip.clip_id != task.unit.clip_id:
        raise HipadInputError(f"converter produced clip id {clip.clip_id!r}", record=task.unit.clip_id)
    created = write_side_files(result.side_files) if isinstance(result, Converted) else []
    store = ClipStore(task.store_root, create=True)
    try:
        return store.write_clip(clip, task.unit.fingerprint)
    except OSError as e:
        remove_created(created)
        if e.errno not in OUTPUT_ERRNOS:
            raise
        raise HipadInputError(f"cannot write the clip ({e.strerror})", file=str(store.clip_path(clip.clip_id)),
                              record=clip.clip_id) from e
    except BaseException:
        remove_created(created)
        raise


def _run_task(task: _Task) -> IndexRow | UnitFailure:
    """Runs in a worker: convert one unit and write its clip. Errors come back as values, never half-files."""
    try:
        return _convert_and_write(task)
    except HipadInputError as e:
        return UnitFailure(task.unit.clip_id, str(e), True)
    except Exception as e:  # a bug in a converter: report it with its traceback, keep the run's state sane
        return UnitFailure(task.unit.clip_id, f"{type(e).__name__}: {e}", False, traceback.format_exc())


def run_conversion(
    convert: Callable[[U], Clip | Converted],
    units: Sequence[U],
    out: str | Path,
    *,
    workers: int = 1,
    executor: ExecutorKind | str | Executor = ExecutorKind.PROCESS,
    overwrite: bool = False,
    keep_going: bool = False,
    console: Console | None = None,
    description: str = "converting",
    ray_address: str | None = None,
) -> ConversionReport:
    """Convert ``units`` into the cache at ``out``.

    ``executor``: a kind (``process``, ``serial``, ``ray``: Ray tasks on a local Ray with ``workers`` CPUs, or on
    the cluster at ``ray_address``, whose nodes must all see ``out`` at the same path) or an :class:`Executor`.
    Raises :class:`ConversionError` at the first failed unit unless ``keep_going``; clips finished before that
    stay in the cache (and are indexed), so a rerun resumes.
    """
    # before the cache is touched
    kind = check_executor(executor, ray_address) if isinstance(executor, str) else None
    console = console or Console(stderr=True)
    store = ClipStore(out, create=True)
    report = ConversionReport()
    t_start = time.perf_counter()
    ids = [u.clip_id for u in units]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise HipadInputError("two work units produce the same clip id", record=dup)
    with store.lock():
        report.stale_temp_files_removed = store.remove_temp_files()
        recovered = store.reconcile()
        if recovered:
            store.commit(recovered)
        rows = store.rows()
        todo: list[U] = []
        for u in units:
            row = rows.get(u.clip_id)
            complete = row is not None and row.fingerprint == u.fingerprint and store.clip_path(u.clip_id).exists()
            if complete and not overwrite:
                report.skipped.append(u.clip_id)
            else:
                todo.append(u)
        root = store.root.absolute()  # a worker on another node (or in another folder) finds the same cache
        ex: Executor = (make_executor(kind, workers, ray_address=ray_address, shared_path=root) if kind is not None
                        else cast(Executor, executor))
        pending_rows: list[IndexRow] = []
        last_commit = time.monotonic()
        cancelled = False
        progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                            TimeElapsedColumn(), TimeRemainingColumn(), console=console,
                            disable=not console.is_terminal)
        try:
            with progress:
                bar = progress.add_task(description, total=len(todo))
                tasks = [_Task(convert, u, str(root)) for u in todo]
                for _, result in ex.map_unordered(_run_task, tasks):
                    progress.advance(bar)
                    if isinstance(result, UnitFailure):
                        report.failed.append(result)
                        if not keep_going:
                            cancelled = True
                            break
                        continue
                    report.converted.append(result.clip_id)
                    pending_rows.append(result)
                    if time.monotonic() - last_commit > INDEX_COMMIT_INTERVAL_S:
                        store.commit(pending_rows)
                        pending_rows, last_commit = [], time.monotonic()
        finally:
            ex.close(cancel=cancelled)
            # Clips that finished while the pool shut down are complete on disk: index them too. A worker that
            # died mid-write (SIGKILL, out of memory; Ray then retries its unit elsewhere) left a temp file.
            store.commit([*pending_rows, *store.reconcile()])
            report.stale_temp_files_removed += store.remove_temp_files()
    report.seconds = time.perf_counter() - t_start
    if report.failed and not keep_going:
        f = report.failed[0]
        raise ConversionError(f.message, detail=f.detail, report=report)
    return report
