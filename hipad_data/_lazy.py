"""Lazy re-exports for package ``__init__`` modules (PEP 562): a name is imported from its module on first use.

``import hipad_data`` then costs nothing beyond the package itself, so ``hipad-data --help`` stays fast, while
``hipad_data.evaluate_planning`` works without knowing the module path. ``dir()`` and ``__all__`` list every name.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(package: str, exports: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package``, where ``exports`` maps a public name to the module (absolute)
    that defines it. The first access imports the module and caches the value in the package's namespace."""
    namespace = importlib.import_module(package).__dict__

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__
