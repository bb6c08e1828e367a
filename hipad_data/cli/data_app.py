"""The ``hipad-data`` console script."""

from __future__ import annotations

import typer

from hipad_data.cli import (
    baseline_command,
    cache_commands,
    convert_commands,
    demo_command,
    gltf_command,
    gt_command,
    mcap_command,
    synth_commands,
)

app = typer.Typer(
    name="hipad-data", no_args_is_help=True, pretty_exceptions_enable=False, add_completion=False,
    help="Convert driving logs into a unified clip cache, derive HiP-AD planning ground truth, inspect caches.",
)
app.command()(cache_commands.info)
app.command()(cache_commands.validate)
app.command()(cache_commands.export)
app.command("gen-gt")(gt_command.gen_gt)
app.command()(baseline_command.baseline)
app.command("export-mcap")(mcap_command.export_mcap)
app.command("export-3d")(gltf_command.export_3d)
app.command()(demo_command.demo)
app.add_typer(convert_commands.app, name="convert")
app.add_typer(synth_commands.app, name="synth")


def main() -> None:
    """Entry point of the ``hipad-data`` console script."""
    app()


if __name__ == "__main__":
    main()
