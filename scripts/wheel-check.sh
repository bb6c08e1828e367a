#!/usr/bin/env bash
# The wheel works: build it, install it (core dependencies only, no extras) into a fresh virtual environment
# outside the source tree, and run the demo, `validate` and an official-split conversion with that install.
# Usage: scripts/wheel-check.sh [PYTHON]   (default: python3; CI calls it from .ci/run)
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${1:-python3}"
work="$(pwd)/build/wheel-check"
rm -rf "$work"
mkdir -p "$work"
"$PY" -m pip wheel --no-deps --quiet --wheel-dir "$work/dist" .
wheel=$(ls "$work"/dist/hipad_data-*.whl)
echo "built $(basename "$wheel")"
# The wheel must hold every data file of the source package (JSON tables, schemas, py.typed).
"$PY" - "$wheel" <<'PYCODE'
import pathlib, sys, zipfile
names = set(zipfile.ZipFile(sys.argv[1]).namelist())
data = [p.as_posix() for p in pathlib.Path("hipad_data").rglob("*")
        if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts]
missing = [d for d in data if d not in names]
if missing:
    sys.exit(f"the wheel lacks package data files: {missing}")
print(f"the wheel holds all {len(data)} package data files")
PYCODE
"$PY" -m venv "$work/venv"
"$work/venv/bin/python" -m pip install --quiet "$wheel"
cd "$work"  # away from the source tree, so that nothing imports hipad_data from it
bin="$work/venv/bin"
"$bin/python" -c "import hipad_data, sys; p = hipad_data.__file__; sys.exit(0 if 'site-packages' in p else p)"
"$bin/hipad-data" demo --out "$work/demo" --scenes 2 --samples-per-scene 12 --workers 1
"$bin/hipad-data" validate "$work/demo/cache"
"$bin/hipad-data" convert nuscenes --dataroot "$work/demo/nuscenes" --version v1.0-mini --split mini_val \
  --out "$work/mini_val-cache" --workers 1
"$bin/hipad-data" validate "$work/mini_val-cache"
echo "wheel check passed: demo, validate and convert nuscenes --split mini_val from the installed wheel"
