#!/usr/bin/env bash
# Mutation testing of metrics/ and gt/ with mutmut (configuration: [tool.mutmut] in pyproject.toml).
# Not part of `make test`: every mutant reruns the tests that cover its function, hours on 2 cores for all ~8,700.
#   scripts/mutation-test.sh                 every mutant
#   scripts/mutation-test.sh --sample 0.15   a seeded random sample of 15 % of each module's mutants; the report
#                                            estimates each module's surviving fraction and the overall one
# Then `.venv/bin/mutmut results` lists the survivors and `.venv/bin/mutmut show NAME` shows one.
set -euo pipefail
cd "$(dirname "$0")/.."
sample=""
if [ "${1:-}" = "--sample" ]; then sample="$2"; fi
make install >/dev/null
.venv/bin/python -m pip install --quiet "mutmut==3.10.0"
rm -rf mutants
if [ -z "$sample" ]; then
  .venv/bin/mutmut run --max-children 2
else
  # Generate the mutants and the per-test statistics (mutmut needs a filter that matches: one mutant of a one-line
  # function), then run the sample.
  .venv/bin/mutmut run --max-children 2 "hipad_data.gt.writer.x_agents_path__mutmut_1" >/dev/null
  .venv/bin/python scripts/mutation_sample.py pick "$sample" > mutants/sample.txt
  xargs -a mutants/sample.txt .venv/bin/mutmut run --max-children 2
fi
.venv/bin/python scripts/mutation_sample.py report ${sample:+mutants/sample.txt}
