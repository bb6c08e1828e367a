"""Typer apps for the ``hipad-data`` and ``hipad-eval`` console scripts."""
