"""The typed results of a planning evaluation: per-sample values with validity, additive statistics, summaries.

``PlanningResult`` (one shot) holds every sample's per-step L2 / collision / GT collision as value + valid
(waymax style), the statistics they reduce to and the summary; ``PlanningStats`` add across batches (the
streaming :class:`~.streaming.PlanningMetric`); ``PlanningSummary.to_report()`` is report.json's ``planning``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data._checks import require
from hipad_data.errors import HipadInputError
from hipad_data.gt.waypoints import KEYFRAME_TOLERANCE_S
from hipad_data.metrics.modes import Protocol
from hipad_data.metrics.planning.aggregate import HorizonValues, StepStats, horizon_values
from hipad_data.metrics.planning.protocols import (
    BOUNDARY_PROTOCOL,
    PROTOCOLS,
    ObstacleSource,
    ProtocolSpec,
)

F64 = NDArray[np.float64]
B = NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class StepValues:
    """One quantity per (sample, step): ``value`` (S, T) (float64 metres for L2, bool for collisions) and
    ``valid`` (S, T) bool, the entries the protocol counts. Validated on construction."""

    value: NDArray[Any]
    valid: B

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """``value`` float64 or bool, ``valid`` bool of the same 2-D shape; a HipadInputError otherwise."""
        if not isinstance(self.value, np.ndarray) or self.value.dtype not in (np.float64, np.bool_) or \
                self.value.ndim != 2:
            raise HipadInputError("expected a (S, T) float64 or bool array", field="StepValues.value")
        require("StepValues.valid", self.valid, "b", self.value.shape)


@dataclass(frozen=True, slots=True)
class ObstacleCounts:
    """What the obstacles of the scored samples were made of: steps whose boxes came from a keyframe, were
    interpolated along their tracks or lie past the scene's end; boxes dropped for 0 lidar points and kept with an
    unknown count (-1) (None where the protocol does not filter on lidar points); the boxes left."""

    steps_at_keyframes: int
    steps_interpolated: int
    steps_past_end: int
    zero_lidar_pts_dropped: int | None
    unknown_lidar_pts_kept: int | None
    boxes: int

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Every count a non-negative int (or None where allowed)."""
        for name in ("steps_at_keyframes", "steps_interpolated", "steps_past_end", "zero_lidar_pts_dropped",
                     "unknown_lidar_pts_kept", "boxes"):
            v = getattr(self, name)
            if v is None and name in ("zero_lidar_pts_dropped", "unknown_lidar_pts_kept"):
                continue
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise HipadInputError(f"expected a count >= 0, got {v!r}", field=f"ObstacleCounts.{name}")

    def merge(self, other: ObstacleCounts) -> ObstacleCounts:
        """The counts of both sample sets together."""
        def add(a: int | None, b: int | None) -> int | None:
            return None if a is None or b is None else a + b

        return ObstacleCounts(self.steps_at_keyframes + other.steps_at_keyframes,
                              self.steps_interpolated + other.steps_interpolated,
                              self.steps_past_end + other.steps_past_end,
                              add(self.zero_lidar_pts_dropped, other.zero_lidar_pts_dropped),
                              add(self.unknown_lidar_pts_kept, other.unknown_lidar_pts_kept), self.boxes + other.boxes)

    def to_report(self) -> dict[str, int]:
        """report.json's ``planning.obstacles`` (the lidar counts only where the protocol filters on them)."""
        out = {"steps_at_keyframes": self.steps_at_keyframes, "steps_interpolated": self.steps_interpolated,
               "steps_past_end": self.steps_past_end}
        if self.zero_lidar_pts_dropped is not None and self.unknown_lidar_pts_kept is not None:
            out["zero_lidar_pts_dropped"] = self.zero_lidar_pts_dropped
            out["unknown_lidar_pts_kept"] = self.unknown_lidar_pts_kept
        out["boxes"] = self.boxes
        return out


@dataclass(frozen=True, slots=True)
class PlanningSummary:
    """One protocol's numbers over a set of samples (report.json's ``planning``): L2 in metres and collision,
    GT-collision and road-boundary rates (fractions) at 1 / 2 / 3 s; ``obstacles`` None where the protocol moves
    the current agents instead of taking future boxes; ``notes`` what a reader should know about the obstacles
    (without the report's ``planning:`` prefix)."""

    protocol: Protocol
    n_samples: int
    l2_m: HorizonValues
    collision: HorizonValues
    gt_collision: HorizonValues
    boundary: HorizonValues | None
    obstacles: ObstacleCounts | None
    notes: tuple[str, ...]

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Field types; a HipadInputError naming the field otherwise."""
        if not isinstance(self.protocol, Protocol):
            raise HipadInputError("expected a Protocol", field="PlanningSummary.protocol")
        if isinstance(self.n_samples, bool) or not isinstance(self.n_samples, int) or self.n_samples < 0:
            raise HipadInputError("expected a count >= 0", field="PlanningSummary.n_samples")

    @property
    def spec(self) -> ProtocolSpec:
        """The protocol's conventions."""
        return PROTOCOLS[self.protocol]

    def to_report(self) -> dict[str, Any]:
        """report.json's ``planning``: protocol, n_samples, L2, collision, gt_collision[, boundary][, obstacles]."""
        out: dict[str, Any] = {"protocol": self.protocol.value, "n_samples": self.n_samples,
                               "L2": self.l2_m.to_report(), "collision": self.collision.to_report(),
                               "gt_collision": self.gt_collision.to_report()}
        if self.boundary is not None:
            out["boundary"] = self.boundary.to_report()
        if self.obstacles is not None:
            out["obstacles"] = self.obstacles.to_report()
        return out


def obstacle_notes(counts: ObstacleCounts, spec: ProtocolSpec) -> tuple[str, ...]:
    """The notes a protocol's obstacles call for: boxes kept with an unknown lidar count, steps interpolated."""
    notes = []
    if counts.unknown_lidar_pts_kept:
        notes.append(f"{counts.unknown_lidar_pts_kept} of {counts.boxes} obstacle boxes have an unknown lidar point "
                     f"count (-1) and were kept by SparseDrive's num_lidar_pts > 0 filter")
    if counts.steps_interpolated and spec.obstacles is ObstacleSource.FUTURE_BOXES:
        notes.append(f"{counts.steps_interpolated} sample steps had no keyframe within {KEYFRAME_TOLERANCE_S} s of "
                     f"their time; their obstacles were interpolated along the tracks")
    return tuple(notes)


@dataclass(frozen=True, slots=True)
class PlanningStats:
    """The additive statistics of one protocol over a set of samples: ``n_samples`` scored, per-step
    :class:`StepStats` of L2 (metres), collision, GT collision and road-boundary hits (``has_boundary``: some
    sample had boundaries to test; the others count as no hit), and the obstacle counts. ``merge`` adds two
    disjoint sample sets; ``summary`` gives the reported numbers."""

    protocol: Protocol
    n_samples: int
    l2_m: StepStats
    collision: StepStats
    gt_collision: StepStats
    boundary: StepStats
    has_boundary: bool
    obstacles: ObstacleCounts

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Field types; a HipadInputError naming the field otherwise."""
        if not isinstance(self.protocol, Protocol):
            raise HipadInputError("expected a Protocol", field="PlanningStats.protocol")
        for name in ("l2_m", "collision", "gt_collision", "boundary"):
            if not isinstance(getattr(self, name), StepStats):
                raise HipadInputError("expected StepStats", field=f"PlanningStats.{name}")

    def merge(self, other: PlanningStats) -> PlanningStats:
        """The statistics of both sample sets together (same protocol)."""
        if other.protocol is not self.protocol:
            raise HipadInputError(f"cannot add {other.protocol} statistics to {self.protocol} ones",
                                  field="PlanningStats.protocol")
        return PlanningStats(self.protocol, self.n_samples + other.n_samples, self.l2_m.merge(other.l2_m),
                             self.collision.merge(other.collision), self.gt_collision.merge(other.gt_collision),
                             self.boundary.merge(other.boundary), self.has_boundary or other.has_boundary,
                             self.obstacles.merge(other.obstacles))

    def summary(self) -> PlanningSummary:
        """The reported numbers, aggregated as the protocol's spec says."""
        spec = PROTOCOLS[self.protocol]
        boundary_spec = PROTOCOLS[BOUNDARY_PROTOCOL]
        return PlanningSummary(
            self.protocol, self.n_samples, horizon_values(self.l2_m, spec.l2_aggregation),
            horizon_values(self.collision, spec.collision_aggregation),
            horizon_values(self.gt_collision, spec.collision_aggregation),
            horizon_values(self.boundary, boundary_spec.collision_aggregation) if self.has_boundary else None,
            self.obstacles if spec.obstacles is ObstacleSource.FUTURE_BOXES else None,
            obstacle_notes(self.obstacles, spec))


@dataclass(frozen=True, slots=True)
class PlanningResult:
    """One protocol's evaluation of S samples: ``token`` (S,) str; per-step :class:`StepValues` (S, 6) of L2
    (metres), collision (reported: GT collisions subtracted where the protocol does), GT collision and road-boundary
    hits (None without boundaries); their additive ``stats``; and the ``summary``."""

    token: NDArray[np.str_]
    l2_m: StepValues
    collision: StepValues
    gt_collision: StepValues
    boundary: StepValues | None
    stats: PlanningStats
    summary: PlanningSummary

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Every per-step table (S, 6) for the S tokens; a HipadInputError naming the field otherwise."""
        require("PlanningResult.token", self.token, "U", (None,))
        for name in ("l2_m", "collision", "gt_collision", "boundary"):
            v = getattr(self, name)
            if v is None and name == "boundary":
                continue
            if not isinstance(v, StepValues) or v.value.shape[0] != len(self.token):
                raise HipadInputError(f"expected StepValues with {len(self.token)} rows",
                                      field=f"PlanningResult.{name}")

    @property
    def obstacles(self) -> ObstacleCounts | None:
        """The obstacle counts as reported (None where the protocol moves the current agents)."""
        return self.summary.obstacles

    @property
    def notes(self) -> tuple[str, ...]:
        """The summary's notes."""
        return self.summary.notes

    def to_report(self) -> dict[str, Any]:
        """report.json's ``planning`` dict."""
        return self.summary.to_report()

    def per_sample_table(self) -> dict[str, Any]:
        """The ``planning_per_sample`` table's columns: token, l2_1 ... l2_6 (metres), collision_1 ... 6,
        gt_collision_1 ... 6 (0 / 1) and counted (1 where the sample is scored)."""
        out: dict[str, Any] = {"token": [str(t) for t in self.token]}
        for name, arr in (("l2", self.l2_m.value), ("collision", self.collision.value),
                          ("gt_collision", self.gt_collision.value)):
            for j in range(arr.shape[1]):
                out[f"{name}_{j + 1}"] = arr[:, j].astype(float)
        out["counted"] = self.collision.valid[:, 0].astype(float)
        return out
