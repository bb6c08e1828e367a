"""Acceptance cases 8-17 of reference/simulation.md section 4 (controller, vehicle, records), the expert /
constant-velocity routes scored by the existing closed-loop scorer, fit-vehicle and bad input."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hipad_data.errors import HipadInputError
from hipad_data.metrics.closed_loop import ClosedLoopConfig, evaluate_closed_loop, load_records
from hipad_data.sim.criteria import Blocked, route_deviated
from hipad_data.sim.fit_vehicle import fit_vehicle
from hipad_data.sim.log_replay import SimConfig, run_route
from hipad_data.sim.pid_controller import PIDController
from hipad_data.sim.planners import ConstantVelocity, Expert, Observation, PlannerOutput
from hipad_data.sim.records import RouteOutcome, make_record, score_penalty
from hipad_data.sim.route import Route, RouteCompletion
from hipad_data.sim.run import write_results
from hipad_data.sim.vehicle_model import (
    BRAKE_COEFFS,
    CARLA_MKZ_FIT,
    THROTTLE_COEFFS,
    VehicleState,
    slip_angle,
    step,
    turn_radius_m,
)
from hipad_data.testing.sim_clips import make_sim_clip


def _drive(v_plan: float, ticks: int) -> list[tuple[float, float, float, float, float]]:
    """(throttle, brake, steer, speed, y) per tick under the constant plan of cases 8-9."""
    c = PIDController()
    s = VehicleState(0.0, 0.0, 0.0, 0.0)
    k = np.arange(1, 7)
    speed_pts = np.stack([np.zeros(6), 0.2 * v_plan * k], -1)
    spatial = np.stack([np.zeros(6), 2.0 * k], -1)
    out = []
    for _ in range(ticks):
        ctl = c.control(speed_pts, spatial, s.speed)
        s = step(s, ctl.steer, ctl.throttle, ctl.brake)
        out.append((ctl.throttle, ctl.brake, ctl.steer, s.speed, s.y))
    return out


def test_case8_five_mps_plan_from_rest() -> None:
    r = _drive(5.0, 80)
    assert all(x[0] == 0.75 for x in r[:28]) and r[28][0] < 0.75
    assert r[0][3] == pytest.approx(0.194, abs=5e-4)
    assert r[26][3] >= 4.75  # t = 1.35 s
    assert all(x[3] == pytest.approx(4.965, abs=5e-4) for x in r[27:])  # from 1.40 s on
    assert all(x[0] < 0.3 for x in r[28:])
    assert all(x[1] == 0 and x[2] == 0 and x[4] == 0 for x in r)


def test_case9_ten_mps_plan_from_rest() -> None:
    r = _drive(10.0, 100)
    assert r[60][3] >= 9.75  # t = 3.05 s
    assert all(x[3] == pytest.approx(10.005, abs=5e-4) for x in r[63:])  # from 3.20 s on


@pytest.mark.parametrize(("steer", "radius"), [(1.0, 3.718), (0.5, 7.261), (0.1, 36.03)], ids=["1", "0.5", "0.1"])
def test_case10_turn_radius_and_sign(steer: float, radius: float) -> None:
    assert turn_radius_m(steer) == pytest.approx(radius, abs=1e-3 if steer > 0.1 else 5e-3)
    s = VehicleState(0.0, 0.0, 0.0, 5.0)
    s2 = step(s, steer, 0.0, 0.0)  # throttle 0 holds the speed
    assert (s2.yaw - s.yaw) / 0.05 == pytest.approx(-5.0 / radius, rel=2e-3)


def test_case11_full_brake_from_ten() -> None:
    s = VehicleState(0.0, 0.0, 0.0, 10.0)
    speeds = []
    for _ in range(17):
        s = step(s, 0.0, 0.0, 1.0)
        speeds.append(s.speed)
    assert speeds[0] == pytest.approx(9.633, abs=5e-4)
    assert round(speeds[15], 3) == 0.005 and round(speeds[16], 3) == 0.0  # the reference rounds to mm/s
    assert s.x == pytest.approx(4.45, abs=5e-3)


def _outcome(completion: float, inf: dict[str, list[str]], pct: float = 0.0,
             failure: str | None = None) -> RouteOutcome:
    return RouteOutcome(completion, inf, pct, failure, 100.0, 60.0, 1.0)


def _score(tmp_path: Path, records: list[dict]) -> object:
    write_results(tmp_path / "res", records, [{} for _ in records])
    recs, _ = load_records(tmp_path / "res" / "results.json")
    return evaluate_closed_loop(recs, None, ClosedLoopConfig(denominator=len(recs)))


def test_case12_one_vehicle_collision(tmp_path: Path) -> None:
    rec = make_record(_outcome(100.0, {"collisions_vehicle": ["Agent collided against object with type=vehicle.car "
                                                               "and id=1 at (x=0, y=0, z=0)"]}),
                      "RouteScenario_1_rep0", "Straight_1", "Town05", "1", 0)
    assert rec["scores"]["score_penalty"] == 0.6 and rec["scores"]["score_composed"] == 60.0
    assert rec["status"] == "Completed"
    res = _score(tmp_path, [rec])
    assert res.driving_score == pytest.approx(60.0) and res.success_rate == 0.0  # type: ignore[attr-defined]


def test_case13_three_collisions_and_outside_lanes(tmp_path: Path) -> None:
    inf = {"collisions_vehicle": ["c"] * 3, "outside_route_lanes": [
        "Agent went outside its route lanes for about 30.1 meters (5.42% of the completed route)"]}
    assert score_penalty(inf, 5.42) == pytest.approx(0.204293, abs=1e-6)
    rec = make_record(_outcome(77.57, inf, 5.42), "RouteScenario_2_rep0", "Straight_1", "Town05", "1", 0)
    assert rec["scores"]["score_composed"] == pytest.approx(15.847, abs=1e-3)
    res = _score(tmp_path, [rec])
    assert not res.notes or "disagree" not in " ".join(res.notes)  # type: ignore[attr-defined]


def test_case14_blocked_at_half_route() -> None:
    route = Route(np.stack([np.arange(101.0), np.zeros(101)], -1))
    rc = RouteCompletion(route)
    b = Blocked()
    ego = np.array([50.4, 0.0])
    t, done = 0.0, False
    for _ in range(2000):
        t += 0.05
        rc.update(ego)
        if b.update(t, 0.0, ego):
            done = True
            break
    assert done and t == pytest.approx(60.05, abs=0.051)
    assert rc.completion == 50.0
    rec = make_record(_outcome(rc.completion, {"vehicle_blocked": [str(b.message)]}, failure="Agent got blocked"),
                      "RouteScenario_3_rep0", "Straight_1", "Town05", "1", 0)
    assert rec["status"] == "Failed - Agent got blocked" and rec["scores"]["score_penalty"] == 1.0
    assert rec["scores"]["score_route"] == 50.0 and len(rec["infractions"]["vehicle_blocked"]) == 1


def test_case15_red_light_stop_and_pedestrian(tmp_path: Path) -> None:
    inf = {"red_light": ["r"], "stop_infraction": ["s"], "collisions_pedestrian": ["p"]}
    rec = make_record(_outcome(100.0, inf), "RouteScenario_4_rep0", "Straight_1", "Town05", "1", 0)
    assert rec["scores"]["score_penalty"] == pytest.approx(0.28)
    assert rec["scores"]["score_composed"] == pytest.approx(28.0)


def test_case16_route_deviation() -> None:
    route = Route(np.stack([np.arange(101.0), np.zeros(101)], -1))
    assert route_deviated(route, 10, np.array([12.0, 30.0]))
    assert not route_deviated(route, 10, np.array([12.0, 29.0]))
    rec = make_record(_outcome(10.0, {"route_dev": ["Agent deviated from the route at (x=12, y=-30, z=0)"]},
                               failure="Agent deviated from the route"), "RouteScenario_5_rep0", "S_1", "T", "1", 0)
    assert rec["status"] == "Failed - Agent deviated from the route"


class _Stand:
    def reset(self) -> None:
        pass

    def plan(self, obs: Observation) -> PlannerOutput:
        k = np.arange(1, 7.0)
        return PlannerOutput(np.stack([0.4 * k, np.zeros(6)], -1), np.stack([2 * k, np.zeros(6)], -1))


def test_case17_tick_runtime() -> None:
    clip = make_sim_clip("straight", duration_s=300.0)
    r = run_route(clip, _Stand(), SimConfig())
    assert r.outcome.failure == "TickRuntime"
    assert r.outcome.duration_game_s == pytest.approx(200.0, abs=0.06)


def test_expert_perfect_and_constant_velocity_lower_through_the_scorer(tmp_path: Path) -> None:
    clips = [make_sim_clip(k, index=i) for i, k in enumerate(("straight", "curve", "stop_and_go"))]
    recs, infos = {}, {}
    for name, planner in (("expert", Expert()), ("cv", ConstantVelocity())):
        recs[name] = []
        infos[name] = []
        for i, c in enumerate(clips):
            r = run_route(c, planner)
            scen = f"{c.provenance.attributes['scenario']}_1"
            recs[name].append(make_record(r.outcome, f"RouteScenario_{900 + i}_rep0", scen, "Town05", "1", i))
            infos[name].append(r.metric_info)
        write_results(tmp_path / name, recs[name], infos[name])
    for rec in recs["expert"]:
        assert rec["scores"]["score_route"] == 100.0 and rec["scores"]["score_composed"] == 100.0
        assert all(not v for k, v in rec["infractions"].items() if k != "min_speed_infractions")
    assert recs["cv"][1]["scores"]["score_composed"] < 100.0  # the curve
    scored = {}
    for name in ("expert", "cv"):
        rr, _ = load_records(tmp_path / name / "results.json")
        scored[name] = evaluate_closed_loop(rr, None, ClosedLoopConfig(denominator=3,
                                                                       metric_dir=str(tmp_path / name / "metric")))
    assert scored["expert"].driving_score == pytest.approx(100.0) and scored["expert"].success_rate == 100.0
    assert scored["cv"].driving_score < scored["expert"].driving_score
    assert scored["expert"].comfortness is not None


class _Bad:
    def __init__(self, kind: str) -> None:
        self.kind = kind

    def reset(self) -> None:
        pass

    def plan(self, obs: Observation) -> PlannerOutput:
        if self.kind == "raise":
            raise RuntimeError("boom")
        if self.kind == "nan":
            return PlannerOutput(np.full((6, 2), np.nan), np.zeros((6, 2)))
        return PlannerOutput(np.zeros((6, 3)), np.zeros((6, 2)))


@pytest.mark.parametrize("kind", ["raise", "nan", "shape"])
def test_bad_planner_names_clip_and_tick(kind: str) -> None:
    clip = make_sim_clip("straight", duration_s=2.0)
    with pytest.raises(HipadInputError) as e:
        run_route(clip, _Bad(kind))
    assert clip.clip_id in str(e.value) and "tick 0" in str(e.value) and "\n" not in str(e.value)


def test_fit_vehicle_recovers_known_parameters() -> None:
    rng = np.random.default_rng(0)
    true = replace(CARLA_MKZ_FIT, steer_gain_rad=0.33, throttle_coeffs=tuple(np.array(THROTTLE_COEFFS) * 1.01),
                   brake_coeffs=tuple(np.array(BRAKE_COEFFS) * 0.99))
    n = 1500
    v, thr, br = np.zeros(n), np.zeros(n), np.zeros(n)
    st, yr = rng.uniform(-0.5, 0.5, n), np.zeros(n)
    braking = False
    for i in range(n - 1):
        braking = (braking or v[i] > 25) and v[i] >= 1
        if braking:
            br[i] = 1.0
        else:
            thr[i] = rng.uniform(0.3, 0.9)
        yr[i] = -v[i] / true.rear_wb_m * np.sin(slip_angle(st[i], true))
        s = VehicleState(0.0, 0.0, 0.0, v[i])
        for _ in range(2):  # a 10 Hz log: each control held for two 20 Hz ticks
            s = step(s, st[i], thr[i], br[i], true)
        v[i + 1] = s.speed
    yr[-1] = np.nan
    r = fit_vehicle(v, thr, st, br, yr, steps_per_sample=2)
    assert r.params.steer_gain_rad == pytest.approx(0.33, rel=0.02)
    np.testing.assert_allclose(r.params.throttle_coeffs, true.throttle_coeffs, rtol=0.02)
    # the brake polynomial: every coefficient but the linear one (degenerate with u^2 above 0.05 m/s) within 2 %
    np.testing.assert_allclose(r.params.brake_coeffs[1:], true.brake_coeffs[1:], rtol=0.02)
    assert r.rms_speed_mps < 0.01


def test_idm_agents_drive_their_logged_path() -> None:
    """Under IDM the lead car of the stop-and-go clip keeps its maximum logged speed (8 m/s) instead of stopping, so
    a constant-velocity ego that hits it in log replay does not hit it with --agents idm; the expert still
    completes."""
    clip = make_sim_clip("stop_and_go")
    log = run_route(clip, ConstantVelocity(), SimConfig(agents="log")).outcome
    idm = run_route(clip, ConstantVelocity(), SimConfig(agents="idm")).outcome
    assert log.infractions["collisions_vehicle"] and not idm.infractions["collisions_vehicle"]
    expert = run_route(clip, Expert(), SimConfig(agents="idm")).outcome
    assert expert.completion == 100.0 and not expert.infractions["collisions_vehicle"]


def test_bench2drive_zoo_controller_cuts_throttle_above_five() -> None:
    from hipad_data.sim.pid_controller import BENCH2DRIVE_ZOO

    c = PIDController(BENCH2DRIVE_ZOO)
    k = np.arange(1, 7)
    speed_pts = np.stack([np.zeros(6), 0.5 * 10.0 * k], -1)  # 2 Hz points of a 10 m/s plan
    ctl = c.control(speed_pts, np.stack([np.zeros(6), 2.0 * k], -1), 6.0)
    assert ctl.throttle == 0.0 and ctl.brake == 0.0
    ctl = PIDController(BENCH2DRIVE_ZOO).control(speed_pts, np.stack([np.zeros(6), 2.0 * k], -1), 4.0)
    assert ctl.throttle > 0.0


class _CameraCV(ConstantVelocity):
    uses_cameras = True


def test_pose_gate_stops_a_camera_planner() -> None:
    """A camera-based planner sees the logged images: on the curve the constant-velocity ego leaves the logged pose,
    and the run stops at the gate (2 m / 15 deg) with the reason in the status."""
    clip = make_sim_clip("curve")
    r = run_route(clip, _CameraCV(), SimConfig())
    assert r.outcome.failure is not None and r.outcome.failure.startswith("Pose gate")
    rec = make_record(r.outcome, "RouteScenario_901_rep0", "Curve_1", "Town05", "1", 0)
    assert rec["status"].startswith("Failed - Pose gate")
    free = run_route(clip, _CameraCV(), SimConfig(pose_gate=None)).outcome
    assert free.failure == "Agent deviated from the route"
    assert run_route(clip, Expert(), SimConfig()).outcome.completion == 100.0  # the gate ignores BEV planners
