"""Files a clip needs beside its clip file (today: the JPEGs of ``convert mcap --extract-images``).

``convert(unit)`` stays pure: a converter that needs such files returns :class:`Converted`, the clip (already
pointing at the files' final paths) and a :class:`SideFiles` source that produces each file's bytes on demand.
The driver's worker writes them, each atomically, only once the conversion succeeded, and then the clip file;
if anything fails before the clip file is in place, the files this attempt created are removed again, so a
failed clip leaves nothing on disk (``write_side_files``).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from hipad_data._atomic import atomic_write_bytes, fsync_dir
from hipad_data.clip import Clip


class SideFiles(Protocol):
    """``files()`` yields ``(final path, bytes)`` for every file, each path inside ``folder``, and raises
    ``HipadInputError`` when one cannot be produced. ``folder`` holds this clip's files only (e.g.
    ``DIR/<clip_id>``): folders above it are shared with other clips and workers, and never removed."""

    @property
    def folder(self) -> Path:
        """This clip's own folder (every path ``files`` yields lies inside it)."""
        ...

    def files(self) -> Iterator[tuple[Path, bytes]]:
        """Yield ``(final path, bytes)`` for each side file."""
        ...


@dataclass(frozen=True)
class Converted:
    """A clip together with the side files it references."""

    clip: Clip
    side_files: SideFiles


def remove_created(paths: list[Path]) -> None:
    """Remove files, then folders (deepest first, only while empty), that one attempt created."""
    for p in paths:
        if p.is_dir():
            try:
                p.rmdir()
            except OSError:  # not empty: another clip's files live there too
                pass
        else:
            p.unlink(missing_ok=True)


def _make_folder(folder: Path, own: Path, created: list[Path]) -> None:
    own.parent.mkdir(parents=True, exist_ok=True)  # shared: created if needed, never removed
    missing = []
    while not folder.exists() and folder != own.parent:
        missing.append(folder)
        folder = folder.parent
    for d in reversed(missing):
        d.mkdir(exist_ok=True)
        created.insert(0, d)  # deepest first: the order to remove them in


def write_side_files(source: SideFiles) -> list[Path]:
    """Write every side file atomically; return what this call created: new files, then new folders (deepest
    first). Files that existed before (a rerun with ``--overwrite``) are replaced, never counted as created.

    On an error everything created so far is removed before the error propagates. Each file is renamed without
    a directory fsync of its own; the folders are fsynced once at the end, before the clip that lists them is
    written.
    """
    created: list[Path] = []
    folders: dict[Path, None] = {}
    new_dirs: list[Path] = []
    own = source.folder
    try:
        for path, data in source.files():
            if path.parent not in folders:
                if own not in path.parents:
                    raise ValueError(f"side file {path} lies outside its folder {own}")  # a converter bug
                _make_folder(path.parent, own, new_dirs)
            existed = path.exists()
            atomic_write_bytes(path, data, sync_dir=False)
            if not existed:
                created.append(path)
            folders[path.parent] = None
        for folder in [*folders, *(d.parent for d in new_dirs)]:
            fsync_dir(folder)
    except BaseException:
        remove_created(created + new_dirs)
        raise
    return created + new_dirs
