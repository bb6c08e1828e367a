"""The nuScenes CAN-bus expansion (``<dataroot>/can_bus/<scene>_pose.json`` ...), aligned by timestamp.

Values are linearly interpolated at the keyframe timestamps and NaN outside the recorded span or where the scene
has no CAN data (some nuScenes scenes have none): never zeros.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import orjson
from numpy.typing import NDArray

from hipad_data._values import is_number
from hipad_data.errors import HipadInputError


def _interp(t_us: NDArray[np.int64], src_us: NDArray[np.int64], values: NDArray[np.float64]) -> NDArray[np.float64]:
    if src_us.size == 0:
        return np.full((len(t_us), *values.shape[1:]), np.nan)
    order = np.argsort(src_us, kind="stable")
    src = src_us[order].astype(np.float64)
    vals = values[order].reshape(len(src), -1)
    out = np.stack([np.interp(t_us.astype(np.float64), src, vals[:, j]) for j in range(vals.shape[1])], axis=1)
    out[(t_us < src_us.min()) | (t_us > src_us.max())] = np.nan
    return out.reshape(len(t_us), *values.shape[1:])


def _load(path: Path) -> list[dict[str, object]]:
    try:
        data = orjson.loads(path.read_bytes())
    except orjson.JSONDecodeError as e:
        raise HipadInputError(f"invalid JSON ({e})", file=str(path)) from e
    if not isinstance(data, list):
        raise HipadInputError("expected a JSON array of messages", file=str(path))
    return data


def _column(msgs: list[Any], key: str, width: int, file: Path) -> NDArray[Any]:
    """(n, width) values of ``key`` in every message (``width`` 0: one integer, the ``utime``), checked one by one
    so that a wrong message is named (a string utime would otherwise be parsed as a number by numpy)."""
    for i, m in enumerate(msgs):
        v = m.get(key) if isinstance(m, dict) else None
        if width == 0:
            ok = isinstance(v, int) and not isinstance(v, bool)
        elif width == 1:
            ok = is_number(v)
        else:
            ok = isinstance(v, list) and len(v) == width and all(is_number(x) for x in v)
        if not ok:
            what = "an integer" if width == 0 else "a number" if width == 1 else f"{width} numbers"
            raise HipadInputError(f"expected {what}, got {v!r}", file=str(file), record=f"message {i}", field=key)
    return np.array([m[key] for m in msgs], dtype=np.int64 if width == 0 else np.float64).reshape(len(msgs), -1)


def can_bus_columns(dataroot: Path, scene_name: str, t_us: NDArray[np.int64]) -> tuple[dict[str, NDArray[np.float64]],
                                                                                       str]:
    """Per-keyframe CAN columns and a status: ``present``, ``missing`` (folder without this scene) or ``absent``."""
    folder = dataroot / "can_bus"
    if not folder.is_dir():
        return {}, "absent"
    n = len(t_us)
    cols = {"can_speed_mps": np.full(n, np.nan), "can_accel_mps2": np.full((n, 3), np.nan),
            "can_yaw_rate_radps": np.full(n, np.nan), "can_steering_rad": np.full(n, np.nan)}
    pose_path = folder / f"{scene_name}_pose.json"
    if not pose_path.is_file():
        return cols, "missing"
    msgs = _load(pose_path)
    utime = _column(msgs, "utime", 0, pose_path)[:, 0].astype(np.int64)
    vel, acc, rate = (_column(msgs, k, 3, pose_path).astype(np.float64) for k in ("vel", "accel", "rotation_rate"))
    cols["can_speed_mps"] = _interp(t_us, utime, vel[:, :1])[:, 0]
    cols["can_accel_mps2"] = _interp(t_us, utime, acc)
    cols["can_yaw_rate_radps"] = _interp(t_us, utime, rate[:, 2:3])[:, 0]
    steer_path = folder / f"{scene_name}_steeranglefeedback.json"
    if steer_path.is_file():
        steer = _load(steer_path)
        su = _column(steer, "utime", 0, steer_path)[:, 0].astype(np.int64)
        sv = _column(steer, "value", 1, steer_path).astype(np.float64)
        cols["can_steering_rad"] = _interp(t_us, su, sv)[:, 0]
    return cols, "present"
