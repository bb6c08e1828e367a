"""``hipad-data export-mcap``: clips as MCAP logs for Foxglove, with ground-truth and predicted waypoints."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from hipad_data.cli.common import handle_errors, out


@handle_errors
def export_mcap(
    cache: Annotated[Path, typer.Argument(help="Clip cache.", show_default=False)],
    out_dir: Annotated[Path, typer.Option("--out", help="Folder for one .mcap per clip.")],
    gt: Annotated[Path | None, typer.Option(help="GT.parquet (positions): waypoints as /plan/gt/<name> lines.")]
    = None,
    pred: Annotated[Path | None, typer.Option(help="preds.json: plans as /plan/pred/<name> lines.")] = None,
    source_root: Annotated[Path | None, typer.Option(
        help="Dataset root the cache's image paths are relative to (to embed the images).")] = None,
) -> None:
    """One MCAP per clip in the nuscenes2mcap layout (foxglove schemas): /tf, /markers/annotations, cameras."""
    from hipad_data.converters.mcap.export import export_mcap as run

    plans: dict[str, dict[str, np.ndarray]] = {}
    if gt is not None:
        import pyarrow.parquet as pq

        table = pq.read_table(gt)
        for name in ("temporal_2hz", "temporal_5hz", "spatial_2m", "spatial_5m"):
            if name in table.column_names:
                rows = table.select(["token", name, f"{name}_valid"]).to_pylist()
                plans[f"gt/{name}"] = {r["token"]: np.asarray(r[name])[np.asarray(r[f"{name}_valid"], bool)]
                                       for r in rows}
    if pred is not None:
        doc = json.loads(pred.read_text())
        for token, entry in doc.get("results", {}).items():
            if isinstance(entry, dict):
                for name, pts in (entry.get("plan") or {}).items():
                    plans.setdefault(f"pred/{name}", {})[token] = np.asarray(pts, np.float64)
    files = run(cache, out_dir, source_root, plans)
    out.print(f"wrote {len(files)} MCAP files to {out_dir}", markup=False)
