"""The ``hipad-data`` console script."""

from __future__ import annotations

import typer

from hipad_data.cli import cache_commands

app = typer.Typer(
    name="hipad-data", no_args_is_help=True, pretty_exceptions_enable=False, add_completion=False,
    help="Convert driving logs into a unified clip cache, derive HiP-AD planning ground truth, inspect caches.",
)
app.command()(cache_commands.info)
app.command()(cache_commands.validate)
app.command()(cache_commands.export)


def main() -> None:
    app()
