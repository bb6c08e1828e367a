"""Per-sample, per-step values -> the 1 / 2 / 3 s horizon values, through additive sufficient statistics.

``step_stats`` reduces (S, T) values and their validity to sums and counts that add across batches
(:meth:`StepStats.merge`); ``horizon_values`` turns them into the reported numbers under one
:class:`~.protocols.Aggregation`. One shot is one batch, so a streaming metric and a whole evaluation share the
code (reference/planning-metrics.md, test vector e = [.1 ... .6], c = [0, 0, 0, 1, 0, 0]).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hipad_data._checks import require
from hipad_data.errors import HipadInputError
from hipad_data.metrics.modes import Protocol
from hipad_data.metrics.planning.constants import HORIZONS_S, horizon_steps
from hipad_data.metrics.planning.protocols import PROTOCOLS, Aggregation

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
B = NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class HorizonValues:
    """One metric at each horizon of :data:`~.constants.HORIZONS_S` (1, 2, 3 s) and their mean (NaN where a
    horizon has no data; the unit is the metric's: metres for L2, a fraction for rates)."""

    at_horizon: tuple[float, ...]
    avg: float

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """One float per horizon; a HipadInputError naming the field otherwise."""
        if len(self.at_horizon) != len(HORIZONS_S) or not all(isinstance(v, float) for v in self.at_horizon):
            raise HipadInputError(f"expected {len(HORIZONS_S)} floats", field="HorizonValues.at_horizon")
        if not isinstance(self.avg, float):
            raise HipadInputError("expected a float", field="HorizonValues.avg")

    def to_report(self) -> dict[str, float]:
        """``{"1s": ..., "2s": ..., "3s": ..., "avg": ...}`` as in report.json."""
        return {**{f"{h}s": v for h, v in zip(HORIZONS_S, self.at_horizon, strict=True)}, "avg": self.avg}


@dataclass(frozen=True, slots=True)
class StepStats:
    """Additive statistics of one per-step quantity over a set of samples.

    ``total`` (T,) float64: the sum of the valid values at each step; ``count`` (T,) int64: the valid entries at
    each step; ``any_total`` (H,) float64: over the samples valid at every step of horizon h, the sum of their
    maximum over those steps; ``any_count`` (H,) int64: how many such samples.
    """

    total: F64
    count: I64
    any_total: F64
    any_count: I64

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Shapes and dtypes as documented; a HipadInputError naming the field otherwise."""
        require("StepStats.total", self.total, "f8", (None,))
        require("StepStats.count", self.count, "i8", self.total.shape)
        require("StepStats.any_total", self.any_total, "f8", (len(HORIZONS_S),))
        require("StepStats.any_count", self.any_count, "i8", (len(HORIZONS_S),))

    def merge(self, other: StepStats) -> StepStats:
        """The statistics of both sample sets together."""
        if self.total.shape != other.total.shape:
            raise HipadInputError(f"{len(other.total)} steps do not add to {len(self.total)}", field="StepStats.total")
        return StepStats(self.total + other.total, self.count + other.count, self.any_total + other.any_total,
                         self.any_count + other.any_count)


def step_stats(per_step: F64, valid: B) -> StepStats:
    """The statistics of (S, T) values whose (S, T) ``valid`` marks the counted entries (values elsewhere are
    ignored: they may be anything, NaN included)."""
    values = np.asarray(per_step, np.float64)
    total = np.where(valid, values, 0).sum(axis=0)
    count = valid.sum(axis=0).astype(np.int64)
    any_total, any_count = np.zeros(len(HORIZONS_S)), np.zeros(len(HORIZONS_S), np.int64)
    for i, h in enumerate(HORIZONS_S):
        n = horizon_steps(h)
        rows = valid[:, :n].all(axis=1)
        any_count[i] = int(rows.sum())
        if rows.any():
            any_total[i] = values[rows, :n].max(axis=1).sum()
    return StepStats(np.asarray(total, np.float64), count, any_total, any_count)


def horizon_values(stats: StepStats, aggregation: Aggregation) -> HorizonValues:
    """The value at each horizon h (its first n = 2h steps) and their mean:

    - ``at_step``: the mean over samples of step n (UniAD);
    - ``mean_of_steps``: the mean over steps 1..n of each step's mean over samples (stp3, VAD, SparseDrive);
    - ``any_of_steps``: the mean over the samples valid at steps 1..n of their maximum there (BEV-Planner's
      "any collision in 1..n").
    """
    out: list[float] = []
    with np.errstate(invalid="ignore"):
        cnt = stats.count
        step_mean = np.where(cnt > 0, stats.total / np.maximum(cnt, 1), np.nan)
        for i, h in enumerate(HORIZONS_S):
            n = horizon_steps(h)
            if aggregation is Aggregation.AT_STEP:
                v = float(step_mean[n - 1])
            elif aggregation is Aggregation.ANY_OF_STEPS:
                k = int(stats.any_count[i])
                v = float(stats.any_total[i] / k) if k else float("nan")
            else:
                v = float(np.mean(step_mean[:n]))
            out.append(v)
    return HorizonValues(tuple(out), float(np.mean(out)))


def aggregate(per_step: F64, valid: B, protocol: Protocol, kind: str) -> dict[str, float]:
    """Per-sample per-step values (S, 6) -> ``{"1s", "2s", "3s", "avg"}`` under ``protocol``'s aggregation of
    ``kind`` (``"l2"``, or any other name for a collision rate). ``valid`` (S, 6) marks the counted entries."""
    spec = PROTOCOLS[protocol]
    how = spec.l2_aggregation if kind == "l2" else spec.collision_aggregation
    return horizon_values(step_stats(per_step, valid), how).to_report()


def l2_per_step(pred: F64, gt: F64) -> F64:
    """(..., T) Euclidean distances in metres between (..., T, 2) predicted and GT waypoints of one frame."""
    d = pred - gt
    return np.asarray(np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2))
