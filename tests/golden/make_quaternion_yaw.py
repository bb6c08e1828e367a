"""Writes tests/golden/quaternion_yaw_devkit.json: nuscenes-devkit's own ``quaternion_yaw`` on fixed quaternions.

Run it with the devkit's interpreter, never the project's (the devkit is not a project dependency):

    /work/devkit-venv/bin/python tests/golden/make_quaternion_yaw.py

(nuscenes-devkit 1.2.0, pyquaternion 0.9.9, numpy 1.26.4 produced the stored file; the versions are recorded in
it.) The quaternions are written out literally below, so the inputs do not depend on a random generator.
"""

from __future__ import annotations

import json
import math
from importlib.metadata import version
from pathlib import Path

import numpy as np
from nuscenes.eval.common.utils import quaternion_yaw
from pyquaternion import Quaternion


def _compose(yaw: float, pitch: float, roll: float) -> list[float]:
    """z-y'-x'' (yaw, then pitch, then roll), with pyquaternion itself."""
    q = (Quaternion(axis=[0, 0, 1], angle=yaw) * Quaternion(axis=[0, 1, 0], angle=pitch)
         * Quaternion(axis=[1, 0, 0], angle=roll))
    return [float(v) for v in q.elements]


QUATERNIONS: list[list[float]] = [
    [1.0, 0.0, 0.0, 0.0],  # identity
    [0.0, 0.0, 0.0, 1.0],  # yaw pi
    [0.0, 0.0, 0.0, -1.0],  # yaw -pi (the same rotation)
    [math.cos(0.15), 0.0, 0.0, math.sin(0.15)],  # yaw 0.3, unit
    [-math.cos(0.15), 0.0, 0.0, -math.sin(0.15)],  # -q: the same rotation
    [2.5 * math.cos(0.15), 0.0, 0.0, 2.5 * math.sin(0.15)],  # non-unit (x 2.5)
    [0.01 * math.cos(-1.2), 0.0, 0.0, 0.01 * math.sin(-1.2)],  # non-unit (x 0.01), yaw -2.4
    [0.9, 0.1, -0.2, 0.4],  # non-unit, general
    [0.3, -0.7, 0.5, 0.2],  # non-unit, large pitch / roll
    [1e-3, 2e-3, -3e-3, 4e-3],  # tiny norm
    [0.5, 0.5, 0.5, 0.5],  # 120 degrees about (1, 1, 1)
    _compose(0.7, 0.2, 0.0),  # pitch only
    _compose(-2.0, 0.0, 0.3),  # roll only
    _compose(3.0, -0.25, 0.4),  # pitch and roll, near yaw pi
    _compose(1.2, 0.6, -0.5),
    _compose(-0.4, 1.3, 0.2),  # steep pitch (under 90 degrees)
    [3.0 * v for v in _compose(2.2, -0.3, 0.15)],  # non-unit with pitch and roll
]


def main() -> None:
    out = {
        "_source": "nuscenes.eval.common.utils.quaternion_yaw(Quaternion(q)); produced by "
                   "`/work/devkit-venv/bin/python tests/golden/make_quaternion_yaw.py`",
        "versions": {p: version(p) for p in ("nuscenes-devkit", "pyquaternion", "numpy")},
        "cases": [{"wxyz": q, "yaw_rad": float(quaternion_yaw(Quaternion(np.array(q))))} for q in QUATERNIONS],
    }
    path = Path(__file__).with_name("quaternion_yaw_devkit.json")
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"{len(QUATERNIONS)} cases written to {path}")


if __name__ == "__main__":
    main()
