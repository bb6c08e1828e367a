"""``hipad-data baseline``: predictions from simple baselines, in the hipad-eval format."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hipad_data.cli.common import check_output_file, check_parquet, handle_errors, out, writing


@handle_errors
def baseline(
    kind: Annotated[str, typer.Option(help="constant-velocity, stationary or gt-noise.")],
    cache: Annotated[Path, typer.Option(help="Clip cache.")],
    out_path: Annotated[Path, typer.Option("--out", help="preds.json to write.")],
    gt: Annotated[Path | None, typer.Option(help="GT.parquet (positions, ego frame); computed when absent.")] = None,
    seed: Annotated[int, typer.Option(help="Seed of the gt-noise baseline.")] = 0,
    source: Annotated[str | None, typer.Option(
        help="Only the clips of this source (nuscenes, bench2drive, ...); default: all.")] = None,
) -> None:
    """Plans (temporal and spatial granularities, ego frame) and, for gt-noise, boxes."""
    from hipad_data.metrics.baselines import make_baseline

    check_parquet(gt, "--gt")
    check_output_file(out_path, "--out", (gt,))
    with writing(out_path, "--out"):
        n = make_baseline(kind, cache, out_path, str(gt) if gt else None, seed, source=source)
    out.print(f"wrote {kind} predictions for {n} keyframes to {out_path}", markup=False)
