"""The clip cache: a directory with ``index.parquet`` and ``clips/<clip_id>.arrow``.

Writes are atomic (temp file, fsync, rename), so a clip file that exists is complete. The index is rewritten
atomically too; after a crash it may lag behind the clip files, and :meth:`ClipStore.reconcile` indexes complete
files that it does not list yet. Workers write clip files; only the process that owns the run writes the index.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import IO, Any

import pyarrow as pa
import pyarrow.parquet as pq

# TMP_MARKER and atomic_write_bytes are re-exported: callers import them from here too.
from hipad_data._atomic import TMP_MARKER as TMP_MARKER
from hipad_data._atomic import atomic_write_bytes as atomic_write_bytes
from hipad_data._atomic import fsync_dir
from hipad_data.cache.clip_file import clip_header, clip_to_bytes, read_clip, read_clip_header
from hipad_data.cache.lazy_clip import open_clip
from hipad_data.clip import Clip
from hipad_data.errors import CacheError
from hipad_data.version import CACHE_SCHEMA_VERSION

INDEX_FILE = "index.parquet"
CLIPS_DIR = "clips"
CLIP_SUFFIX = ".arrow"
LOCK_FILE = ".lock"
META_INDEX_VERSION = b"hipad.schema_version"


@dataclass(frozen=True, slots=True)
class IndexRow:
    """One row of ``index.parquet``: what a clip file holds, where it is and its checksum."""

    clip_id: str
    source: str
    source_version: str
    scene_name: str
    location: str
    split: str
    n_frames: int
    n_ego_poses: int
    n_agents: int
    n_map_elements: int
    n_cameras: int
    t0_ns: int
    t1_ns: int
    category_counts: str  # JSON object {category: count}
    file: str  # relative to the cache root
    sha256: str
    size_bytes: int
    converter_version: str
    schema_version: int
    fingerprint: str


INDEX_SCHEMA = pa.schema([
    ("clip_id", pa.string()), ("source", pa.string()), ("source_version", pa.string()),
    ("scene_name", pa.string()), ("location", pa.string()), ("split", pa.string()),
    ("n_frames", pa.int64()), ("n_ego_poses", pa.int64()), ("n_agents", pa.int64()),
    ("n_map_elements", pa.int64()), ("n_cameras", pa.int64()), ("t0_ns", pa.int64()), ("t1_ns", pa.int64()),
    ("category_counts", pa.string()), ("file", pa.string()), ("sha256", pa.string()),
    ("size_bytes", pa.int64()), ("converter_version", pa.string()), ("schema_version", pa.int64()),
    ("fingerprint", pa.string()),
], metadata={META_INDEX_VERSION: str(CACHE_SCHEMA_VERSION).encode()})


def _row_from_header(header: dict[str, Any], file: str, sha256: str, size: int) -> IndexRow:
    p, s = header["provenance"], header["summary"]
    return IndexRow(
        clip_id=header["clip_id"], source=p["source"], source_version=p["source_version"],
        scene_name=p["scene_name"], location=p["location"], split=p["split"], n_frames=s["n_frames"],
        n_ego_poses=s["n_ego_poses"], n_agents=s["n_agents"], n_map_elements=s["n_map_elements"],
        n_cameras=s["n_cameras"], t0_ns=s["t0_ns"], t1_ns=s["t1_ns"],
        category_counts=json.dumps(s["category_counts"], sort_keys=True), file=file, sha256=sha256,
        size_bytes=size, converter_version=p["converter_version"], schema_version=CACHE_SCHEMA_VERSION,
        fingerprint=header["fingerprint"])


def sha256_file(path: Path) -> str:
    """The hex SHA-256 of the file at ``path`` (read in 1 MiB blocks)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class ClipStore:
    """A clip cache directory. ``ClipStore(path)`` opens an existing cache; ``create=True`` makes one."""

    def __init__(self, root: str | Path, *, create: bool = False) -> None:
        self.root = Path(root)
        self.clips_dir = self.root / CLIPS_DIR
        if create:
            self.clips_dir.mkdir(parents=True, exist_ok=True)
        elif not (self.root / INDEX_FILE).exists():
            hint = ""
            if self.clips_dir.is_dir():
                hint = " (it has clip files: run a conversion again to rebuild the index)"
            raise CacheError(f"not a hipad-data cache: {INDEX_FILE} is missing{hint}", file=str(self.root))
        self._rows: dict[str, IndexRow] | None = None
        self._paths: dict[str, Path] = {}  # clip id -> file path, filled by _path_of

    # ---- index -------------------------------------------------------------------------------------------
    @property
    def index_path(self) -> Path:
        """``<root>/index.parquet``."""
        return self.root / INDEX_FILE

    def rows(self) -> dict[str, IndexRow]:
        """clip_id -> index row, as on disk (empty for a new cache)."""
        if self._rows is None:
            self._rows = self._load_index()
        return self._rows

    def _load_index(self) -> dict[str, IndexRow]:
        if not self.index_path.exists():
            return {}
        try:
            # ParquetFile, not read_table: read_table imports pyarrow.dataset (0.2 s of every CLI start).
            table = pq.ParquetFile(self.index_path).read()
        except (pa.ArrowInvalid, OSError) as e:
            raise CacheError(f"unreadable index ({e})", file=str(self.index_path)) from e
        version = (table.schema.metadata or {}).get(META_INDEX_VERSION, b"?").decode()
        if version != str(CACHE_SCHEMA_VERSION):
            raise CacheError(f"index schema version {version} is not supported (expected {CACHE_SCHEMA_VERSION})",
                             file=str(self.index_path), field="hipad.schema_version")
        missing = set(INDEX_SCHEMA.names) - set(table.column_names)
        if missing:
            raise CacheError(f"index lacks columns {sorted(missing)}", file=str(self.index_path))
        return {r["clip_id"]: IndexRow(**{k: r[k] for k in INDEX_SCHEMA.names}) for r in table.to_pylist()}

    def write_index(self, rows: dict[str, IndexRow]) -> None:
        """Replace the index with ``rows`` (clip_id -> row), atomically, after making the clip files' names
        durable."""
        ordered = [asdict(rows[k]) for k in sorted(rows)]
        table = pa.Table.from_pylist(ordered, schema=INDEX_SCHEMA)
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink)
        # Clip files are renamed without a directory fsync each (workers write thousands); make their names
        # durable once here, before the index that lists them is.
        if self.clips_dir.is_dir():
            fsync_dir(self.clips_dir)
        atomic_write_bytes(self.index_path, bytes(sink.getvalue()))
        self._rows = dict(rows)
        self._paths.clear()

    def commit(self, new_rows: list[IndexRow]) -> None:
        """Add or replace rows in the index (atomic rewrite)."""
        rows = dict(self.rows())
        rows.update({r.clip_id: r for r in new_rows})
        self.write_index(rows)

    # ---- clips -------------------------------------------------------------------------------------------
    def clip_path(self, clip_id: str) -> Path:
        """Where the clip file of ``clip_id`` lives (whether or not it exists)."""
        return self.clips_dir / f"{clip_id}{CLIP_SUFFIX}"

    def clip_ids(self) -> list[str]:
        """The indexed clip ids, sorted."""
        return sorted(self.rows())

    def read(self, clip_id: str, *, validate: bool = False) -> Clip:
        """The clip ``clip_id``, memory-mapped from its Arrow IPC file (arrays in the clip's world frame, metres,
        radians, int64 ns; see :class:`~hipad_data.clip.Clip`). By default the clip is opened lazily
        (:meth:`open`: clips are validated when written and by ``hipad-data validate``, not on every read);
        ``validate`` reads every array and checks the data model on the way in. Raises ``CacheError`` for an id
        the index lacks or a bad file."""
        if not validate:
            return self.open(clip_id)
        return read_clip(self._path_of(clip_id), validate=True)

    def open(self, clip_id: str) -> Clip:
        """The clip ``clip_id`` for random access, in microseconds: lazy (each array is read from the memory map
        the first time it is used), zero-copy for numbers, not validated (clips are validated when built, before
        they are written, and by ``hipad-data validate``). See :mod:`hipad_data.cache.lazy_clip`."""
        return open_clip(self._path_of(clip_id))

    def _path_of(self, clip_id: str) -> Path:
        path = self._paths.get(clip_id)
        if path is None:
            row = self.rows().get(clip_id)
            if row is None:
                raise CacheError(f"no clip {clip_id!r} in the index", file=str(self.index_path), record=clip_id)
            path = self._paths[clip_id] = self.root / row.file
        return path

    def __iter__(self) -> Iterator[Clip]:
        for clip_id in self.clip_ids():
            yield self.read(clip_id)

    def write_clip(self, clip: Clip, fingerprint: str = "") -> IndexRow:
        """Atomically write one clip file and return its index row; the index itself is not touched.

        Safe to call from worker processes, one writer per clip id.
        """
        self.clips_dir.mkdir(parents=True, exist_ok=True)
        data = clip_to_bytes(clip, fingerprint)
        path = self.clip_path(clip.clip_id)
        atomic_write_bytes(path, data, sync_dir=False)  # the index commit fsyncs the folder
        header = clip_header(clip, fingerprint)
        return _row_from_header(header, f"{CLIPS_DIR}/{path.name}", hashlib.sha256(data).hexdigest(), len(data))

    # ---- crash recovery ----------------------------------------------------------------------------------
    def clip_files(self) -> list[Path]:
        """Every complete clip file in the clips folder (temp files excluded), indexed or not, sorted."""
        if not self.clips_dir.is_dir():
            return []
        return sorted(p for p in self.clips_dir.iterdir() if p.name.endswith(CLIP_SUFFIX)
                      and TMP_MARKER not in p.name and not p.name.startswith("."))

    def temp_files(self) -> list[Path]:
        """Temp files of interrupted writers in the cache root and the clips folder."""
        dirs = [self.root, self.clips_dir] if self.clips_dir.is_dir() else [self.root]
        return sorted(p for d in dirs for p in d.iterdir() if TMP_MARKER in p.name)

    def remove_temp_files(self) -> int:
        """Delete temp files left by a killed writer (call only while holding :meth:`lock`)."""
        found = self.temp_files()
        for p in found:
            p.unlink(missing_ok=True)
        return len(found)

    def reconcile(self) -> list[IndexRow]:
        """Index complete clip files that the index does not list (left by a run that was killed)."""
        rows = self.rows()
        new: list[IndexRow] = []
        for path in self.clip_files():
            clip_id = path.name[: -len(CLIP_SUFFIX)]
            if clip_id in rows:
                continue
            header = read_clip_header(path)
            new.append(_row_from_header(header, f"{CLIPS_DIR}/{path.name}", sha256_file(path),
                                        path.stat().st_size))
        return new

    def lock(self) -> _StoreLock:
        """An exclusive lock on the cache for the duration of a conversion."""
        return _StoreLock(self.root / LOCK_FILE)


class _StoreLock:
    def __init__(self, path: Path) -> None:
        self.path = path
        self._f: IO[str] | None = None

    def __enter__(self) -> _StoreLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "a")
        try:
            fcntl.flock(self._f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as e:
            self._f.close()
            raise CacheError("another conversion is writing to this cache", file=str(self.path.parent)) from e
        return self

    def __exit__(self, *exc: object) -> None:
        if self._f is not None:
            fcntl.flock(self._f.fileno(), fcntl.LOCK_UN)
            self._f.close()
