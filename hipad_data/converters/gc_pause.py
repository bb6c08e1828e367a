"""``gc_paused``: run a conversion with Python's cyclic garbage collector paused.

A conversion keeps a whole clip's parsed input alive (hundreds of Bench2Drive frames as dicts and lists, tens of
thousands of decoded protobuf messages of an MCAP log). None of it is cyclic, yet its allocation keeps
triggering full collections that walk all of it: a third of the Bench2Drive conversion time and 15 % of the MCAP
one (benchmarks/bench_b2d.py, bench_mcap.py). The input is freed by reference counting when the conversion ends.
"""

from __future__ import annotations

import functools
import gc
from collections.abc import Callable
from typing import ParamSpec, TypeVar

P = ParamSpec("P")
R = TypeVar("R")


def gc_paused(fn: Callable[P, R]) -> Callable[P, R]:
    """Decorate ``fn`` so that it runs with the cyclic collector disabled (restored afterwards, as it was)."""

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        was_enabled = gc.isenabled()
        gc.disable()
        try:
            return fn(*args, **kwargs)
        finally:
            if was_enabled:
                gc.enable()

    return wrapper
