"""The one way to read a mode (``--protocol``, ``GTConfig.frame``, ...) from a config, an option or a file: the
enum member, or a one-line error naming the field and the choices."""

from __future__ import annotations

from enum import Enum
from typing import TypeVar

from hipad_data.errors import HipadInputError

E = TypeVar("E", bound=Enum)


def parse_mode(cls: type[E], value: object, field: str) -> E:
    """``cls(value)`` (a member or its value), or a one-line :class:`HipadInputError` naming ``field`` and the
    choices."""
    try:
        return cls(value)
    except ValueError:
        raise HipadInputError("must be one of " + ", ".join(str(m.value) for m in cls) + f", got {value!r}",
                              field=field) from None
