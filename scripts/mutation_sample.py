"""Helpers of scripts/mutation-test.sh: pick a stratified random sample of mutmut's mutants, and report.

    python scripts/mutation_sample.py pick FRACTION      # prints mutant names, FRACTION of each module's (seed 0)
    python scripts/mutation_sample.py report [SAMPLE]    # surviving fraction per module and overall

The report counts a mutant as surviving when mutmut says ``survived`` (its covering tests pass) or ``no tests``
(no test runs its function). With a sample, each module's fraction is estimated from its sampled mutants and the
overall fraction weights the modules by their number of mutants, with a binomial standard error.
"""

from __future__ import annotations

import collections
import math
import random
import subprocess
import sys


def _results() -> dict[str, str]:
    out = subprocess.run([".venv/bin/mutmut", "results", "--all", "true"], capture_output=True, text=True,
                         check=True).stdout
    status = {}
    for line in out.splitlines():
        if ":" in line:
            name, st = line.rsplit(":", 1)
            status[name.strip()] = st.strip()
    return status


def _module(name: str) -> str:
    head = name.split("__mutmut_")[0]
    return head.rsplit(".x", 1)[0] if ".x" in head else head


def pick(fraction: float) -> None:
    by_module: dict[str, list[str]] = collections.defaultdict(list)
    for name in sorted(_results()):
        by_module[_module(name)].append(name)
    rng = random.Random(0)
    for names in by_module.values():
        for name in rng.sample(names, max(1, round(fraction * len(names)))):
            print(name)


def report(sample_file: str | None) -> None:
    status = _results()
    chosen = set(open(sample_file).read().split()) if sample_file else set(status)
    size: collections.Counter[str] = collections.Counter(_module(n) for n in status)
    counts: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    for name in chosen:
        counts[_module(name)][status[name]] += 1
    est = var = 0.0
    total = sum(size.values())
    done = ("killed", "survived", "no tests", "timeout", "suspicious")
    covered = sum(size[m] for m in size if any(counts[m][d] for d in done))  # modules with checked mutants
    print(f"{'module':45s} {'mutants':>8s} {'checked':>8s} {'killed':>7s} {'survived':>9s} {'no tests':>9s}  surviving")
    for mod in sorted(size):
        c = counts[mod]
        checked = sum(c[d] for d in done)
        alive = c["survived"] + c["no tests"]
        frac = alive / checked if checked else float("nan")
        print(f"{mod:45s} {size[mod]:8d} {checked:8d} {c['killed'] + c['timeout']:7d} {c['survived']:9d} "
              f"{c['no tests']:9d}  {frac:6.1%}")
        if checked:
            w = size[mod] / covered
            est += w * frac
            if sample_file:
                var += w * w * frac * (1 - frac) / checked * (1 - checked / size[mod])
    kind = "estimated from the sample" if sample_file else "of the checked mutants"
    err = f" +- {math.sqrt(var):.1%} (1 standard error)" if sample_file else ""
    print(f"surviving fraction ({kind}): {est:.1%}{err}; {total} mutants, {covered} in modules with checked ones")


if __name__ == "__main__":
    if sys.argv[1] == "pick":
        pick(float(sys.argv[2]))
    else:
        report(sys.argv[2] if len(sys.argv) > 2 else None)
