#!/usr/bin/env bash
# Mutation testing of metrics/ and gt/ with mutmut (configuration: [tool.mutmut] in pyproject.toml).
# Long (hours on 2 cores): not part of `make test`. Prints mutmut's summary; `mutmut results` lists survivors and
# `mutmut show NAME` shows one.
# Usage: scripts/mutation-test.sh [MAX_CHILDREN]
set -euo pipefail
cd "$(dirname "$0")/.."
make install >/dev/null
.venv/bin/python -m pip install --quiet "mutmut==3.10.0"
rm -rf mutants
.venv/bin/mutmut run --max-children "${1:-2}"
.venv/bin/python - <<'PYCODE'
import collections, subprocess
out = subprocess.run([".venv/bin/mutmut", "results", "--all", "true"], capture_output=True, text=True).stdout
status = collections.Counter(line.rsplit(":", 1)[1].strip() for line in out.splitlines() if ":" in line)
by_module = collections.defaultdict(collections.Counter)
for line in out.splitlines():
    if ":" in line:
        name, st = line.rsplit(":", 1)
        by_module[name.strip().split(".x_")[0].split(".xǁ")[0]][st.strip()] += 1
total = sum(status.values())
print(f"{total} mutants: " + ", ".join(f"{k} {v}" for k, v in status.most_common()))
print(f"surviving fraction: {status['survived'] / max(total, 1):.1%} (survived / all mutants)")
for mod, c in sorted(by_module.items()):
    n = sum(c.values())
    print(f"  {mod}: {n} mutants, {c['survived']} survived ({c['survived'] / n:.1%})")
PYCODE
