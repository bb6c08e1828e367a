"""The files an evaluation writes: the report JSON and the per-sample / per-box tables of ``--csv``.

Both writers are atomic (temp file, rename): a report or table that exists under its final name is complete.

    report, tables = evaluate_open_loop(cache, "preds.json", OpenLoopOptions(tables=True))
    write_report(report, "report.json")
    write_tables(tables, "per_sample/")     # per_sample/<name>.parquet and per_sample/<name>.csv
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hipad_data._atomic import atomic_write_bytes


def json_ready(x: Any) -> Any:
    """``x`` with every NaN float replaced by None (JSON ``null``), dict keys as str and tuples as lists."""
    if isinstance(x, float):
        return None if math.isnan(x) else x
    if isinstance(x, dict):
        return {str(k): json_ready(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_ready(v) for v in x]
    return x


def report_bytes(report: Mapping[str, Any]) -> bytes:
    """The report as ``hipad-eval --out`` writes it: JSON, indent 2, keys in their order, NaN as null."""
    return json.dumps(json_ready(dict(report)), indent=2, sort_keys=False).encode()


def write_report(report: Mapping[str, Any], path: str | Path) -> None:
    """Write ``report`` (a ``to_report()`` dict, or ``evaluate_open_loop``'s) to ``path`` atomically."""
    atomic_write_bytes(Path(path), report_bytes(report))


def write_tables(tables: Mapping[str, Any], folder: str | Path) -> list[Path]:
    """Write each table (name -> columns: a dict of equal-length 1-D arrays or lists, or a list of row dicts)
    as ``<folder>/<name>.parquet`` and ``<folder>/<name>.csv``, each atomically; creates ``folder``. Returns the
    paths written, in order."""
    import pandas as pd

    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    written = []
    for name, columns in tables.items():
        df = pd.DataFrame(columns if not isinstance(columns, Mapping) else dict(columns))
        buf = io.BytesIO()
        df.to_parquet(buf, index=False)
        stem = root / name
        for path, data in ((stem.with_suffix(".parquet"), buf.getvalue()),
                           (stem.with_suffix(".csv"), df.to_csv(index=False).encode())):
            atomic_write_bytes(path, data)
            written.append(path)
    return written
