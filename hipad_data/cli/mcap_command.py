"""``hipad-data export-mcap``: clips as MCAP logs for Foxglove, with ground-truth and predicted waypoints."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from hipad_data.cli.common import (
    check_input_dir,
    check_input_file,
    check_output_dir,
    check_parquet,
    handle_errors,
    out,
    writing,
)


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
    from hipad_data.export.mcap import export_mcap as run

    check_output_dir(out_dir, "--out")
    check_parquet(gt, "--gt")
    check_input_file(pred, "--pred")
    check_input_dir(source_root, "--source-root")
    plans: dict[str, dict[str, np.ndarray]] = {}
    if gt is not None:
        import pyarrow.parquet as pq

        from hipad_data.errors import HipadInputError

        try:
            table = pq.read_table(gt)
        except (OSError, ValueError) as e:
            raise HipadInputError(f"unreadable GT file ({e})", file=str(gt), field="--gt") from e
        cfg = json.loads((table.schema.metadata or {}).get(b"hipad.gt_config", b"{}").decode())
        if cfg.get("as_offsets") or cfg.get("preset") or cfg.get("frame", "ego") != "ego":
            raise HipadInputError("export-mcap draws ego-frame positions: write the GT with gen-gt's defaults "
                                  "(no --as-offsets, --frame ego, no --preset)", file=str(gt), field="hipad.gt_config")
        for name in ("temporal_2hz", "temporal_5hz", "spatial_2m", "spatial_5m"):
            if name in table.column_names:
                rows = table.select(["token", name, f"{name}_valid"]).to_pylist()
                plans[f"gt/{name}"] = {r["token"]: np.asarray(r[name])[np.asarray(r[f"{name}_valid"], bool)]
                                       for r in rows}
    if pred is not None:
        from hipad_data.metrics.predictions import load_predictions

        for token, by_name in load_predictions(pred).plans.items():  # validated: one line, exit 2 on bad input
            for name, pts in by_name.items():
                plans.setdefault(f"pred/{name}", {})[token] = np.asarray(pts, np.float64)
    with writing(out_dir, "--out"):
        files = run(cache, out_dir, source_root, plans)
    out.print(f"wrote {len(files)} MCAP files to {out_dir}", markup=False)
