"""The ``hipad-eval`` console script: one command, the mode chosen by ``--pred`` or ``--closed-loop``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hipad_data.cli.common import handle_errors, print_error

app = typer.Typer(name="hipad-eval", pretty_exceptions_enable=False, add_completion=False)


@app.command(help="Score predictions: open-loop planning and detection against a cache, or Bench2Drive "
                  "closed-loop result files.")
@handle_errors
def evaluate(
    pred: Annotated[Path | None, typer.Option(help="Predictions JSON (open-loop mode).")] = None,
    cache: Annotated[Path | None, typer.Option(help="Clip cache with the ground truth (open-loop mode).")] = None,
    closed_loop: Annotated[Path | None, typer.Option(
        help="Bench2Drive merged results JSON, or a directory of per-route JSONs (closed-loop mode).")] = None,
    out: Annotated[Path | None, typer.Option(help="Write the report JSON here.")] = None,
) -> None:
    if pred is None and closed_loop is None:
        print_error("give --pred (open-loop) or --closed-loop (Bench2Drive results); see --help")
        raise typer.Exit(2)
    print_error("this hipad-data build has no evaluator yet for the requested mode")
    raise typer.Exit(2)


def main() -> None:
    app()
