"""Scene selection: official split names (from nuscenes-devkit 1.2.0) and ``<version>/splits.json``."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import orjson

from hipad_data.errors import HipadInputError

_OFFICIAL = Path(__file__).with_name("official_splits.json")
#: Which official splits belong to which version (the devkit's rule in ``eval/common/loaders.py``).
VERSION_SPLITS = {
    "v1.0-mini": ("mini_train", "mini_val"),
    "v1.0-trainval": ("train", "val", "train_detect", "train_track"),
    "v1.0-test": ("test",),
}


@cache
def official_splits() -> dict[str, tuple[str, ...]]:
    """The official nuScenes scene splits (``train``, ``val``, ``mini_train``, ...) -> scene names, shipped with
    the package."""
    data = json.loads(_OFFICIAL.read_text())
    return {k: tuple(v) for k, v in data.items() if not k.startswith("_")}


def custom_splits(table_root: Path) -> dict[str, tuple[str, ...]]:
    """User splits from ``<table_root>/splits.json`` (split name -> scene names); empty when the file is absent."""
    path = table_root / "splits.json"
    if not path.is_file():
        return {}
    try:
        data = orjson.loads(path.read_bytes())
    except orjson.JSONDecodeError as e:
        raise HipadInputError(f"invalid JSON ({e})", file=str(path)) from e
    if not isinstance(data, dict) or not all(isinstance(v, list) for v in data.values()):
        raise HipadInputError("expected an object of split name -> list of scene names", file=str(path))
    return {str(k): tuple(str(s) for s in v) for k, v in data.items()}


def split_scenes(version: str, table_root: Path, split: str) -> tuple[str, ...]:
    """Scene names of ``split``: a custom split in ``<version>/splits.json`` wins over an official name."""
    custom = custom_splits(table_root)
    if split in custom:
        return custom[split]
    official = official_splits()
    if split in official:
        allowed = VERSION_SPLITS.get(version, ())
        if split not in allowed:
            raise HipadInputError(f"split {split!r} does not belong to {version} (use one of {', '.join(allowed)})",
                                  field="--split")
        return official[split]
    known = sorted({*official, *custom})
    raise HipadInputError(f"unknown split {split!r}; known: {', '.join(known)}", file=str(table_root / "splits.json"),
                          field="--split")


def scene_split_name(version: str, scene_name: str) -> str:
    """The official split a scene belongs to in this version ('' if none): stored in the clip's provenance."""
    official = official_splits()
    for name in VERSION_SPLITS.get(version, ()):
        if name in ("train_detect", "train_track"):
            continue
        if scene_name in official[name]:
            return name
    return ""
