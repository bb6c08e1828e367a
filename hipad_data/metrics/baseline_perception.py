"""The map and motion parts of the ``gt-noise`` baseline (:func:`~hipad_data.metrics.baselines.make_baseline`):
noisy copies of the GT map lines (ego frame) and of the GT agent futures (world frame), so that the demo scores
``--metrics map,motion`` too. Seeded by their own generator, so that the boxes and plans of a seed stay as
they were."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data.clip import Clip
from hipad_data.metrics.detection.config import CLASS_INDEX
from hipad_data.metrics.map import MAP_CLASSES, MapConfig, map_gt
from hipad_data.metrics.motion import motion_gt

F64 = NDArray[np.float64]
N_MODES = 6


def noisy_map(clip: Clip, rng: np.random.Generator) -> dict[str, list[dict[str, Any]]]:
    """token -> the ``map`` list of each keyframe: every GT line of the ``maptr`` GT (ego frame) with 10 % misses,
    0.15 m vertex noise and a score in [0.3, 1), plus about one false line per keyframe (score below 0.4)."""
    lines, tokens = map_gt([clip], MapConfig(), "ego")
    out: dict[str, list[dict[str, Any]]] = {t: [] for t in tokens}
    for i in range(len(lines)):
        if rng.random() < 0.1:
            continue
        pts = lines.line(i) + rng.normal(0, 0.15, (len(lines.line(i)), 2))
        out[tokens[int(lines.sample[i])]].append({"points": pts.tolist(), "label": MAP_CLASSES[int(lines.cls[i])],
                                                  "score": float(rng.uniform(0.3, 1.0))})
    for t in tokens:
        for _ in range(int(rng.poisson(1.0))):
            a = rng.uniform([-25, -12], [25, 12])
            b = a + rng.normal(0, 5, 2)
            out[t].append({"points": [a.tolist(), b.tolist()], "label": MAP_CLASSES[int(rng.integers(0, 3))],
                           "score": float(rng.uniform(0.0, 0.4))})
    return out


def agent_forecasts(clip: Clip, rng: np.random.Generator, steps: int = 12) -> dict[int, F64]:
    """Agent row -> (6, steps, 2) world forecasts: mode 0 the GT future (gen-gt's agent futures; a step without
    GT holds the last known position) with noise growing to 0.5 m, modes 1 .. 5 that future bent sideways."""
    gt = motion_gt([clip], steps=steps)
    keep = np.flatnonzero(np.isin(clip.agents.category, list(CLASS_INDEX)))
    out: dict[int, F64] = {}
    for m, row in enumerate(keep.tolist()):
        fut = gt.future_m[m].copy()
        last = gt.center_m[m]
        for k in range(steps):
            if gt.valid[m, k]:
                last = fut[k]
            else:
                fut[k] = last
        ramp = np.arange(1, steps + 1)[:, None] / steps
        modes = np.repeat(fut[None], N_MODES, axis=0) + rng.normal(0, 0.5, (N_MODES, steps, 2)) * ramp
        modes[1:] += rng.normal(0, 2.0, (N_MODES - 1, 1, 2)) * ramp
        out[row] = modes
    return out


def still_forecast(xy: F64, steps: int = 12) -> list[Any]:
    """(6, steps, 2) forecasts that stay at ``xy`` (world x, y), as a JSON list."""
    out: list[Any] = np.broadcast_to(np.asarray(xy, np.float64)[:2], (N_MODES, steps, 2)).tolist()
    return out
