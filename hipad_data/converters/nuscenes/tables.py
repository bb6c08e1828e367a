"""Reading nuScenes JSON tables: small ones whole, large ones in bounded chunks of records.

A nuScenes table is a JSON array of flat objects (no nested objects, only lists of numbers or tokens), so the
text between two top-level ``}`` characters is one record. Large tables are parsed a few MB at a time with
orjson, and only the fields a caller keeps survive: peak memory is the chunk plus the kept columns, not the
whole table as Python dicts (which is what makes ``NuScenes()`` need many GB on v1.0-trainval).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import orjson

from hipad_data.errors import HipadInputError

TABLES = ("category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor", "ego_pose", "log",
          "scene", "sample", "sample_data", "sample_annotation", "map")
CHUNK_BYTES = 8 << 20


def table_path(table_root: Path, name: str) -> Path:
    path = table_root / f"{name}.json"
    if not path.is_file():
        raise HipadInputError(f"missing nuScenes table {name}.json", file=str(path))
    return path


def _invalid(path: Path, e: Exception) -> HipadInputError:
    return HipadInputError(f"invalid JSON ({e}); the file may be truncated", file=str(path))


def load_table(table_root: Path, name: str) -> list[dict[str, Any]]:
    """A whole table as a list of records (for the small tables)."""
    path = table_path(table_root, name)
    try:
        data = orjson.loads(path.read_bytes())
    except orjson.JSONDecodeError as e:
        raise _invalid(path, e) from e
    if not isinstance(data, list):
        raise HipadInputError("expected a JSON array of records", file=str(path))
    return data


def iter_records(table_root: Path, name: str, chunk_bytes: int = CHUNK_BYTES) -> Iterator[list[dict[str, Any]]]:
    """Yield a large table's records in chunks of about ``chunk_bytes`` of JSON text."""
    path = table_path(table_root, name)
    with open(path, "rb") as f:
        head = f.read(chunk_bytes)
        start = head.find(b"[")
        if start < 0 or head[:start].strip():
            raise HipadInputError("expected a JSON array of records", file=str(path))
        buf = head[start + 1:]
        done = False
        while True:
            if not done:
                more = f.read(chunk_bytes)
                done = not more
                buf += more
            cut = buf.rfind(b"}")
            if done:
                tail = buf[cut + 1:].strip() if cut >= 0 else buf.strip()
                if tail != b"]":
                    raise _invalid(path, ValueError("the array is not closed with ']'"))
                body = buf[: cut + 1] if cut >= 0 else b""
            else:
                if cut < 0:
                    continue
                body, buf = buf[: cut + 1], buf[cut + 1:]
                buf = buf.lstrip().removeprefix(b",")
            body = body.strip().removeprefix(b",")
            if body:
                try:
                    records = orjson.loads(b"[" + body + b"]")
                except orjson.JSONDecodeError as e:
                    raise _invalid(path, e) from e
                yield records
            if done:
                return


def require(record: dict[str, Any], key: str, path: Path) -> Any:
    try:
        return record[key]
    except KeyError:
        raise HipadInputError("missing field", file=str(path), record=str(record.get("token", "?")),
                              field=key) from None
