"""Per-sample and per-track tracking tables (``hipad-eval --csv``), at each class's best-MOTA threshold.

``tracking_per_sample``: one row per sample and class with a GT box or a prediction (after the filters and
the interpolation): ``gt``, ``pred`` (kept at the threshold or not), ``tp`` (MATCH), ``ids`` (SWITCH), ``fn``
(MISS), ``fp``; a class without an achieved threshold counts every GT box as a miss and every prediction as an FP.

``tracking_per_track``: one row per GT track: ``scene`` (clip), ``track`` (the GT id), ``class``, ``frames``
(boxes, interpolated ones included), ``tp``, ``ids``, ``fn``, ``covered`` ((tp + ids) / frames), ``mt``
(covered >= 0.8), ``ml`` (covered < 0.2).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from hipad_data.metrics.tracking.evaluate import ClassEvaluation

#: Column tables by name: column name -> (rows,) array.
Table = dict[str, Any]


def tracking_tables(classes: dict[str, ClassEvaluation], tokens: list[str], scene_of_sample: NDArray[np.int64],
                    scene_names: tuple[str, ...] = ()) -> dict[str, Table]:
    """``{"tracking_per_sample": ..., "tracking_per_track": ...}`` (module docstring) from the per-class
    evaluations; ``tokens`` (S,) the sample tokens, ``scene_of_sample`` (S,) their scenes, ``scene_names`` the
    scenes' (clips') names (indices when empty)."""
    tok = np.asarray(tokens, dtype=object)
    rows: dict[str, list[Any]] = {k: [] for k in ("token", "class", "gt", "pred", "tp", "ids", "fn", "fp")}
    tracks: dict[str, list[Any]] = {k: [] for k in ("scene", "track", "class", "frames", "tp", "ids", "fn",
                                                    "covered", "mt", "ml")}
    n_s = len(tokens)
    for c, ev in classes.items():
        g, p = ev.gt, ev.pred
        counts = {"gt": np.bincount(g.sample, minlength=n_s), "pred": np.bincount(p.sample, minlength=n_s),
                  "tp": np.bincount(g.sample[ev.kind == 1], minlength=n_s),
                  "ids": np.bincount(g.sample[ev.kind == 2], minlength=n_s),
                  "fn": np.bincount(g.sample[ev.kind == 0], minlength=n_s),
                  "fp": np.bincount(p.sample[ev.fp_rows], minlength=n_s)}
        cells = np.flatnonzero((counts["gt"] > 0) | (counts["pred"] > 0))
        rows["token"].append(tok[cells])
        rows["class"].append(np.full(len(cells), c, dtype=object))
        for k, v in counts.items():
            rows[k].append(v[cells].astype(np.int64))
        if len(g):
            key = scene_of_sample[g.sample] * (int(g.track.max()) + 1) + g.track
            uniq, inv = np.unique(key, return_inverse=True)
            frames = np.bincount(inv)
            per = {k: np.bincount(inv[ev.kind == v], minlength=len(uniq)) for k, v in (("tp", 1), ("ids", 2),
                                                                                       ("fn", 0))}
            scene, track = np.divmod(uniq, int(g.track.max()) + 1)
            names = np.asarray(g.track_names, dtype=object)[track] if g.track_names else track
            cov = (per["tp"] + per["ids"]) / frames
            scene_col = np.asarray(scene_names, dtype=object)[scene] if scene_names else scene
            cols: tuple[tuple[str, Any], ...] = (
                ("scene", scene_col), ("track", names), ("class", np.full(len(uniq), c, dtype=object)),
                ("frames", frames), ("tp", per["tp"]), ("ids", per["ids"]), ("fn", per["fn"]), ("covered", cov),
                ("mt", cov >= 0.8), ("ml", cov < 0.2))
            for k, v in cols:
                tracks[k].append(np.asarray(v))
    return {"tracking_per_sample": {k: np.concatenate(v) if v else np.zeros(0) for k, v in rows.items()},
            "tracking_per_track": {k: np.concatenate(v) if v else np.zeros(0) for k, v in tracks.items()}}
