#!/usr/bin/env bash
# Runs the whole suite. pytest exits 5 when it collects nothing: that is a failure here, never a pass.
set -u
cd "$(dirname "$0")/.."
python -m pytest "$@"
rc=$?
if [ "$rc" -eq 5 ]; then
  echo "ERROR: pytest collected no tests; treating that as a failure" >&2
  exit 1
fi
exit "$rc"
