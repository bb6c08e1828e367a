"""Reading nuScenes JSON tables: small ones whole with orjson, large ones in record-aligned chunks with Arrow.

A nuScenes table is a JSON array of flat objects (no nested objects, only lists of numbers or tokens), so every
``}`` ends a record. Large tables are cut into chunks of records and parsed by Arrow's C++ JSON reader into the
columns a caller keeps: peak memory is a chunk plus those columns, not the whole table as Python dicts (which
is what makes ``NuScenes()`` need many GB on v1.0-trainval).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import orjson
import pyarrow as pa
import pyarrow.json as pajson

from hipad_data.converters.nuscenes.checks import check_records, locate_type_error
from hipad_data.errors import HipadInputError

TABLES = ("category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor", "ego_pose", "log",
          "scene", "sample", "sample_data", "sample_annotation", "map")


def table_path(table_root: Path, name: str) -> Path:
    """The path of nuScenes table ``<name>.json`` under ``table_root``; a missing table is an error naming it."""
    path = table_root / f"{name}.json"
    if not path.is_file():
        raise HipadInputError(f"missing nuScenes table {name}.json", file=str(path))
    return path


def _invalid(path: Path, e: Exception) -> HipadInputError:
    return HipadInputError(f"invalid JSON ({e}); the file may be truncated", file=str(path))


def load_table(table_root: Path, name: str) -> list[dict[str, Any]]:
    """A whole table as a list of records (for the small tables), each checked for the fields the converter
    reads (:data:`~hipad_data.converters.nuscenes.checks.SMALL_FIELDS`)."""
    path = table_path(table_root, name)
    try:
        data = orjson.loads(path.read_bytes())
    except orjson.JSONDecodeError as e:
        raise _invalid(path, e) from e
    if not isinstance(data, list):
        raise HipadInputError("expected a JSON array of records", file=str(path))
    check_records(data, name, str(path))
    return data


ARROW_CHUNK_BYTES = 64 << 20

#: Columns read from the large tables, with their types (other fields are ignored).
SCHEMAS: dict[str, pa.Schema] = {
    "sample_data": pa.schema([
        ("token", pa.string()), ("sample_token", pa.string()), ("ego_pose_token", pa.string()),
        ("calibrated_sensor_token", pa.string()), ("timestamp", pa.int64()), ("is_key_frame", pa.bool_()),
        ("filename", pa.string()), ("width", pa.int64()), ("height", pa.int64())]),
    "ego_pose": pa.schema([("token", pa.string()), ("timestamp", pa.int64()),
                           ("translation", pa.list_(pa.float64())), ("rotation", pa.list_(pa.float64()))]),
    "sample_annotation": pa.schema([
        ("token", pa.string()), ("sample_token", pa.string()), ("instance_token", pa.string()),
        ("visibility_token", pa.string()), ("attribute_tokens", pa.list_(pa.string())),
        ("translation", pa.list_(pa.float64())), ("size", pa.list_(pa.float64())),
        ("rotation", pa.list_(pa.float64())), ("prev", pa.string()), ("next", pa.string()),
        ("num_lidar_pts", pa.int64()), ("num_radar_pts", pa.int64())]),
}


def read_arrow_table(table_root: Path, name: str, chunk_bytes: int = ARROW_CHUNK_BYTES) -> pa.Table:
    """A large table as an Arrow table of the columns in ``SCHEMAS[name]``, parsed in C++ chunk by chunk.

    The JSON array is cut at record boundaries and handed to Arrow's JSON reader as a stream of objects, so no
    Python object is created per record. A record missing a column is an error naming its token and the field.
    """
    path = table_path(table_root, name)
    schema = SCHEMAS[name]
    opts = pajson.ParseOptions(explicit_schema=schema, newlines_in_values=True, unexpected_field_behavior="ignore")
    read_opts = pajson.ReadOptions(block_size=16 << 20, use_threads=True)
    tables: list[pa.Table] = []
    with open(path, "rb") as f:
        rest = f.read(chunk_bytes)
        start = rest.find(b"[")
        if start < 0 or rest[:start].strip():
            raise HipadInputError("expected a JSON array of records", file=str(path))
        rest = rest[start + 1:]
        while True:
            block = f.read(chunk_bytes)
            data = rest + block
            cut = data.rfind(b"}")
            if not block:
                tail = data[cut + 1:].strip() if cut >= 0 else data.strip()
                if tail != b"]":
                    raise _invalid(path, ValueError("the array is not closed with ']'"))
            if cut < 0:
                if not block:
                    break
                rest = data
                continue
            raw, rest = data[: cut + 1], data[cut + 1:]
            # Records hold no nested objects, so "}," only ever separates two records: blank the comma (same
            # length, no regex) and Arrow reads the chunk as a stream of objects.
            body = raw.replace(b"},", b"} ")
            first = body.find(b"{")
            if first >= 0:
                if body[:first].strip(b" \t\r\n,"):
                    raise _invalid(path, ValueError(f"unexpected text before a record: {body[:first][:40]!r}"))
                try:
                    reader = pa.BufferReader(pa.py_buffer(memoryview(body)[first:]))
                    tables.append(pajson.read_json(reader, read_options=read_opts, parse_options=opts))
                except pa.ArrowInvalid as e:
                    # A field of the wrong type ("timestamp": "x") also stops Arrow: name its record and field.
                    located = locate_type_error(raw, schema, str(path))
                    raise (located or _invalid(path, e)) from e
            if not block:
                break
    table = pa.concat_tables(tables) if tables else schema.empty_table()
    for field in schema.names:
        col = table.column(field)
        if col.null_count:
            import pyarrow.compute as pc

            row = int(pc.index(pc.is_null(col), True).as_py())
            raise HipadInputError("missing field", file=str(path), record=str(table.column("token")[row]),
                                  field=field)
    return table
