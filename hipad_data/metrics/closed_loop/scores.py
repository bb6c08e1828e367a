"""Driving score, success rate, efficiency, comfortness, multi-ability and penalty checks (reference/bench2drive.md)."""

from __future__ import annotations

import math
import os
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hipad_data._values import is_number
from hipad_data.errors import HipadInputError
from hipad_data.metrics.closed_loop.comfort import LOGGED_DT_S, load_trace, route_comfort
from hipad_data.metrics.closed_loop.modes import ComfortMode
from hipad_data.metrics.closed_loop.records import INFRACTION_KEYS, RouteInfo, route_number, scenario_type_from_name

#: Bench2Drive's fixed number of routes: a missing route counts 0 in DS and SR.
OFFICIAL_ROUTE_COUNT = 220
PENALTY = {"collisions_pedestrian": 0.5, "collisions_vehicle": 0.6, "collisions_layout": 0.65, "red_light": 0.7,
           "stop_infraction": 0.8, "scenario_timeouts": 0.7, "yield_emergency_vehicle_infractions": 0.7}
EFFICIENCY_MAX_PERCENT = 1000.0
_PERCENT = re.compile(r"\b\d+\.?\d*%")
_OUTSIDE = re.compile(r"\(([\d.]+)% of the completed route\)")
ABILITIES: dict[str, tuple[str, ...]] = {
    "Merging": ("CrossingBicycleFlow", "EnterActorFlow", "HighwayExit", "InterurbanActorFlow", "HighwayCutIn",
                "InterurbanAdvancedActorFlow", "MergerIntoSlowTraffic", "MergerIntoSlowTrafficV2",
                "NonSignalizedJunctionLeftTurn", "NonSignalizedJunctionRightTurn",
                "NonSignalizedJunctionLeftTurnEnterFlow", "ParkingExit", "SequentialLaneChange",
                "SignalizedJunctionLeftTurn", "SignalizedJunctionRightTurn", "SignalizedJunctionLeftTurnEnterFlow"),
    "Overtaking": ("Accident", "AccidentTwoWays", "ConstructionObstacle", "ConstructionObstacleTwoWays",
                   "HazardAtSideLane", "HazardAtSideLaneTwoWays", "ParkedObstacle", "ParkedObstacleTwoWays",
                   "VehicleOpensDoorTwoWays"),
    "Emergency_Brake": ("BlockedIntersection", "DynamicObjectCrossing", "HardBreakRoute",
                        "OppositeVehicleTakingPriority", "OppositeVehicleRunningRedLight", "ParkingCutIn",
                        "PedestrianCrossing", "ParkingCrossingPedestrian", "StaticCutIn", "VehicleTurningRoute",
                        "VehicleTurningRoutePedestrian", "ControlLoss"),
    "Give_Way": ("InvadingTurn", "YieldToEmergencyVehicle"),
    "Traffic_Signs": ("BlockedIntersection", "OppositeVehicleTakingPriority", "OppositeVehicleRunningRedLight",
                      "PedestrianCrossing", "VehicleTurningRoute", "VehicleTurningRoutePedestrian", "EnterActorFlow",
                      "CrossingBicycleFlow", "NonSignalizedJunctionLeftTurn", "NonSignalizedJunctionRightTurn",
                      "NonSignalizedJunctionLeftTurnEnterFlow", "SignalizedJunctionLeftTurn",
                      "SignalizedJunctionRightTurn", "SignalizedJunctionLeftTurnEnterFlow", "T_Junction",
                      "VanillaNonSignalizedTurn", "VanillaSignalizedTurnEncounterGreenLight",
                      "VanillaSignalizedTurnEncounterRedLight", "VanillaNonSignalizedTurnEncounterStopsign"),
}


@dataclass(frozen=True)
class ClosedLoopConfig:
    """How the closed-loop scores are computed; every field is checked on construction.

    denominator: DS / SR denominator (default: the routes file's route count, else 220); at least the number of
    scored routes. comfort_mode: a :class:`ComfortMode` (or its value). comfort_dt_s: the logged step of
    ``metric_info.json`` for the corrected comfortness (> 0). metric_dir: folder of ``<save_name>/metric_info.json``.
    """

    denominator: int | None = None
    comfort_mode: ComfortMode = ComfortMode.OFFICIAL
    comfort_dt_s: float = LOGGED_DT_S
    metric_dir: str | None = None

    def __post_init__(self) -> None:
        def bad(name: str, want: str) -> HipadInputError:
            return HipadInputError(f"expected {want}, got {getattr(self, name)!r}", field=f"ClosedLoopConfig.{name}")

        d = self.denominator
        if d is not None and (isinstance(d, bool) or not isinstance(d, int) or d < 1):
            raise bad("denominator", "None or an integer >= 1")
        try:
            object.__setattr__(self, "comfort_mode", ComfortMode(self.comfort_mode))
        except ValueError:
            raise bad("comfort_mode", "official or corrected") from None
        dt = self.comfort_dt_s
        if not is_number(dt) or not math.isfinite(dt) or dt <= 0:
            raise bad("comfort_dt_s", "a finite number of seconds > 0")
        if self.metric_dir is not None:
            if not isinstance(self.metric_dir, str | os.PathLike):
                raise bad("metric_dir", "None or a folder path")
            object.__setattr__(self, "metric_dir", os.fspath(self.metric_dir))


def _files(records: list[dict[str, Any]]) -> str:
    files = sorted({str(r.get("_file", "")) for r in records} - {""})
    return files[0] if len(files) == 1 else f"{len(files)} result files" if files else ""


def is_success(r: dict[str, Any]) -> bool:
    """Completed or Perfect, and every infraction list empty except min_speed_infractions."""
    return str(r["status"]) in ("Completed", "Perfect") and all(
        not v for k, v in r["infractions"].items() if k != "min_speed_infractions")


def route_efficiency(r: dict[str, Any]) -> float | None:
    """Mean of the first percentage of each min-speed message, values over 1000 % dropped (the official rule);
    None when the route has no usable message."""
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


def recomputed_penalty(r: dict[str, Any]) -> float:
    p = 1.0
    for key, coef in PENALTY.items():
        p *= coef ** len(r["infractions"].get(key, []))
    for msg in r["infractions"].get("outside_route_lanes", []):
        m = _OUTSIDE.search(str(msg))
        if m:
            p *= 1 - float(m.group(1)) / 100.0
    return p


def score_closed_loop(records: list[dict[str, Any]], routes: dict[str, RouteInfo] | None,
                      cfg: ClosedLoopConfig) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    notes: list[str] = []
    n_expected = cfg.denominator or (len(routes) if routes else OFFICIAL_ROUTE_COUNT)
    if len(records) > n_expected:
        # A denominator below the number of scored routes gives a DS over 100 and an SR over 100 %.
        source = ("--denominator" if cfg.denominator else "the routes file" if routes else
                  f"Bench2Drive's {OFFICIAL_ROUTE_COUNT} routes")
        raise HipadInputError(f"{len(records)} scored routes but the denominator is {n_expected} (from {source}): "
                              "it must be at least the number of routes", file=_files(records),
                              field="--denominator" if cfg.denominator else "records")
    if cfg.denominator:
        notes.append(f"driving score and success rate divided by {cfg.denominator} (--denominator)")
    rows = []
    for r in records:
        rid = str(r["route_id"])
        num = route_number(rid)
        if routes is not None:
            info = routes.get(num)
            if info is None:
                raise HipadInputError("route not in the routes file", file=r["_file"], record=rid, field="route_id")
            stype = info.scenario_type
        else:
            info = None
            if not r.get("scenario_name"):
                raise HipadInputError("no scenario_name and no --routes to tell the scenario type", file=r["_file"],
                                      record=rid, field="scenario_name")
            stype = scenario_type_from_name(str(r["scenario_name"]))
        s = r["scores"]
        penalty = recomputed_penalty(r)
        composed = max(s["score_route"] * penalty, 0.0)
        consistent = abs(penalty - s["score_penalty"]) <= 1e-3 and abs(composed - s["score_composed"]) <= 0.011
        rows.append({"route_id": rid, "route": num, "scenario_type": stype, "status": str(r["status"]),
                     "success": is_success(r), "score_route": float(s["score_route"]),
                     "score_penalty": float(s["score_penalty"]), "score_composed": float(s["score_composed"]),
                     "recomputed_penalty": penalty, "penalty_consistent": consistent,
                     "efficiency": route_efficiency(r), "comfort": None,
                     "n_infractions": sum(len(v) for v in r["infractions"].values()), "info": info,
                     "record": r})
    bad = [x["route_id"] for x in rows if not x["penalty_consistent"]]
    if bad:
        notes.append(f"{len(bad)} record(s) whose score_penalty / score_composed disagree with their infraction "
                     f"lists (hand-edited or truncated?): {', '.join(bad[:10])}")
    if len(rows) < n_expected:
        notes.append(f"{n_expected - len(rows)} of {n_expected} routes have no record: they count 0 in DS and SR")
    ds = sum(x["score_composed"] for x in rows) / n_expected
    sr = 100.0 * sum(x["success"] for x in rows) / n_expected
    effs = [x["efficiency"] for x in rows if x["efficiency"] is not None]
    dropped = [x["route_id"] for x in rows if x["record"]["infractions"].get("min_speed_infractions")
               and x["efficiency"] is None]
    if dropped:
        notes.append(f"{len(dropped)} route(s) have only min-speed values over 1000 %: skipped (the official "
                     f"script divides by zero there)")
    comfort = None
    if cfg.metric_dir:
        official = cfg.comfort_mode is ComfortMode.OFFICIAL
        vals = []
        if not Path(cfg.metric_dir).is_dir():
            raise HipadInputError("no such folder", file=cfg.metric_dir, field="--metric-dir")
        for x in rows:
            save = x["record"].get("save_name")
            if not save:
                raise HipadInputError("no save_name: comfortness needs <metric-dir>/<save_name>/metric_info.json",
                                      file=x["record"]["_file"], record=x["route_id"], field="save_name")
            path = Path(cfg.metric_dir) / str(save) / "metric_info.json"
            if not path.is_file():
                raise HipadInputError("no metric_info.json for this route", file=str(path), record=x["route_id"],
                                      field="save_name")
            x["comfort"] = route_comfort(load_trace(path), official, cfg.comfort_dt_s)
            vals.append(x["comfort"])
        comfort = 100.0 * sum(vals) / len(vals) if vals else None
    else:
        notes.append("comfortness needs --metric-dir (the folders holding metric_info.json)")
    abilities: dict[str, Any] = {}
    junction_known = routes is not None and any(i.junction_waypoint is not None for i in routes.values())
    for name, types in ABILITIES.items():
        mine = [x for x in rows if x["scenario_type"] in types]
        wins = sum(x["success"] for x in mine)
        if name == "Traffic_Signs" and junction_known:
            for x in mine:
                info = x["info"]
                if x["success"] or info is None or info.junction_waypoint is None or not info.n_waypoints:
                    continue
                inf = x["record"]["infractions"]
                past = x["score_route"] > 100.0 * (info.junction_waypoint + 8) / info.n_waypoints
                if past and not inf.get("red_light") and not inf.get("stop_infraction"):
                    wins += 1
        abilities[name] = 100.0 * wins / len(mine) if mine else math.nan
    abilities["mean"] = float(sum(abilities[k] for k in ABILITIES) / len(ABILITIES))
    credit = "with junction credit from the routes file" if junction_known else \
        "without junction credit (lower bound)"
    if not junction_known:
        notes.append("Traffic_Signs is without junction credit (lower bound): the official partial credit needs "
                     "each route's first junction waypoint, which only CARLA's map gives")
    notes.append("scenario types from " + ("the routes file" if routes is not None else "the records' scenario_name"))
    infractions = Counter({k: 0 for k in INFRACTION_KEYS})
    for x in rows:
        for k, v in x["record"]["infractions"].items():
            infractions[k] += len(v)
    report = {"closed_loop": {
        "driving_score": ds, "success_rate": sr, "efficiency": sum(effs) / len(effs) if effs else None,
        "comfortness": comfort, "abilities": abilities, "n_routes": len(rows), "n_expected": n_expected,
        "infractions": dict(infractions), "comfort_mode": cfg.comfort_mode.value, "traffic_signs": credit,
        "notes": notes}}
    per_route = [{k: v for k, v in x.items() if k not in ("info", "record")} for x in rows]
    return report, per_route
