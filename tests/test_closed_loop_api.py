"""Closed loop as typed rows and named aggregations: hand-worked records, and the published numbers through them."""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path
from typing import Any

import pytest

from hipad_data.errors import HipadInputError
from hipad_data.metrics.closed_loop import (
    OFFICIAL_ROUTE_COUNT,
    ClosedLoopConfig,
    RouteInfo,
    comfortness,
    driving_score,
    efficiency,
    efficiency_skipped,
    evaluate_closed_loop,
    infraction_counts,
    load_records,
    load_routes,
    multi_ability,
    route_rows,
    score_closed_loop,
    success_rate,
)
from hipad_data.metrics.closed_loop.records import INFRACTION_KEYS


def _record(n: int, scenario: str, status: str, scores: tuple[float, float, float], **inf: list[str]) -> dict[str, Any]:
    infractions: dict[str, list[str]] = {k: [] for k in INFRACTION_KEYS}
    infractions.update(inf)
    return {"route_id": f"RouteScenario_{n}_rep0", "scenario_name": scenario, "status": status,
            "infractions": infractions, "save_name": f"run{n}",
            "scores": dict(zip(("score_route", "score_penalty", "score_composed"), scores, strict=True))}


def _records(**second: list[str]) -> list[dict[str, Any]]:
    """Three routes: (1) ParkingCutIn (Emergency_Brake), completed, one min-speed message at 80 %; (2)
    SignalizedJunctionLeftTurn (Merging and Traffic_Signs), failed at 50 % completion with a vehicle collision
    (x 0.6) and 10 % outside its lanes (x 0.9): penalty 0.54, composed 27; (3) YieldToEmergencyVehicle
    (Give_Way), perfect, min speed at 120 % and 1500 % (dropped: over 1000 %)."""
    return [
        _record(1, "ParkingCutIn_1", "Completed", (100.0, 1.0, 100.0),
                min_speed_infractions=["Average speed is 80.0% of the surrounding traffic's one"]),
        _record(2, "SignalizedJunctionLeftTurn_3", "Failed - Agent got blocked", (50.0, 0.54, 27.0),
                collisions_vehicle=["Agent collided against object with type=vehicle"],
                outside_route_lanes=["Agent went outside its route lanes for about 3 meters (10.0% of the completed "
                                     "route)"], **second),
        _record(3, "YieldToEmergencyVehicle_1", "Perfect", (100.0, 1.0, 100.0),
                min_speed_infractions=["Average speed is 120.0% of it", "Average speed is 1500.0% of it"]),
    ]


def test_route_rows_hand_worked() -> None:
    rows = route_rows(_records(), None)
    assert [x.route for x in rows] == ["1", "2", "3"]
    assert [x.scenario_type for x in rows] == ["ParkingCutIn", "SignalizedJunctionLeftTurn",
                                               "YieldToEmergencyVehicle"]
    assert [x.success for x in rows] == [True, False, True]
    assert [x.efficiency for x in rows] == [80.0, None, 120.0]
    assert rows[1].recomputed_penalty == pytest.approx(0.6 * 0.9, abs=1e-15) and rows[1].penalty_consistent
    assert [x.n_infractions for x in rows] == [1, 2, 2] and rows[1].infractions["collisions_vehicle"] == 1
    assert rows[0].to_table_row() == {
        "route_id": "RouteScenario_1_rep0", "route": "1", "scenario_type": "ParkingCutIn", "status": "Completed",
        "success": True, "score_route": 100.0, "score_penalty": 1.0, "score_composed": 100.0,
        "recomputed_penalty": 1.0, "penalty_consistent": True, "efficiency": 80.0, "comfort": None,
        "n_infractions": 1}


def test_aggregations_hand_worked() -> None:
    """Denominator 4 (one route missing): DS = (100 + 27 + 100) / 4 = 56.75, SR = 100 * 2 / 4 = 50, efficiency =
    (80 + 120) / 2 = 100 (route 2 has none). Abilities (success over the scored routes of each): Merging 0 / 1,
    Overtaking no route (NaN, so the mean is NaN), Emergency_Brake 1 / 1, Give_Way 1 / 1, Traffic_Signs 0 / 1."""
    rows = route_rows(_records(), None)
    assert driving_score(rows, 4) == 56.75 and success_rate(rows, 4) == 50.0 and efficiency(rows) == 100.0
    assert efficiency_skipped(rows) == []
    ab = multi_ability(rows, None)
    assert [ab[k] for k in ("Merging", "Emergency_Brake", "Give_Way", "Traffic_Signs")] == [0.0, 100.0, 100.0, 0.0]
    assert math.isnan(ab["Overtaking"]) and math.isnan(ab["mean"])
    counts = infraction_counts(rows)
    assert list(counts) == list(INFRACTION_KEYS)
    assert (counts["min_speed_infractions"], counts["collisions_vehicle"], counts["outside_route_lanes"]) == (3, 1, 1)
    assert sum(counts.values()) == 5
    assert comfortness(rows) is None
    halves = [dataclasses.replace(x, comfort=c) for x, c in zip(rows, (0.5, 1.0, 0.75), strict=True)]
    assert comfortness(halves) == 75.0  # 100 * (0.5 + 1 + 0.75) / 3
    assert driving_score([], OFFICIAL_ROUTE_COUNT) == 0.0 and efficiency([]) is None


@pytest.mark.parametrize(("second", "credit"), [({}, 100.0), ({"red_light": ["Agent ran a red light"]}, 0.0)],
                         ids=["credited", "red light: no credit"])
def test_traffic_signs_junction_credit(second: dict[str, list[str]], credit: float) -> None:
    """With junction waypoints in the routes file, failed route 2 (50 % completion) still counts for
    Traffic_Signs: 50 > 100 * (30 + 8) / 100 = 38, unless it ran a red light."""
    routes = {"1": RouteInfo("1", "Town12", "ParkingCutIn", 80, None),
              "2": RouteInfo("2", "Town12", "SignalizedJunctionLeftTurn", 100, 30),
              "3": RouteInfo("3", "Town12", "YieldToEmergencyVehicle", 60, None)}
    records = _records(**second)
    if second:  # the red light is in the scores too, so that the record stays consistent
        records[1]["scores"] = {"score_route": 50.0, "score_penalty": 0.378, "score_composed": 18.9}
    rows = route_rows(records, routes)
    assert multi_ability(rows, routes)["Traffic_Signs"] == credit
    assert multi_ability(rows, routes)["Merging"] == 0.0  # the credit is only for Traffic_Signs
    result = evaluate_closed_loop(records, routes, ClosedLoopConfig())
    assert result.n_expected == 3 and result.traffic_signs == "with junction credit from the routes file"


def test_result_is_the_wrapper_report() -> None:
    records = _records()
    result = evaluate_closed_loop(records, None, ClosedLoopConfig(denominator=4))
    report, per_route = score_closed_loop(records, None, ClosedLoopConfig(denominator=4))
    assert json.dumps(result.to_report()) == json.dumps(report) and result.per_route() == per_route  # NaN abilities
    assert (result.driving_score, result.success_rate, result.efficiency) == (56.75, 50.0, 100.0)
    assert list(report["closed_loop"]) == ["driving_score", "success_rate", "efficiency", "comfortness",
                                           "abilities", "n_routes", "n_expected", "infractions", "comfort_mode",
                                           "traffic_signs", "notes"]
    assert result.notes[0] == "driving score and success rate divided by 4 (--denominator)"


@pytest.mark.parametrize(("change", "field"), [
    ({"score_route": 120.0}, "score_route"), ({"score_penalty": -0.1}, "score_penalty"),
    ({"efficiency": math.nan}, "efficiency"), ({"comfort": 1.5}, "comfort"), ({"status": "Crashed"}, "status"),
    ({"success": 1}, "success"), ({"n_infractions": 5}, "n_infractions"), ({"infractions": {"red_light": -1}},
                                                                          "infractions"),
    ({"route_id": ""}, "route_id"), ({"info": "1711"}, "info"),
], ids=["completion over 100", "negative penalty", "NaN efficiency", "comfort over 1", "status", "int success",
        "count mismatch", "negative count", "empty route id", "info not a RouteInfo"])
def test_route_row_validates(change: dict[str, Any], field: str) -> None:
    row = route_rows(_records(), None)[1]
    with pytest.raises(HipadInputError) as err:
        dataclasses.replace(row, **change)
    assert err.value.field == f"RouteRow.{field}" and (err.value.record == row.route_id or field == "route_id")


def test_route_rows_checks_records_given_in_memory() -> None:
    bad = _records()
    bad[2]["scores"]["score_composed"] = 150.0
    with pytest.raises(HipadInputError, match="outside") as err:
        route_rows(bad, None)
    assert err.value.record == "RouteScenario_3_rep0" and err.value.field == "scores.score_composed"
    with pytest.raises(HipadInputError, match="route not in the routes file"):
        route_rows(_records(), {"1": RouteInfo("1", "Town12", "ParkingCutIn", 80, None)})


FIXTURES = Path(os.environ["HIPAD_REFERENCE_DIR"]) / "bench2drive" if os.environ.get("HIPAD_REFERENCE_DIR") else None


@pytest.mark.skipif(FIXTURES is None, reason="set HIPAD_REFERENCE_DIR to the folder holding bench2drive/")
@pytest.mark.parametrize(("name", "ds", "sr", "eff"), [("UniAD-Base", 45.81, 16.36, 129.21),
                                                       ("UniAD-Tiny", 40.73, 13.18, 123.92)])
def test_published_numbers_through_the_named_aggregations(name: str, ds: float, sr: float, eff: float) -> None:
    """reference/bench2drive.md's published DS, SR and efficiency from route_rows and the aggregations alone."""
    assert FIXTURES is not None
    routes = load_routes(FIXTURES / "bench2drive220.xml")
    rows = route_rows(load_records(FIXTURES / f"{name}.json")[0], routes)
    assert round(driving_score(rows, len(routes)), 2) == ds and round(success_rate(rows, len(routes)), 2) == sr
    assert abs(efficiency(rows) - eff) <= 0.005  # type: ignore[operator]
