"""Clip ids and resume fingerprints for log files (shared by the nuscenes2mcap and ROS profiles)."""

from __future__ import annotations

import hashlib
from pathlib import Path

from hipad_data.version import __version__


def log_clip_id(prefix: str, name: str) -> str:
    """``<prefix>-<name>`` with every character outside [A-Za-z0-9._-] replaced by ``_``."""
    return f"{prefix}-" + "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in name)


def files_fingerprint(files: list[Path], *options: object) -> str:
    """Changes when the converter version, an option, or any file's name, size or mtime changes."""
    stats = [(f.name, f.stat()) for f in files]
    key = ";".join([__version__, *map(str, options), *(f"{n}:{s.st_size}:{s.st_mtime_ns}" for n, s in stats)])
    return hashlib.blake2b(key.encode(), digest_size=16).hexdigest()
