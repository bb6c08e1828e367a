"""Shared assertion for the converters' bad-input contract: one error line naming the file, exit 2, nothing
written."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from hipad_data.cli.data_app import app


def assert_convert_mcap_fails(out_dir: Path, inp: Path, *words: str, profile: str | None = None) -> None:
    """``convert mcap`` on ``inp`` exits 2 with one ``error:`` line that names ``inp`` and holds ``words``, and
    leaves no clip file and no temp file in ``out_dir``."""
    args = ["convert", "mcap", "--input", str(inp), "--out", str(out_dir), "--executor", "serial"]
    r = CliRunner().invoke(app, args + (["--profile", profile] if profile else []))
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and str(inp) in lines[0], r.output
    for w in words:
        assert w in lines[0], lines[0]
    assert not list(out_dir.rglob("*.arrow"))
    assert not [p for p in out_dir.rglob("*") if ".tmp" in p.name]
