"""The one atomic writer of the toolkit: temp file in the same directory, fsync, rename, fsync the directory.

Every output (clip files, the cache index, GT parquet pairs, exported tables, reports, predictions, extracted
images) goes through here, so that a file that exists under its final name is complete, and a failed write leaves
nothing behind but what was there before.

- :func:`atomic_write_bytes` for data held in memory;
- :func:`atomic_open` for a stream written piece by piece (MCAP writers);
- :func:`atomic_paths` for writers that want a path (``pq.write_table``, ``ParquetWriter``) and for files that
  must be committed together (``GT.parquet`` with ``GT.agents.parquet``): every temp file is written and fsynced
  before the first rename, so a failure while writing leaves every final name untouched, and a failed rename
  rolls back the ones before it. The renames are still one system call each, not one transaction: a *crash*
  between two renames leaves the first file new and the second old, which is why pairs carry a shared run id
  that their readers check (``hipad_data.gt.writer.read_gt``).

Temp files are named ``.<name>.tmp-<pid>-<random>``: hidden, recognisable (``TMP_MARKER``) so that a cache can
remove those of a killed writer, and unique per call, so two writers of one name never share a temp file.
The directory fsync after a rename makes the new name itself durable (POSIX: a rename is only on disk once its
directory is); writers of many small files in one folder (clip files, images) skip it per file with
``sync_dir=False`` and call :func:`fsync_dir` once before they publish what they wrote (the index commit).
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

from hipad_data.errors import HipadInputError

TMP_MARKER = ".tmp-"


def temp_path(path: Path) -> Path:
    """A fresh temp name beside ``path`` (same directory, so the rename never crosses file systems)."""
    return path.with_name(f".{path.name}{TMP_MARKER}{os.getpid()}-{secrets.token_hex(4)}")


def fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(path: Path) -> None:
    """Make the renames in ``path`` durable. A no-op where directories cannot be opened (not POSIX)."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # some file systems (e.g. certain network mounts) refuse fsync on a directory
        pass
    finally:
        os.close(fd)


def _output_error(path: Path, e: OSError) -> HipadInputError:
    return HipadInputError(f"cannot write the output ({e.strerror or type(e).__name__})", file=str(path))


def check_folder(path: Path) -> None:
    """The folder ``path`` will be written into exists (writers call it before a long computation, too)."""
    if not path.parent.is_dir():
        raise HipadInputError("the output folder does not exist", file=str(path))


def _backup(path: Path) -> Path | None:
    """A hard link to the current ``path`` (cheap, no copy), to restore it if a later rename fails."""
    if not path.exists():
        return None
    backup = temp_path(path)
    try:
        os.link(path, backup)
    except OSError:  # no hard links here (some network or FAT mounts): the run id still protects readers
        return None
    return backup


def _commit(tmps: Sequence[Path], finals: Sequence[Path]) -> None:
    """Rename every temp file into place; if a rename fails, put back what the earlier ones replaced."""
    # The last rename is the commit point: nothing after it can fail, so only the earlier finals need backups.
    backups = {f: _backup(f) for f in finals[:-1]}
    done: list[Path] = []
    try:
        for tmp, final in zip(tmps, finals, strict=True):
            try:
                os.replace(tmp, final)
            except OSError as e:
                for f in reversed(done):  # roll back: the old file where there was one, else no file
                    b = backups[f]
                    if b is not None:
                        os.replace(b, f)
                    else:
                        f.unlink(missing_ok=True)
                raise _output_error(final, e) from e
            done.append(final)
    finally:
        for b in backups.values():
            if b is not None:
                b.unlink(missing_ok=True)


@contextmanager
def atomic_paths(paths: Sequence[Path], *, sync_dir: bool = True) -> Iterator[tuple[Path, ...]]:
    """Yield one temp path per output; on a clean exit fsync each, rename them in the given order, fsync the
    directories. Put the file that readers open first (the one the others belong to) **last**: it is the commit
    point. If a rename fails, the files renamed before it are rolled back (the previous file restored from a
    hard link, or removed where there was none), so an error leaves the outputs as they were; only a crash
    between two renames can leave a mixed set. On any error every temp file still present is removed.

    ``OSError`` from the commit itself (fsync, rename) becomes a one-line :class:`HipadInputError` naming the
    output; errors raised by the caller's own writing inside the block propagate unchanged.
    """
    finals = [Path(p) for p in paths]
    for p in finals:
        check_folder(p)
    tmps = tuple(temp_path(p) for p in finals)
    try:
        yield tmps
        for tmp, final in zip(tmps, finals, strict=True):
            try:
                fsync_file(tmp)
            except OSError as e:
                raise _output_error(final, e) from e
        _commit(tmps, finals)
        if sync_dir:
            for folder in dict.fromkeys(p.parent for p in finals):
                fsync_dir(folder)
    finally:
        for tmp in tmps:
            try:
                tmp.unlink(missing_ok=True)
            except OSError:  # the folder vanished: nothing left to clean
                pass


@contextmanager
def atomic_open(path: Path, *, sync_dir: bool = True) -> Iterator[BinaryIO]:
    """A binary file to write ``path`` through: renamed into place when the block ends without an error."""
    with atomic_paths([path], sync_dir=sync_dir) as (tmp,):
        try:
            f = open(tmp, "wb")
        except OSError as e:
            raise _output_error(Path(path), e) from e
        with f:
            yield f
            f.flush()


def atomic_write_bytes(path: Path, data: bytes, *, sync_dir: bool = True) -> None:
    """Write ``data`` to ``path`` atomically (temp file, fsync, rename, directory fsync)."""
    with atomic_open(path, sync_dir=sync_dir) as f:
        try:
            f.write(data)
        except OSError as e:
            raise _output_error(Path(path), e) from e
