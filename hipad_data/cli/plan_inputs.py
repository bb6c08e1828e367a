"""Waypoints to draw, read for one clip: ground truth from ``GT.parquet`` and plans from ``preds.json``.

The exporters sit below ``gt`` and ``metrics``, so the CLI reads these files and hands the exporters plain arrays:
{keyframe token: {``"gt/<granularity>"`` or ``"pred/<granularity>"``: (n, 2) ego-frame waypoints, metres}}.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hipad_data.errors import HipadInputError

PlansByToken = dict[str, dict[str, NDArray[np.float64]]]


def read_gt_plans(path: Path, clip_id: str, option: str = "--gt") -> PlansByToken:
    """Every granularity of ``GT.parquet`` (each column ``<name>`` with a ``<name>_valid`` mask) for the keyframes
    of ``clip_id``: the valid (n, 2) waypoints, ego frame, metres, keyed ``gt/<name>``. The file must hold
    positions in the ego frame (gen-gt's defaults: no ``--as-offsets``, no ``--preset``, ``--frame ego``)."""
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except (OSError, ValueError) as e:
        raise HipadInputError(f"unreadable GT file ({e})", file=str(path), field=option) from e
    cfg = json.loads((table.schema.metadata or {}).get(b"hipad.gt_config", b"{}").decode())
    if cfg.get("as_offsets") or cfg.get("preset") or cfg.get("frame", "ego") != "ego":
        raise HipadInputError("waypoints are drawn as ego-frame positions: write the GT with gen-gt's defaults "
                              "(no --as-offsets, --frame ego, no --preset)", file=str(path), field="hipad.gt_config")
    for col in ("clip_id", "token"):
        if col not in table.column_names:
            raise HipadInputError("not a GT file (no such column)", file=str(path), field=col)
    names = [c for c in table.column_names if f"{c}_valid" in table.column_names]
    rows = table.filter(pc.equal(table["clip_id"], clip_id)).select(["token", *names, *(f"{n}_valid" for n in names)])
    plans: PlansByToken = {}
    for r in rows.to_pylist():
        plans[r["token"]] = {f"gt/{n}": np.asarray(r[n], np.float64).reshape(-1, 2)[np.asarray(r[f"{n}_valid"], bool)]
                             for n in names}
    return plans


def read_pred_plans(path: Path, lidar_frame: bool = False) -> PlansByToken:
    """The plans of ``preds.json`` (validated by the prediction reader: one line, exit 2 on bad input), keyed
    ``pred/<granularity>``. ``lidar_frame``: the plans are in nuScenes' LIDAR_TOP axes (x right, y forward) and are
    turned into (forward, left) as ``hipad-eval --pred-frame lidar`` does."""
    from hipad_data.metrics.modes import PredFrame
    from hipad_data.metrics.planning.inputs import forward_left
    from hipad_data.metrics.predictions import load_predictions

    frame = PredFrame.LIDAR if lidar_frame else PredFrame.EGO
    return {token: {f"pred/{name}": forward_left(np.asarray(pts, np.float64), frame) for name, pts in by_name.items()}
            for token, by_name in load_predictions(path).plans.items()}


def require_tokens(plans: PlansByToken, tokens: Sequence[str], path: Path, option: str) -> None:
    """Raise a one-line error naming the first of ``tokens`` that ``plans`` (read from ``path``) lacks."""
    for t in tokens:
        if t not in plans:
            raise HipadInputError(f"has no entry for keyframe token {t}", file=str(path), record=t, field=option)


def merge(*parts: PlansByToken) -> PlansByToken:
    """Token-wise union of several readers' plans (the later ones win on equal keys)."""
    out: PlansByToken = {}
    for p in parts:
        for token, by_key in p.items():
            out.setdefault(token, {}).update(by_key)
    return out
