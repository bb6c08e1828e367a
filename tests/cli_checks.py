"""Shared assertions for the bad-input contract of every command: exit code 2, one ``error:`` line on stderr
naming the file, the record and the field, and nothing written (no output file, no temp file, no clip file)."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner, Result

from hipad_data.cli.data_app import app


def files_under(*roots: Path) -> set[Path]:
    """Every file and folder under ``roots`` (a snapshot to compare with after a failed command)."""
    return {p for r in roots if r.exists() for p in [r, *r.rglob("*")]}


def assert_one_error_line(result: Result, *words: str, file: str | Path | None = None, record: str | None = None,
                          field: str | None = None) -> str:
    """Exit code 2 and stderr is exactly one ``error:`` line holding ``file``, ``record ...``, ``field ...`` and
    each of ``words``; returns the line."""
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output, result.output
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    line = lines[0]
    wanted = [*([str(file)] if file is not None else []), *([f"record {record}"] if record is not None else []),
              *([f"field {field}"] if field is not None else []), *words]
    for w in wanted:
        assert w in line, f"{w!r} not in {line!r}"
    return line


def assert_nothing_written(before: set[Path], *roots: Path, absent: tuple[Path, ...] = ()) -> None:
    """No file or folder appeared under ``roots`` since ``before`` (so no output, no clip and no temp file) and
    none of ``absent`` exists."""
    new = files_under(*roots) - before
    assert not new, sorted(map(str, new))
    for p in absent:
        assert not p.exists(), p
    assert not [p for p in files_under(*roots) if ".tmp" in p.name]


def assert_convert_mcap_fails(out_dir: Path, inp: Path, *words: str, profile: str | None = None) -> None:
    """``convert mcap`` on ``inp`` exits 2 with one ``error:`` line that names ``inp`` and holds ``words``, and
    leaves no clip file and no temp file in ``out_dir``."""
    args = ["convert", "mcap", "--input", str(inp), "--out", str(out_dir), "--executor", "serial"]
    before = files_under(out_dir)
    r = CliRunner().invoke(app, args + (["--profile", profile] if profile else []))
    assert_one_error_line(r, *words, file=inp)
    assert not list(out_dir.rglob("*.arrow"))
    assert not [p for p in files_under(out_dir) - before if ".tmp" in p.name]
