"""The converters by source name: a plain dict (waymax style) that refuses a second entry under one name.

Every source has one interface: ``list_units(...)`` returns small picklable work units (each with a ``clip_id``
and a ``fingerprint``; the arguments are the source's own: a dataset root, log paths, a profile) and
``convert(unit)`` turns one unit into a :class:`~hipad_data.clip.Clip` (or a ``Converted``: the clip and the side
files it references) without writing anything; :func:`~hipad_data.converters.driver.run_conversion` writes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from hipad_data.clip import Clip
from hipad_data.converters import bench2drive, nuscenes
from hipad_data.converters.mcap import nuscenes2mcap, ros
from hipad_data.converters.side_files import Converted
from hipad_data.errors import HipadInputError


@dataclass(frozen=True, slots=True)
class Source:
    """One source format's converter: ``list_units(...) -> units``, ``convert(unit) -> Clip | Converted``."""

    list_units: Callable[..., Sequence[Any]]
    convert: Callable[[Any], Clip | Converted]


#: Source name -> its converter. Add one with :func:`register`.
CONVERTERS: dict[str, Source] = {}


def register(name: str, source: Source) -> None:
    """Add ``source`` under ``name``; a name that is taken raises ``ValueError`` (no silent replacement)."""
    if name in CONVERTERS:
        raise ValueError(f"a converter named {name!r} is already registered")
    CONVERTERS[name] = source


def converter(name: str) -> Source:
    """The converter registered under ``name``, or a one-line input error naming the known ones."""
    try:
        return CONVERTERS[name]
    except KeyError:
        raise HipadInputError(f"no converter named {name!r} (known: {', '.join(CONVERTERS)})",
                              field="source") from None


register("nuscenes", Source(nuscenes.list_units, nuscenes.convert))  # JSON tables: one clip per scene
register("bench2drive", Source(bench2drive.list_units, bench2drive.convert))  # one clip per clip folder
register("mcap", Source(nuscenes2mcap.list_units, nuscenes2mcap.convert))  # foxglove's nuScenes layout, per log
register("ros", Source(ros.list_units, ros.convert))  # ROS 1 / ROS 2 logs with a topic profile, per log
