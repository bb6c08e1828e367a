"""What every command shares: consoles, the one-line error contract and exit codes."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import typer
from rich.console import Console
from rich.markup import escape

from hipad_data.errors import ConversionError, HipadInputError

F = TypeVar("F", bound=Callable[..., Any])

#: Exit codes: 0 ok, 1 a check failed (validate), 2 bad input or a failed conversion.
EXIT_CHECK_FAILED = 1
EXIT_BAD_INPUT = 2

out = Console(soft_wrap=True)
err = Console(stderr=True, soft_wrap=True)


def one_line(message: str) -> str:
    return " ".join(message.split())


def print_error(message: str) -> None:
    err.print(f"[red]error:[/] {escape(one_line(message))}", highlight=False, soft_wrap=True)


def handle_errors(fn: F) -> F:
    """Turn input errors into one line on stderr and exit code 2 (bugs still show their traceback)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except ConversionError as e:
            if e.detail:
                sys.stderr.write(e.detail)
            print_error(str(e))
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except HipadInputError as e:
            print_error(str(e))
            raise typer.Exit(EXIT_BAD_INPUT) from None

    return wrapper  # type: ignore[return-value]
