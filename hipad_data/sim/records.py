"""Bench2Drive leaderboard records of a log-replay run (reference/simulation.md 2.6-2.8): penalties, status,
scores and the result file that ``hipad-eval --closed-loop`` reads unchanged."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

INFRACTION_KEYS = ("collisions_layout", "collisions_pedestrian", "collisions_vehicle", "red_light", "stop_infraction",
                   "outside_route_lanes", "min_speed_infractions", "yield_emergency_vehicle_infractions",
                   "scenario_timeouts", "route_dev", "vehicle_blocked", "route_timeout")
#: Penalty coefficient per event (leaderboard ``PENALTY_VALUE_DICT``).
PENALTY = {"collisions_pedestrian": 0.5, "collisions_vehicle": 0.6, "collisions_layout": 0.65, "red_light": 0.7,
           "stop_infraction": 0.8, "yield_emergency_vehicle_infractions": 0.7, "scenario_timeouts": 0.7}
#: Lists that do not prevent a success (the scorer's rule).
NOT_FAILING = ("min_speed_infractions",)


def fmt_location(x: float, y: float, z: float = 0.0) -> str:
    """A leaderboard location '(x=.., y=.., z=..)' in CARLA's left-handed frame (y flipped), 3 decimals."""
    return f"(x={round(x, 3)}, y={round(-y, 3)}, z={round(z, 3)})"


def score_penalty(infractions: Mapping[str, Sequence[str]], outside_pct: float) -> float:
    """Product of the coefficients (one factor per event) x (1 - outside_route_lanes % / 100) (unrounded pct)."""
    p = 1.0
    for key, coef in PENALTY.items():
        p *= coef ** len(infractions.get(key, ()))
    return p * (1.0 - outside_pct / 100.0)


def status_of(completion: float, infractions: Mapping[str, Sequence[str]], failure: str | None) -> str:
    """'Perfect' / 'Completed' at 100 % (without / with any listed infraction, every list counted), else
    'Failed' or 'Failed - <reason>'."""
    n = sum(len(v) for v in infractions.values())
    if completion >= 100.0:
        return "Perfect" if n == 0 else "Completed"
    return f"Failed - {failure}" if failure else "Failed"


@dataclass(frozen=True)
class RouteOutcome:
    """What a run produced: completion (%), infractions (12 lists), the outside-route percentage, the failure
    reason (None when none), route length (m), simulated and wall seconds."""

    completion: float
    infractions: dict[str, list[str]]
    outside_pct: float
    failure: str | None
    route_length_m: float
    duration_game_s: float
    duration_system_s: float


def make_record(outcome: RouteOutcome, route_id: str, scenario_name: str, town: str, weather_id: str,
                index: int) -> dict[str, Any]:
    """One ``_checkpoint.records[]`` entry (every key the leaderboard writes; the save_name suffix is fixed)."""
    inf = {k: list(outcome.infractions.get(k, [])) for k in INFRACTION_KEYS}
    penalty = score_penalty(inf, outcome.outside_pct)
    route = outcome.completion
    return {
        "index": index, "route_id": route_id, "scenario_name": scenario_name, "weather_id": weather_id,
        "town_name": town, "save_name": f"{route_id}_{town}_{scenario_name}_{weather_id}_01_01_00_00_00",
        "status": status_of(route, inf, outcome.failure), "num_infractions": sum(len(v) for v in inf.values()),
        "infractions": inf,
        "scores": {"score_route": round(float(route), 6), "score_penalty": round(float(penalty), 6),
                   "score_composed": round(max(float(route) * penalty, 0.0), 6)},
        "meta": {"route_length": round(outcome.route_length_m, 3), "duration_game": round(outcome.duration_game_s, 3),
                 "duration_system": round(outcome.duration_system_s, 3)},
    }


def is_success(record: Mapping[str, Any]) -> bool:
    """Completed / Perfect with every list except min_speed_infractions empty."""
    inf = record["infractions"]
    return str(record["status"]) in ("Completed", "Perfect") and all(
        not v for k, v in inf.items() if k not in NOT_FAILING)


def results_file(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The merged results document: records, driving score and success rate over their own count N."""
    n = len(records)
    ds = sum(float(r["scores"]["score_composed"]) for r in records) / n if n else 0.0
    sr = sum(is_success(r) for r in records) / n if n else 0.0
    return {"_checkpoint": {"records": list(records)}, "driving score": ds, "success rate": sr, "eval num": n}
