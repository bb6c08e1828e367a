"""The base of every mode option (``--protocol``, ``--executor``, ``GTConfig.frame``, ...) and the one way to read
one from a config, an option or a file.

Modes are ``str`` enums so that string comparisons and JSON output keep working, and Typer takes them directly as
option types. :class:`ModeEnum` also prints as its value: a plain ``class X(str, Enum)`` formats as ``X.MEMBER``
in f-strings on Python >= 3.11, which is not what a message or a column note should say.
"""

from __future__ import annotations

from enum import Enum
from typing import TypeVar

from hipad_data.errors import HipadInputError

E = TypeVar("E", bound=Enum)


class ModeEnum(str, Enum):
    """A mode: a ``str`` enum whose ``str()`` and f-string form is its value."""

    def __str__(self) -> str:
        return str(self.value)


def parse_mode(cls: type[E], value: object, field: str) -> E:
    """``cls(value)`` (a member or its value), or a one-line :class:`HipadInputError` naming ``field`` and the
    choices."""
    try:
        return cls(value)
    except ValueError:
        raise HipadInputError("must be one of " + ", ".join(str(m.value) for m in cls) + f", got {value!r}",
                              field=field) from None
