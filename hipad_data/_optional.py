"""Optional dependencies (the package's extras): import them where they are needed, with a one-line error.

The core install (numpy, pyarrow, pandas, typer, rich, orjson, shapely, scipy) converts, validates, derives the
ground truth and scores detection and the SparseDrive planning protocol. OpenCV (``[images]``) rasterises the
BEV grids of the stp3 / uniad / bevplanner protocols and the road-boundary rate, exactly as those references
do with ``cv2.fillPoly``; it also renders images.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from hipad_data.errors import MissingDependencyError


def has_module(name: str) -> bool:
    """Whether ``import name`` works (imported, not just found: a broken install counts as missing)."""
    try:
        importlib.import_module(name)
    except ImportError:
        return False
    return True


def require(module: str, extra: str, purpose: str, *, field: str = "") -> ModuleType:
    """``import module``, or a :class:`MissingDependencyError` saying that ``purpose`` needs the ``extra``."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise MissingDependencyError(f"{purpose} needs {module} (pip install 'hipad-data[{extra}]')",
                                     field=field) from e


def opencv(purpose: str, *, field: str = "") -> ModuleType:
    """OpenCV, from the ``[images]`` extra (opencv-python-headless)."""
    return require("cv2", "images", purpose, field=field)
