"""Run the seeded synthetic converter through the conversion driver (for the SIGKILL / resume test).

    python tests/driver_harness.py OUT --clips N [--sleep S] [--workers W] [--executor ray --ray-address ADDR]
"""

from __future__ import annotations

import argparse

from hipad_data.converters.driver import run_conversion
from hipad_data.testing.synthetic_source import SeedUnit, convert_seed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--clips", type=int, default=6)
    ap.add_argument("--sleep", type=float, default=0.0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--executor", default="process")
    ap.add_argument("--ray-address", default=None)
    a = ap.parse_args(argv)
    units = [SeedUnit(i, a.sleep) for i in range(a.clips)]
    report = run_conversion(convert_seed, units, a.out, workers=a.workers, executor=a.executor,
                            ray_address=a.ray_address)
    print(f"converted {len(report.converted)} skipped {len(report.skipped)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
