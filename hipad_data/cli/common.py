"""What every command shares: consoles, the one-line error contract, exit codes and the checks of the paths a
command reads and writes (made before any computation, so that a bad ``--out`` does not cost a whole run)."""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import typer
from rich.console import Console
from rich.markup import escape

from hipad_data.errors import ENVIRONMENT_ERRNOS, ConversionError, HipadInputError

F = TypeVar("F", bound=Callable[..., Any])

#: Exit codes: 0 ok, 1 a check failed (validate), 2 bad input or a failed conversion.
EXIT_CHECK_FAILED = 1
EXIT_BAD_INPUT = 2


out = Console(soft_wrap=True)
err = Console(stderr=True, soft_wrap=True)


def one_line(message: str) -> str:
    """``message`` with every run of whitespace (newlines included) collapsed to one space."""
    return " ".join(message.split())


def print_error(message: str) -> None:
    """Print ``error: <message>`` on one line to stderr (Rich markup in ``message`` is escaped)."""
    err.print(f"[red]error:[/] {escape(one_line(message))}", highlight=False, soft_wrap=True)


def os_error_line(e: OSError) -> str:
    """``file: reason`` for an OSError (its file when it names one; pyarrow's carry the path in the text)."""
    reason = e.strerror or str(e)
    name = e.filename if e.filename is not None else ""
    return f"{name}: {reason}" if name else reason


def handle_errors(fn: F) -> F:
    """Turn input errors (and file-system errors such as a full disk) into one line on stderr and exit code 2;
    bugs still show their traceback."""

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
        except OSError as e:
            if e.errno not in ENVIRONMENT_ERRNOS:
                raise
            print_error(os_error_line(e))
            raise typer.Exit(EXIT_BAD_INPUT) from None

    return wrapper  # type: ignore[return-value]


def _concerns(filename: object, path: Path) -> bool:
    """Whether an OSError's file is ``path``, a file beside it (its temp file) or inside it (a folder output)."""
    if filename is None:
        return True  # e.g. ENOSPC from write(): it is the file being written
    f = Path(str(filename)).absolute()
    p = path.absolute()
    return f == p or f.parent == p.parent or p in f.parents


@contextmanager
def writing(path: Path | None, option: str) -> Iterator[None]:
    """OSErrors while writing ``path`` (a full disk, a read-only folder, a quota) become one
    :class:`HipadInputError` naming it. The writers are atomic, so nothing partial is left."""
    try:
        yield
    except OSError as e:
        if path is None or e.errno not in ENVIRONMENT_ERRNOS or not _concerns(e.filename, path):
            raise
        raise HipadInputError(f"cannot write ({e.strerror or one_line(str(e))})", file=str(path),
                              field=option) from e
    except HipadInputError as e:  # the atomic writer's own one-line error: add the option it came from
        if path is None or e.field or not e.file or not _concerns(e.file, path):
            raise
        raise HipadInputError(e.reason, file=e.file, record=e.record, field=option) from e


def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _writable_folder(folder: Path, option: str, shown: Path) -> None:
    if not os.access(folder, os.W_OK | os.X_OK):
        raise HipadInputError(f"folder {folder} is not writable", file=str(shown), field=option)


def check_output_file(path: Path | None, option: str, inputs: tuple[Path | None, ...] = ()) -> None:
    """``path`` can be written: its folder exists and is writable, it is not a folder itself, and it is none of
    the command's ``inputs`` (``--out preds.json`` would replace the predictions with the report).

    The folder is not created: a typo in ``--out`` should fail now, not leave a new tree behind.
    """
    if path is None:
        return
    for inp in inputs:
        if inp is not None and inp.exists() and path.exists() and path.resolve() == inp.resolve():
            raise HipadInputError("is also an input of this command", file=str(path), field=option)
    if path.is_dir():
        raise HipadInputError("is a folder, expected a file name", file=str(path), field=option)
    parent = path.absolute().parent
    if not parent.is_dir():
        what = "is not a folder" if parent.exists() else "does not exist"
        raise HipadInputError(f"folder {parent} {what}", file=str(path), field=option)
    _writable_folder(parent, option, path)


def check_output_dir(path: Path | None, option: str) -> None:
    """``path`` is an existing writable folder, or can be created (its nearest existing ancestor is a writable
    folder)."""
    if path is None:
        return
    if path.exists():
        if not path.is_dir():
            raise HipadInputError("exists and is not a folder", file=str(path), field=option)
        _writable_folder(path, option, path)
        return
    base = _nearest_existing(path)
    if not base.is_dir():
        raise HipadInputError(f"{base} is not a folder", file=str(path), field=option)
    _writable_folder(base, option, path)


def check_input_file(path: Path | None, option: str, what: str = "file") -> None:
    """``path`` is an existing, readable, non-empty file."""
    if path is None:
        return
    if not path.exists():
        raise HipadInputError(f"no such {what}", file=str(path), field=option)
    if path.is_dir():
        raise HipadInputError(f"is a folder, expected a {what}", file=str(path), field=option)
    if not os.access(path, os.R_OK):
        raise HipadInputError("not readable", file=str(path), field=option)
    if path.stat().st_size == 0:
        raise HipadInputError(f"empty {what}", file=str(path), field=option)


def check_input_dir(path: Path | None, option: str) -> None:
    """``path`` is an existing folder."""
    if path is None:
        return
    if not path.exists():
        raise HipadInputError("no such folder", file=str(path), field=option)
    if not path.is_dir():
        raise HipadInputError("is not a folder", file=str(path), field=option)


def check_parquet(path: Path | None, option: str) -> None:
    """``path`` is a readable parquet file (its footer parses); reading the footer is cheap."""
    if path is None:
        return
    check_input_file(path, option, "parquet file")
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        pq.ParquetFile(path).close()
    except (pa.ArrowInvalid, OSError) as e:
        raise HipadInputError(f"not a parquet file ({one_line(str(e))})", file=str(path), field=option) from e
