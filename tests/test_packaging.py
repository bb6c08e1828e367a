"""Packaging: every data file of the package is shipped in the wheel (the full check, building and installing the
wheel, is ``scripts/wheel-check.sh``, run by ``.ci/run``)."""

from __future__ import annotations

import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

REPO = Path(__file__).resolve().parents[1]


def _data_files() -> set[str]:
    pkg = REPO / "hipad_data"
    return {p.relative_to(pkg).as_posix() for p in pkg.rglob("*")
            if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts}


def test_package_data_globs_cover_every_data_file() -> None:
    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())
    patterns = cfg["tool"]["setuptools"]["package-data"]["hipad_data"]
    pkg = REPO / "hipad_data"
    shipped = {p.relative_to(pkg).as_posix() for pat in patterns for p in pkg.glob(pat) if p.is_file()}
    data = _data_files()
    assert "converters/nuscenes/official_splits.json" in data  # the file whose absence broke `convert nuscenes`
    assert data - shipped == set()


def test_license_is_an_spdx_string() -> None:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert project["license"] == "Apache-2.0"
    assert all((REPO / f).is_file() for f in project["license-files"])
