"""A converter over seeds instead of files, to exercise the conversion driver (resume, failures, SIGKILL).

``tests/driver_harness.py OUT --clips N [--sleep S] [--workers W]`` runs it through the driver, sleeping S
seconds per clip (so that a test can kill it midway); this module itself uses only the clip model.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.testing.clips import make_clip


@dataclass(frozen=True, slots=True)
class SeedUnit:
    """One conversion unit of the synthetic source used by the driver tests; ``fail`` / ``crash`` / ``sleep_s``
    make it raise an input error, kill its process, or take time."""
    seed: int
    sleep_s: float = 0.0
    fail: bool = False
    crash: bool = False
    n_frames: int = 8
    #: If set, each try writes an empty ``<pid_dir>/<clip_id>.<pid>`` before it sleeps (a test kills that pid).
    pid_dir: str = ""

    @property
    def clip_id(self) -> str:
        """The clip id this unit produces."""
        return f"synthetic-{self.seed:04d}"

    @property
    def fingerprint(self) -> str:
        """The fingerprint that decides whether a cached clip of this unit is up to date."""
        return f"seed={self.seed};frames={self.n_frames}"


def convert_seed(unit: SeedUnit) -> Clip:
    """Convert one synthetic unit into a small random clip (or fail / crash as the unit asks)."""
    if unit.pid_dir:
        with open(os.path.join(unit.pid_dir, f"{unit.clip_id}.{os.getpid()}"), "w"):
            pass
    time.sleep(unit.sleep_s)
    if unit.fail:
        raise HipadInputError("synthetic failure", file=f"seed{unit.seed}.json", record=unit.clip_id, field="x")
    if unit.crash:
        raise RuntimeError("synthetic bug")
    return make_clip(unit.seed, n_frames=unit.n_frames)
