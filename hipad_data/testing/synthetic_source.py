"""A converter over seeds instead of files, to exercise the conversion driver (resume, failures, SIGKILL).

``python -m hipad_data.testing.synthetic_source OUT --clips N [--sleep S] [--fail SEED] [--workers W]``
converts N seeded clips into OUT, sleeping S seconds per clip (so that a test can kill it midway).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

from hipad_data.clip import Clip
from hipad_data.converters.driver import run_conversion
from hipad_data.errors import HipadInputError
from hipad_data.testing.clips import make_clip


@dataclass(frozen=True, slots=True)
class SeedUnit:
    seed: int
    sleep_s: float = 0.0
    fail: bool = False
    crash: bool = False
    n_frames: int = 8

    @property
    def clip_id(self) -> str:
        return f"synthetic-{self.seed:04d}"

    @property
    def fingerprint(self) -> str:
        return f"seed={self.seed};frames={self.n_frames}"


def convert_seed(unit: SeedUnit) -> Clip:
    time.sleep(unit.sleep_s)
    if unit.fail:
        raise HipadInputError("synthetic failure", file=f"seed{unit.seed}.json", record=unit.clip_id, field="x")
    if unit.crash:
        raise RuntimeError("synthetic bug")
    return make_clip(unit.seed, n_frames=unit.n_frames)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--clips", type=int, default=6)
    ap.add_argument("--sleep", type=float, default=0.0)
    ap.add_argument("--workers", type=int, default=1)
    a = ap.parse_args(argv)
    units = [SeedUnit(i, a.sleep) for i in range(a.clips)]
    report = run_conversion(convert_seed, units, a.out, workers=a.workers)
    print(f"converted {len(report.converted)} skipped {len(report.skipped)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
