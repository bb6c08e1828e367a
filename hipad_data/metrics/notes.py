"""Notes for an open-loop report: one line for every NaN it holds, saying which value and why.

A NaN in a report is either defined that way (the devkit leaves some TP errors undefined for some classes) or
the sign that a value had no data; either way the reader should not have to guess.
"""

from __future__ import annotations

import math
from typing import Any

from hipad_data.metrics.detection.config import UNDEFINED_TP
from hipad_data.metrics.planning import HORIZONS_S, N_STEPS, STEP_S, horizon_steps

_TP_SHORT = {"trans_err": "ATE", "scale_err": "ASE", "orient_err": "AOE", "vel_err": "AVE", "attr_err": "AAE"}
_UNDEFINED = {(cls, _TP_SHORT[m]) for cls, ms in UNDEFINED_TP.items() for m in ms}
_HORIZON_STEPS = {f"{h}s": horizon_steps(h) for h in HORIZONS_S}  # horizon h s = the first 2h steps (2 Hz)


def _nan_paths(x: Any, path: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    if isinstance(x, float) and math.isnan(x):
        return [path]
    if isinstance(x, dict):
        return [p for k, v in x.items() for p in _nan_paths(v, (*path, str(k)))]
    return []


def _reason(path: tuple[str, ...], report: dict[str, Any]) -> str:
    if path[0] == "planning":
        protocol = report["planning"].get("protocol", "")
        key = path[-1]
        if key == "avg":
            return "the mean of its horizons, one of which is NaN"
        steps = _HORIZON_STEPS.get(key, 0)
        if path[1] == "L2" and protocol == "uniad":
            return f"no scored sample has a valid GT point at step {steps} ({steps * STEP_S:.1f} s)"
        return f"no scored sample has {N_STEPS} valid GT steps, which this value needs (steps 1..{steps})"
    if path[0] == "detection" and len(path) == 4 and path[1] == "per_class":
        if (path[2], path[3]) in _UNDEFINED:
            return f"the devkit leaves {path[3]} undefined for {path[2]}"
        return f"no {path[2]} prediction matched a GT box within 2 m (or the class has no GT box)"
    if path[0] == "detection":
        return "no class defines it"
    if path[0] == "motion":
        return ("no GT agent of this class is scored (vip3d / vad: none matched with the valid steps this value "
                "needs, or none with the last step for EPA)")
    if path[0] == "map":
        return "no map class has a GT line"
    return "no data for this value"


def nan_notes(report: dict[str, Any]) -> list[str]:
    """One note per NaN value of ``report`` (an open-loop report dict: ``planning`` and / or ``detection``; NaN is
    written as null in report.json), in report order: the dotted path and why the value has no number."""
    return [f"{'.'.join(p)} is NaN: {_reason(p, report)}" for p in _nan_paths(report) if p]
