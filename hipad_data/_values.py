"""Types of the plain values read from JSON and TOML files and from configs."""

from __future__ import annotations


def is_number(v: object) -> bool:
    """An ``int`` or a ``float`` (numpy's float64 included), never a ``bool``: ``True`` is an ``int`` to Python,
    but a ``true`` where a file should hold a number is an error, not 1."""
    return isinstance(v, int | float) and not isinstance(v, bool)
