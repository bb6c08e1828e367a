"""One typed row per route (:class:`RouteRow`): the per-route values the closed-loop scores aggregate.

:func:`route_rows` turns leaderboard records (``_checkpoint.records``, see :mod:`.records`) into rows; the
per-route rules (success, efficiency, the recomputed penalty) are pure functions of one record, named after the
reference (/work/shared/reference/bench2drive.md, "Closed-loop scoring"); :func:`add_comfort` fills in the
comfortness from ``metric_info.json``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from hipad_data.errors import HipadInputError
from hipad_data.metrics.closed_loop.comfort import load_trace, route_comfort
from hipad_data.metrics.closed_loop.modes import ComfortMode
from hipad_data.metrics.closed_loop.records import (
    SCORE_RANGES,
    STATUSES,
    RouteInfo,
    check_record,
    route_number,
    scenario_type_from_name,
)

#: The leaderboard's penalty factor per infraction (outside_route_lanes: 1 - percent / 100; min speed: none).
PENALTY = {"collisions_pedestrian": 0.5, "collisions_vehicle": 0.6, "collisions_layout": 0.65, "red_light": 0.7,
           "stop_infraction": 0.8, "scenario_timeouts": 0.7, "yield_emergency_vehicle_infractions": 0.7}
#: Efficiency values over this percentage are dropped (the official rule).
EFFICIENCY_MAX_PERCENT = 1000.0
#: Tolerances of the consistency check between a record's scores and its infraction lists.
PENALTY_TOLERANCE = 1e-3
COMPOSED_TOLERANCE_PERCENT = 0.011
_PERCENT = re.compile(r"\b\d+\.?\d*%")
_OUTSIDE = re.compile(r"\(([\d.]+)% of the completed route\)")


def is_success(r: Mapping[str, Any]) -> bool:
    """Success of one record: status Completed or Perfect, and every infraction list empty except
    ``min_speed_infractions`` (reference: "success = status in {Completed, Perfect} and every infraction list
    except min_speed_infractions is empty")."""
    return str(r["status"]) in ("Completed", "Perfect") and all(
        not v for k, v in r["infractions"].items() if k != "min_speed_infractions")


def route_efficiency(r: Mapping[str, Any]) -> float | None:
    """Efficiency of one record, percent: the mean of the first percentage (``\\b\\d+\\.?\\d*%``) of each
    min-speed message, values over 1000 % dropped (the official rule); None when the route has no usable
    message."""
    vals = []
    for msg in r["infractions"].get("min_speed_infractions", []):
        m = _PERCENT.search(str(msg))
        if m is None:
            continue
        v = float(m.group().rstrip("%"))
        if v > EFFICIENCY_MAX_PERCENT:
            continue
        vals.append(v)
    return sum(vals) / len(vals) if vals else None


def recomputed_penalty(r: Mapping[str, Any]) -> float:
    """The penalty factor recomputed from the infraction lists: the product of :data:`PENALTY` per infraction
    and of (1 - percent / 100) per outside-route-lanes message (reference: "score_penalty = product over
    infractions of ...")."""
    p = 1.0
    for key, coef in PENALTY.items():
        p *= coef ** len(r["infractions"].get(key, []))
    for msg in r["infractions"].get("outside_route_lanes", []):
        m = _OUTSIDE.search(str(msg))
        if m:
            p *= 1 - float(m.group(1)) / 100.0
    return p


@dataclass(frozen=True)
class RouteRow:
    """One scored route. Percentages are in [0, 100] (``score_route``: route completion; ``score_composed``:
    the record's composed score; ``efficiency``: percent of the surrounding traffic's speed, may exceed 100);
    ``score_penalty`` and ``recomputed_penalty`` are factors; ``comfort`` is the fraction of smooth 20-step
    chunks in [0, 1] (None until :func:`add_comfort`). ``infractions``: the count of each infraction list, in
    the record's order; ``info``: the route's entry of the routes file (None without one); ``save_name``: the
    folder of its ``metric_info.json``; ``file``: the results file it came from. Validated on construction."""

    route_id: str
    route: str
    scenario_type: str
    status: str
    success: bool
    score_route: float
    score_penalty: float
    score_composed: float
    recomputed_penalty: float
    penalty_consistent: bool
    efficiency: float | None
    comfort: float | None
    n_infractions: int
    infractions: dict[str, int]
    info: RouteInfo | None
    save_name: str | None
    file: str

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Types and ranges of every field; raises :class:`HipadInputError` naming the route and the field."""
        def bad(name: str, want: str) -> HipadInputError:
            return HipadInputError(f"expected {want}, got {getattr(self, name)!r}", file=self.file,
                                   record=str(self.route_id), field=f"RouteRow.{name}")

        for name in ("route_id", "route", "scenario_type", "status", "file"):
            if not isinstance(getattr(self, name), str):
                raise bad(name, "a string")
        if not self.route_id:
            raise bad("route_id", "a route name")
        if not self.status.startswith(STATUSES):
            raise bad("status", "Perfect, Completed or Failed - ...")
        for name in ("success", "penalty_consistent"):
            if not isinstance(getattr(self, name), bool):
                raise bad(name, "a bool")
        for name, hi in (*SCORE_RANGES.items(), ("comfort", 1.0), ("efficiency", EFFICIENCY_MAX_PERCENT)):
            v = getattr(self, name)
            if v is None and name in ("comfort", "efficiency"):
                continue
            if not _real(v) or not 0.0 <= v <= hi:
                raise bad(name, f"a number in [0, {hi:g}]")
        if not _real(self.recomputed_penalty) or not math.isfinite(self.recomputed_penalty):
            raise bad("recomputed_penalty", "a finite number")
        if not isinstance(self.infractions, dict) or not all(
                isinstance(k, str) and isinstance(c, int) and not isinstance(c, bool) and c >= 0
                for k, c in self.infractions.items()):
            raise bad("infractions", "{infraction: count >= 0}")
        if self.n_infractions != sum(self.infractions.values()):
            raise bad("n_infractions", f"the sum of the infraction counts ({sum(self.infractions.values())})")
        if self.info is not None and not isinstance(self.info, RouteInfo):
            raise bad("info", "None or a RouteInfo")
        if self.save_name is not None and not isinstance(self.save_name, str):
            raise bad("save_name", "None or a string")

    def to_table_row(self) -> dict[str, Any]:
        """The row of ``closed_loop_per_route`` (``hipad-eval --csv``): the scalar fields, in field order."""
        return {"route_id": self.route_id, "route": self.route, "scenario_type": self.scenario_type,
                "status": self.status, "success": self.success, "score_route": self.score_route,
                "score_penalty": self.score_penalty, "score_composed": self.score_composed,
                "recomputed_penalty": self.recomputed_penalty, "penalty_consistent": self.penalty_consistent,
                "efficiency": self.efficiency, "comfort": self.comfort, "n_infractions": self.n_infractions}


def _real(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def route_rows(records: Sequence[Mapping[str, Any]], routes: Mapping[str, RouteInfo] | None) -> list[RouteRow]:
    """One :class:`RouteRow` per record, in record order. ``records``: leaderboard records (as
    :func:`~.records.load_records` returns them; each is checked again); ``routes``: the routes file by route id
    (its scenario types), or None (then each record's ``scenario_name`` gives the type). A record whose route
    the routes file lacks, or that has no scenario name without one, is an error naming it."""
    rows = []
    for r in records:
        rid = str(r.get("route_id", ""))
        file = str(r.get("_file", ""))
        check_record(r, rid, file)
        num = route_number(rid)
        if routes is not None:
            info = routes.get(num)
            if info is None:
                raise HipadInputError("route not in the routes file", file=file, record=rid, field="route_id")
            stype = info.scenario_type
        else:
            info = None
            if not r.get("scenario_name"):
                raise HipadInputError("no scenario_name and no --routes to tell the scenario type", file=file,
                                      record=rid, field="scenario_name")
            stype = scenario_type_from_name(str(r["scenario_name"]))
        s = r["scores"]
        penalty = recomputed_penalty(r)
        composed = max(s["score_route"] * penalty, 0.0)
        consistent = (abs(penalty - s["score_penalty"]) <= PENALTY_TOLERANCE
                      and abs(composed - s["score_composed"]) <= COMPOSED_TOLERANCE_PERCENT)
        counts = {str(k): len(v) for k, v in r["infractions"].items()}
        save = r.get("save_name")
        rows.append(RouteRow(rid, num, stype, str(r["status"]), is_success(r), float(s["score_route"]),
                             float(s["score_penalty"]), float(s["score_composed"]), penalty, consistent,
                             route_efficiency(r), None, sum(counts.values()), counts, info,
                             str(save) if save else None, file))
    return rows


def add_comfort(rows: Sequence[RouteRow], metric_dir: str | Path, mode: ComfortMode,
                dt_s: float) -> list[RouteRow]:
    """The rows with ``comfort`` from ``<metric_dir>/<save_name>/metric_info.json``
    (:func:`~.comfort.route_comfort` in ``mode``; ``dt_s``: the logged step, seconds, for the corrected mode).
    A missing folder, save name or file is an error naming the route."""
    if not Path(metric_dir).is_dir():
        raise HipadInputError("no such folder", file=str(metric_dir), field="--metric-dir")
    official = mode is ComfortMode.OFFICIAL
    out = []
    for x in rows:
        if not x.save_name:
            raise HipadInputError("no save_name: comfortness needs <metric-dir>/<save_name>/metric_info.json",
                                  file=x.file, record=x.route_id, field="save_name")
        path = Path(metric_dir) / x.save_name / "metric_info.json"
        if not path.is_file():
            raise HipadInputError("no metric_info.json for this route", file=str(path), record=x.route_id,
                                  field="save_name")
        out.append(replace(x, comfort=route_comfort(load_trace(path), official, dt_s)))
    return out
