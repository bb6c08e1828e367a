"""The Bench2Drive closed-loop scores as named aggregations of :class:`~.rows.RouteRow` (pure functions).

Each docstring names its formula in /work/shared/reference/bench2drive.md ("Closed-loop scoring"). The sums run
over the rows in record order, as the official scripts do, so that the numbers are the same to the last bit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from hipad_data.metrics.closed_loop.records import INFRACTION_KEYS, RouteInfo
from hipad_data.metrics.closed_loop.rows import RouteRow

#: Bench2Drive's fixed number of routes: a missing route counts 0 in DS and SR.
OFFICIAL_ROUTE_COUNT = 220
#: Waypoints past a route's first junction waypoint after which a failed Traffic_Signs route still counts.
JUNCTION_CREDIT_WAYPOINTS = 8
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


def expected_routes(denominator: int | None, routes: Mapping[str, RouteInfo] | None) -> int:
    """The DS / SR denominator: ``denominator`` when given, else the routes file's route count, else
    :data:`OFFICIAL_ROUTE_COUNT` (reference: "fixed denominator: a missing route counts 0")."""
    return denominator or (len(routes) if routes else OFFICIAL_ROUTE_COUNT)


def driving_score(rows: Sequence[RouteRow], n_expected: int) -> float:
    """Driving Score = sum(score_composed) / ``n_expected`` (reference: "Driving Score = sum(score_composed) /
    220"), in [0, 100]; a route without a row counts 0."""
    return sum(x.score_composed for x in rows) / n_expected


def success_rate(rows: Sequence[RouteRow], n_expected: int) -> float:
    """Success Rate, percent = 100 * #success / ``n_expected`` (reference: "Success Rate = #success / 220")."""
    return 100.0 * sum(x.success for x in rows) / n_expected


def efficiency(rows: Sequence[RouteRow]) -> float | None:
    """Efficiency, percent: the mean over the routes that have one of their per-route efficiency (reference:
    "then the mean over routes that have any"); None when none has."""
    effs = [x.efficiency for x in rows if x.efficiency is not None]
    return sum(effs) / len(effs) if effs else None


def efficiency_skipped(rows: Sequence[RouteRow]) -> list[str]:
    """Route ids with min-speed messages but no efficiency (every value over 1000 %: the official script
    divides by zero there; here they are skipped)."""
    return [x.route_id for x in rows if x.infractions.get("min_speed_infractions") and x.efficiency is None]


def comfortness(rows: Sequence[RouteRow]) -> float | None:
    """Comfortness (smoothness), percent: 100 * the mean over the routes of the fraction of smooth chunks
    (reference: "Overall comfortness = mean over all records (published as a percentage)"); None when no row
    has a comfort value (no ``metric_info.json`` read)."""
    vals = [x.comfort for x in rows if x.comfort is not None]
    return 100.0 * sum(vals) / len(vals) if vals else None


def junction_credit_known(routes: Mapping[str, RouteInfo] | None) -> bool:
    """Whether the routes file gives first junction waypoints (needed for the Traffic_Signs partial credit)."""
    return routes is not None and any(i.junction_waypoint is not None for i in routes.values())


def _junction_credit(x: RouteRow) -> bool:
    """A failed Traffic_Signs route that still counts: completion above (first junction waypoint + 8) / route
    waypoints, in percent, and no red-light or stop infraction."""
    info = x.info
    if x.success or info is None or info.junction_waypoint is None or not info.n_waypoints:
        return False
    past = x.score_route > 100.0 * (info.junction_waypoint + JUNCTION_CREDIT_WAYPOINTS) / info.n_waypoints
    return past and not x.infractions.get("red_light") and not x.infractions.get("stop_infraction")


def multi_ability(rows: Sequence[RouteRow], routes: Mapping[str, RouteInfo] | None) -> dict[str, float]:
    """Success rate per ability, percent, and their ``mean`` (reference: "Multi-ability: each route's success
    counts for every ability whose list has the route's scenario type; routes missing from the results are
    excluded from both numerator and denominator ... Mean = average of the 5"). NaN for an ability without a
    scored route. Traffic_Signs adds the official partial credit when the routes file gives junction
    waypoints (:func:`junction_credit_known`), else it is a lower bound."""
    credit = junction_credit_known(routes)
    abilities: dict[str, float] = {}
    for name, types in ABILITIES.items():
        mine = [x for x in rows if x.scenario_type in types]
        wins = sum(x.success for x in mine)
        if name == "Traffic_Signs" and credit:
            wins += sum(_junction_credit(x) for x in mine)
        abilities[name] = 100.0 * wins / len(mine) if mine else math.nan
    abilities["mean"] = float(sum(abilities[k] for k in ABILITIES) / len(ABILITIES))
    return abilities


def infraction_counts(rows: Sequence[RouteRow]) -> dict[str, int]:
    """Infractions summed over the routes: every key of :data:`~.records.INFRACTION_KEYS` (0 if none), then any
    other key in the order first met."""
    counts = {k: 0 for k in INFRACTION_KEYS}
    for x in rows:
        for k, c in x.infractions.items():
            counts[k] = counts.get(k, 0) + c
    return counts
