"""Bench2Drive closed-loop scores: published numbers from the public result files, comfort, robustness."""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from hipad_data.cli.eval_app import app
from hipad_data.metrics.closed_loop import ClosedLoopConfig, load_records, load_routes, score_closed_loop
from hipad_data.metrics.closed_loop.comfort import route_comfort, trace_from_arrays
from hipad_data.metrics.closed_loop.rows import recomputed_penalty

runner = CliRunner()
FIXTURES = Path(os.environ["HIPAD_REFERENCE_DIR"]) / "bench2drive" if os.environ.get("HIPAD_REFERENCE_DIR") else None
needs_fixtures = pytest.mark.skipif(
    FIXTURES is None, reason="set HIPAD_REFERENCE_DIR to the folder holding bench2drive/ (the public Bench2Drive "
                             "results of UniAD-Base, UniAD-Tiny and VAD and bench2drive220.xml; .ci/run points it at "
                             "../shared/fixtures)")
# reference/bench2drive.md, published figures (DS, SR, efficiency, and the abilities where given).
PUBLISHED = {
    "UniAD-Base": (45.81, 16.36, 129.21, {"Merging": 14.10, "Overtaking": 17.78, "Emergency_Brake": 21.67,
                                          "Give_Way": 10.00, "Traffic_Signs": 4.21}),
    "UniAD-Tiny": (40.73, 13.18, 123.92, {"Overtaking": 8.89, "Merging": 9.33}),
    "VAD": (42.35, 15.00, 157.94, {}),
}


@needs_fixtures
@pytest.mark.parametrize("name", list(PUBLISHED))
def test_published_numbers(name: str) -> None:
    assert FIXTURES is not None
    routes = load_routes(FIXTURES / "bench2drive220.xml")
    records, _ = load_records(FIXTURES / f"{name}.json")
    report, rows = score_closed_loop(records, routes, ClosedLoopConfig())
    cl = report["closed_loop"]
    ds, sr, eff, abilities = PUBLISHED[name]
    assert round(cl["driving_score"], 2) == ds and round(cl["success_rate"], 2) == sr
    assert abs(cl["efficiency"] - eff) <= (0.01 if name == "VAD" else 0.005)  # VAD: 157.9496 vs published 157.94
    for k, v in abilities.items():
        assert round(cl["abilities"][k], 2) == v, k
    assert cl["n_expected"] == 220 and cl["traffic_signs"] == "without junction credit (lower bound)"
    assert all(r["penalty_consistent"] for r in rows)
    # Without the routes file the records' scenario names give the same abilities.
    alone, _ = score_closed_loop(records, None, ClosedLoopConfig())
    assert alone["closed_loop"]["abilities"] == cl["abilities"]


@needs_fixtures
def test_directory_of_route_files_merges_like_the_merged_file(tmp_path: Path) -> None:
    assert FIXTURES is not None
    doc = json.loads((FIXTURES / "VAD.json").read_text())
    for i, rec in enumerate(doc["_checkpoint"]["records"]):
        (tmp_path / f"route_{i:03d}.json").write_text(json.dumps({"_checkpoint": {"records": [rec]}}))
    merged, notes = load_records(tmp_path)
    a, _ = score_closed_loop(merged, None, ClosedLoopConfig())
    b, _ = score_closed_loop(load_records(FIXTURES / "VAD.json")[0], None, ClosedLoopConfig())
    assert a["closed_loop"]["driving_score"] == pytest.approx(b["closed_loop"]["driving_score"])
    assert "merged 213 records from 213 files" in notes[0]


def _record(rid: str = "RouteScenario_1711_rep0", **over: object) -> dict[str, object]:
    inf = {k: [] for k in ("collisions_layout", "collisions_pedestrian", "collisions_vehicle", "red_light",
                           "stop_infraction", "outside_route_lanes", "min_speed_infractions",
                           "yield_emergency_vehicle_infractions", "scenario_timeouts", "route_dev", "vehicle_blocked",
                           "route_timeout")}
    r: dict[str, object] = {"route_id": rid, "scenario_name": "ParkingCutIn_1", "status": "Completed",
                            "infractions": inf, "scores": {"score_route": 100.0, "score_penalty": 1.0,
                                                           "score_composed": 100.0}, "save_name": "run0"}
    r.update(over)
    return r


def _write(tmp: Path, records: list[object], name: str = "res.json") -> Path:
    p = tmp / name
    p.write_text(json.dumps({"_checkpoint": {"records": records}}))
    return p


def test_success_rule_and_penalty_recomputation(tmp_path: Path) -> None:
    ok = _record()
    slow = copy.deepcopy(ok)
    slow["infractions"]["min_speed_infractions"] = ["Average speed is 80.0% of the surrounding traffic's one"]
    hit = _record("RouteScenario_2_rep0", status="Completed")
    hit["infractions"]["collisions_vehicle"] = ["Agent collided against object"]
    hit["infractions"]["outside_route_lanes"] = ["Agent went outside its route lanes for about 3 meters (10.0% of "
                                                 "the completed route)"]
    assert recomputed_penalty(hit) == pytest.approx(0.6 * 0.9)
    hit["scores"] = {"score_route": 100.0, "score_penalty": 0.54, "score_composed": 54.0}
    edited = _record("RouteScenario_3_rep0")
    edited["infractions"]["red_light"] = ["Agent ran a red light"]  # but the scores say no penalty
    recs, _ = load_records(_write(tmp_path, [slow, hit, edited]))
    report, rows = score_closed_loop(recs, None, ClosedLoopConfig(denominator=3))
    cl = report["closed_loop"]
    assert [r["success"] for r in rows] == [True, False, False]
    assert cl["success_rate"] == pytest.approx(100 / 3) and cl["efficiency"] == pytest.approx(80.0)
    assert [r["penalty_consistent"] for r in rows] == [True, True, False]
    assert any("RouteScenario_3_rep0" in n for n in cl["notes"])


def test_efficiency_drops_values_over_1000(tmp_path: Path) -> None:
    r = _record()
    r["infractions"]["min_speed_infractions"] = ["Average speed is 1200.0% of it", "Average speed is 50.0% of it"]
    only_big = _record("RouteScenario_9_rep0")
    only_big["infractions"]["min_speed_infractions"] = ["Average speed is 2000.0% of it"]
    report, _ = score_closed_loop(load_records(_write(tmp_path, [r, only_big]))[0], None, ClosedLoopConfig())
    assert report["closed_loop"]["efficiency"] == pytest.approx(50.0)
    assert any("divides by zero" in n for n in report["closed_loop"]["notes"])


def _straight_run(n: int, speed: float = 8.0) -> tuple[np.ndarray, ...]:
    acc = np.zeros((n, 3))
    ang = np.zeros((n, 3))
    fwd = np.tile([1.0, 0.0, 0.0], (n, 1))
    right = np.tile([0.0, 1.0, 0.0], (n, 1))
    return acc, ang, fwd, right


@pytest.mark.parametrize("official", [True, False], ids=["official", "corrected"])
def test_comfort_constant_speed_scores_one(official: bool) -> None:
    assert route_comfort(trace_from_arrays(*_straight_run(200)), official) == 1.0
    assert route_comfort(trace_from_arrays(*_straight_run(15)), official) == 1.0  # short episode scored whole


@pytest.mark.parametrize("official", [True, False], ids=["official", "corrected"])
def test_comfort_braking_spike_fails_its_chunk(official: bool) -> None:
    acc, ang, fwd, right = _straight_run(200)
    acc[110:114, 0] = -6.0  # a 6 m/s^2 braking spike inside the 6th of ten 20-step chunks
    assert route_comfort(trace_from_arrays(acc, ang, fwd, right), official) == pytest.approx(0.9)


def test_comfort_modes_differ_on_yaw_rate_units() -> None:
    # 30 deg/s of yaw rate: the official script reads it as 30 rad/s (out of bounds), corrected as 0.52 rad/s.
    acc, ang, fwd, right = _straight_run(40)
    ang[:, 2] = 30.0
    assert route_comfort(trace_from_arrays(acc, ang, fwd, right), True) == 0.0
    assert route_comfort(trace_from_arrays(acc, ang, fwd, right), False) == 1.0


def test_metric_dir_comfort_in_the_report(tmp_path: Path) -> None:
    (tmp_path / "m" / "run0").mkdir(parents=True)
    acc, ang, fwd, right = _straight_run(60)
    steps = {str(i): {"acceleration": acc[i].tolist(), "angular_velocity": ang[i].tolist(),
                      "forward_vector": fwd[i].tolist(), "right_vector": right[i].tolist(),
                      "location": [0, 0, 0], "rotation": [0, 0, 0]} for i in range(60)}
    (tmp_path / "m" / "run0" / "metric_info.json").write_text(json.dumps(steps))
    out = tmp_path / "r.json"
    r = runner.invoke(app, ["--closed-loop", str(_write(tmp_path, [_record()])), "--metric-dir", str(tmp_path / "m"),
                            "--comfort", "corrected", "--out", str(out)])
    assert r.exit_code == 0, r.output
    cl = json.loads(out.read_text())["closed_loop"]
    assert cl["comfortness"] == 100.0 and cl["comfort_mode"] == "corrected"


@pytest.mark.parametrize("case", ["duplicate", "missing key", "unknown status", "truncated", "not in routes"])
def test_bad_results_one_line_exit_2(tmp_path: Path, case: str) -> None:
    routes = tmp_path / "routes.xml"
    routes.write_text('<routes><route id="1711" town="Town12"><waypoints><position x="0" y="0" z="0"/></waypoints>'
                      '<scenarios><scenario name="ParkingCutIn_1" type="ParkingCutIn"/></scenarios></route></routes>')
    args = ["--routes", str(routes)] if case == "not in routes" else []
    if case == "duplicate":
        path = _write(tmp_path, [_record(), _record()])
    elif case == "missing key":
        bad = _record()
        del bad["scores"]
        path = _write(tmp_path, [bad])
    elif case == "unknown status":
        path = _write(tmp_path, [_record(status="Crashed")])
    elif case == "truncated":
        path = _write(tmp_path, [_record()])
        path.write_text(path.read_text()[:100])
    else:
        path = _write(tmp_path, [_record("RouteScenario_42_rep0")])
    r = runner.invoke(app, ["--closed-loop", str(path), *args])
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and str(path) in lines[0], r.output
    if case == "duplicate":
        r = runner.invoke(app, ["--closed-loop", str(path), "--dedupe", "last"])
        assert r.exit_code == 0 and "kept the last record" in r.output


def _with_scores(**scores: object) -> dict[str, object]:
    return _record(scores={"score_route": 100.0, "score_penalty": 1.0, "score_composed": 100.0, **scores})


# (case, record, field, words): a wrong type or range must be one line, never a traceback or a silent score.
BAD_RECORDS = {
    "scores-not-an-object": (_record(scores=5), "scores", "expected an object"),
    "score-is-a-bool": (_with_scores(score_route=True), "scores.score_route", "not a number"),
    "score-is-nan": (_with_scores(score_composed=float("nan")), "scores.score_composed", "outside [0, 100]"),
    "penalty-over-one": (_with_scores(score_penalty=1.5), "scores.score_penalty", "outside [0, 1]"),
    "negative-score": (_with_scores(score_route=-3), "scores.score_route", "outside [0, 100]"),
    "route-id-not-a-string": (_record(route_id=1711), "route_id", "expected a route name"),
    "scenario-name-not-a-string": (_record(scenario_name=7), "scenario_name", "expected a string"),
    "infraction-not-a-message": (_record(infractions={"red_light": [3]}), "infractions.red_light",
                                 "list of messages"),
}


@pytest.mark.parametrize("case", list(BAD_RECORDS))
def test_bad_record_types_one_line_nothing_written(tmp_path: Path, case: str) -> None:
    from cli_checks import assert_nothing_written, assert_one_error_line, files_under

    record, field, words = BAD_RECORDS[case]
    path = _write(tmp_path, [record])
    out = tmp_path / "report.json"
    before = files_under(tmp_path)
    r = runner.invoke(app, ["--closed-loop", str(path), "--out", str(out), "--csv", str(tmp_path / "tables")])
    rid = record["route_id"]
    assert_one_error_line(r, words, file=path, record=str(rid), field=field)
    assert_nothing_written(before, tmp_path)


def test_denominator_below_the_scored_routes_is_bad_input(tmp_path: Path) -> None:
    # Two successful routes divided by 1 would print DS 200.00 and SR 200.00.
    from cli_checks import assert_nothing_written, assert_one_error_line, files_under

    path = _write(tmp_path, [_record("RouteScenario_1_rep0"), _record("RouteScenario_2_rep0")])
    before = files_under(tmp_path)
    r = runner.invoke(app, ["--closed-loop", str(path), "--denominator", "1", "--out", str(tmp_path / "r.json")])
    assert_one_error_line(r, "2 scored routes but the denominator is 1", file=path, field="--denominator")
    assert_nothing_written(before, tmp_path)
    r = runner.invoke(app, ["--closed-loop", str(path), "--denominator", "2", "--out", str(tmp_path / "r.json")])
    assert r.exit_code == 0, r.output
    cl = json.loads((tmp_path / "r.json").read_text())["closed_loop"]
    assert (cl["driving_score"], cl["success_rate"], cl["n_expected"]) == (100.0, 100.0, 2)


@pytest.mark.parametrize("case", ["out-missing-folder", "csv-is-a-file", "routes-missing", "metric-dir-missing",
                                  "results-missing"])
def test_closed_loop_paths_checked_before_scoring(tmp_path: Path, case: str, monkeypatch: pytest.MonkeyPatch) -> None:
    from cli_checks import assert_nothing_written, assert_one_error_line, files_under

    import hipad_data.metrics.closed_loop as cl_pkg

    def boom(*_: object) -> None:
        raise AssertionError("scored although a path is bad")

    monkeypatch.setattr(cl_pkg, "score_closed_loop", boom)
    path = _write(tmp_path, [_record()])
    bad, option = {
        "out-missing-folder": (tmp_path / "nope" / "r.json", "--out"),
        "csv-is-a-file": (path, "--csv"),
        "routes-missing": (tmp_path / "routes.xml", "--routes"),
        "metric-dir-missing": (tmp_path / "metrics", "--metric-dir"),
        "results-missing": (tmp_path / "none.json", "--closed-loop"),
    }[case]
    argv = [option, str(bad)] + (["--closed-loop", str(path)] if option != "--closed-loop" else [])
    before = files_under(tmp_path)
    r = runner.invoke(app, argv)
    assert_one_error_line(r, file=bad, field=option)
    assert_nothing_written(before, tmp_path)


@pytest.mark.parametrize(("field", "value"), [("denominator", 0), ("denominator", True), ("denominator", 2.0),
                                              ("comfort_mode", "smooth"), ("comfort_dt_s", 0.0),
                                              ("comfort_dt_s", float("inf")), ("comfort_dt_s", "0.05"),
                                              ("metric_dir", 3)])
def test_config_checks_every_field(field: str, value: object) -> None:
    from hipad_data.errors import HipadInputError

    with pytest.raises(HipadInputError, match=f"field ClosedLoopConfig.{field}: expected"):
        ClosedLoopConfig(**{field: value})  # type: ignore[arg-type]


def test_modes_are_enums_and_accept_their_values() -> None:
    from hipad_data.metrics.closed_loop.modes import ComfortMode, Dedupe

    cfg = ClosedLoopConfig(comfort_mode="corrected", metric_dir=Path("m"))  # type: ignore[arg-type]
    assert cfg.comfort_mode is ComfortMode.CORRECTED and cfg.metric_dir == "m"
    assert [m.value for m in ComfortMode] == ["official", "corrected"] and ComfortMode.OFFICIAL == "official"
    assert [d.value for d in Dedupe] == ["error", "last"]


def _lon_ramp(per_step_mps2: float, n: int = 7) -> Any:
    # Longitudinal acceleration rising linearly from 0.5 - 3 * step: its jerk is per_step / dt (a quadratic
    # Savitzky-Golay fit reproduces a line exactly); lateral and yaw are 0, |acc| = lon (all positive).
    lon = np.arange(n) * per_step_mps2 - 3 * per_step_mps2 + 0.5
    acc = np.stack([lon, 0 * lon, 0 * lon], 1)
    return trace_from_arrays(acc, 0 * acc, np.tile([1.0, 0.0, 0.0], (n, 1)), np.tile([0.0, 1.0, 0.0], (n, 1)))


def test_comfort_jerk_is_per_second() -> None:
    # lon_jerk bound 4.13 m/s^3. Official: the script's dt of 0.1 s, so a rise of 0.3 m/s^2 per step is a jerk
    # of 3 (within) and 0.5 per step is 5 (out). Corrected: the logged step, 0.05 s by default: 0.3 per step is 6.
    assert route_comfort(_lon_ramp(0.3), True) == 1.0
    assert route_comfort(_lon_ramp(0.5), True) == 0.0
    assert route_comfort(_lon_ramp(0.3), False) == 0.0
    assert route_comfort(_lon_ramp(0.3), False, dt_s=0.1) == 1.0


@pytest.mark.parametrize(("attrs", "expected"), [
    (["", "", 'in_junction="true"', 'in_junction="true"'], 2),  # the first flagged waypoint
    (['in_junction="false"', 'junction="0"', 'is_junction="yes"', ""], 2),  # false / 0 are not flags; any name
    (['junction="1"', "", "", ""], 0),
    (['in_junction="no"', "", "", ""], None),
    (["", "", "", ""], None),
])
def test_route_xml_junction_flag(tmp_path: Path, attrs: list[str], expected: int | None) -> None:
    positions = "".join(f'<position x="{i}" y="0" z="0" {a}/>' for i, a in enumerate(attrs))
    xml = (f'<routes><route id="7" town="Town01"><waypoints>{positions}</waypoints>'
           '<scenarios><scenario name="StaticCutIn_1" type="StaticCutIn"/></scenarios></route></routes>')
    (tmp_path / "r.xml").write_text(xml)
    info = load_routes(tmp_path / "r.xml")["7"]
    assert (info.junction_waypoint, info.n_waypoints, info.town, info.scenario_type) == (
        expected, 4, "Town01", "StaticCutIn")
