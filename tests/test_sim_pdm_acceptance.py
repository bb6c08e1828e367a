"""Acceptance cases 1-7 of reference/simulation.md section 4 (PDM score), each worked out by hand there."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import box

from hipad_data.sim.bicycle import N_STATE, StateIndex
from hipad_data.sim.pdm_map import PDMMap
from hipad_data.sim.pdm_scene import PDMScene, empty_objects
from hipad_data.sim.pdm_score import pdm_score
from hipad_data.sim.vehicle_params import PACIFICA

LANE_W = 3.5
STEPS = 51


def _state(v: float, y: float = 0.0) -> np.ndarray:
    s = np.zeros(N_STATE)
    s[StateIndex.Y] = y
    s[StateIndex.VX] = v
    return s


def _history(v: float, y: float = 0.0) -> np.ndarray:
    h = np.zeros((15, N_STATE))
    h[:, StateIndex.X] = v * 0.1 * np.arange(-15, 0)
    h[:, StateIndex.Y] = y
    h[:, StateIndex.VX] = v
    return h


def _straight_map(road_half_width: float = LANE_W / 2, opposite_lane: bool = False) -> PDMMap:
    lanes = [box(-100, -LANE_W / 2, 300, LANE_W / 2)]
    on_route = [True]
    if opposite_lane:
        lanes.append(box(-100, LANE_W / 2, 300, 1.5 * LANE_W))
        on_route.append(False)
    return PDMMap(drivable=[box(-100, -road_half_width, 300, road_half_width)], lanes=lanes,
                  lane_on_route=np.array(on_route), intersections=[],
                  centerline=np.array([[-100.0, 0.0], [300.0, 0.0]]))


def _scene(v: float, pdm_map: PDMMap, reference_m: float, obstacle: tuple[float, float, float, bool] | None = None,
           y: float = 0.0) -> PDMScene:
    """obstacle: (rear x of the box, length, width, is_agent), stationary, centred on y = 0."""
    kw = empty_objects(STEPS)
    if obstacle is not None:
        rear_x, length, width, agent = obstacle
        objs = np.zeros((STEPS, 1, 5))
        objs[:, 0] = (rear_x + length / 2, 0.0, 0.0, length, width)
        kw = {"objects": objs, "object_valid": np.ones((STEPS, 1), bool), "object_speed": np.zeros((STEPS, 1)),
              "object_is_agent": np.array([agent]), "object_id": np.array(["obstacle"]),
              "red_light_active": np.zeros((STEPS, 0), bool)}
    return PDMScene(initial_state=_state(v, y), red_lights=[], pdm_map=pdm_map, reference_progress_m=reference_m,
                    history=_history(v, y), **kw)  # type: ignore[arg-type]


def _plan(v: float, drift_y: float = 0.0) -> np.ndarray:
    k = np.arange(1, 9)
    return np.stack([v * 0.5 * k, drift_y * k / 8, np.zeros(8)], axis=-1)[None]


def test_case1_empty_road_tracks_the_plan_exactly_and_scores_one() -> None:
    r = pdm_score([_scene(10.0, _straight_map(), 40.0)], _plan(10.0))
    t = np.arange(41) * 0.1
    np.testing.assert_allclose(r.states[0, :, StateIndex.X], 10.0 * t, atol=1e-6)
    np.testing.assert_allclose(r.states[0, :, StateIndex.Y], 0.0, atol=1e-6)
    for k in ("nc", "dac", "ddc", "tlc", "ep_v1", "ep_v2", "ttc_v1", "ttc_v2", "c", "hc", "lk"):
        assert r.metrics[k][0] == 1.0, k
    assert np.isnan(r.metrics["ec"][0])
    assert r.pdms[0] == pytest.approx(1.0) and r.epdms[0] == pytest.approx(1.0)
    assert r.metrics["progress_m"][0] == pytest.approx(40.0, abs=1e-6)


def test_case2_stationary_car_ahead_is_an_at_fault_collision() -> None:
    rear_x = PACIFICA.front_m + 19.5
    r = pdm_score([_scene(10.0, _straight_map(), 40.0, (rear_x, 4.5, 2.0, True))], _plan(10.0))
    assert r.metrics["nc"][0] == 0.0
    assert r.pdms[0] == 0.0 and r.epdms[0] == 0.0


def test_case2_first_overlap_at_step_20() -> None:
    from hipad_data.sim.box_overlap import boxes_overlap
    from hipad_data.sim.vehicle_params import center_boxes_corners, vehicle_corners

    rear_x = PACIFICA.front_m + 19.5
    r = pdm_score([_scene(10.0, _straight_map(), 40.0, (rear_x, 4.5, 2.0, True))], _plan(10.0))
    ego = vehicle_corners(r.states[0, :, :3], PACIFICA)
    car = center_boxes_corners(np.array([rear_x + 2.25, 0.0, 0.0]), np.array(4.5), np.array(2.0))
    hit = boxes_overlap(ego, car[None])
    assert int(np.argmax(hit)) == 20 and not hit[:20].any()


def test_case3_traffic_cone_scores_half() -> None:
    rear_x = PACIFICA.front_m + 19.5
    r = pdm_score([_scene(10.0, _straight_map(), 20.0, (rear_x, 0.5, 0.5, False))], _plan(10.0))
    assert r.metrics["nc"][0] == 0.5
    assert r.metrics["ttc_v1"][0] == 0.0 and r.metrics["ttc_v2"][0] == 0.0
    assert r.metrics["ep_v1"][0] == 1.0 and r.metrics["ep_v2"][0] == 1.0
    assert r.pdms[0] == pytest.approx(0.291667, abs=1e-6)
    assert r.epdms[0] == pytest.approx(0.321429, abs=1e-6)


def test_case4_drifting_off_the_road_fails_dac() -> None:
    m = _straight_map(road_half_width=3.5)
    r = pdm_score([_scene(10.0, m, 40.0)], _plan(10.0, drift_y=5.0))
    assert r.metrics["dac"][0] == 0.0 and r.pdms[0] == 0.0


def test_case5_half_the_reference_progress() -> None:
    r = pdm_score([_scene(5.0, _straight_map(), 40.0)], _plan(5.0))
    assert r.metrics["ep_v1"][0] == pytest.approx(0.5) and r.metrics["ep_v2"][0] == pytest.approx(0.5)
    assert r.pdms[0] == pytest.approx(0.791667, abs=1e-6)
    assert r.epdms[0] == pytest.approx(0.821429, abs=1e-6)
    with_ec = pdm_score([_scene(5.0, _straight_map(), 40.0)], _plan(5.0), previous_states=r.states)
    assert with_ec.metrics["ec"][0] == 1.0
    assert with_ec.epdms[0] == pytest.approx(0.84375, abs=1e-9)


def test_case6_ttc_v1_sees_the_car_v2_does_not() -> None:
    rear_x = PACIFICA.front_m + 45.5
    r = pdm_score([_scene(10.0, _straight_map(), 40.0, (rear_x, 4.5, 2.0, True))], _plan(10.0))
    assert r.metrics["nc"][0] == 1.0 and r.metrics["ep_v1"][0] == 1.0
    assert r.metrics["ttc_v1"][0] == 0.0 and r.metrics["ttc_v2"][0] == 1.0
    assert r.pdms[0] == pytest.approx(7 / 12, abs=1e-6)
    assert r.epdms[0] == pytest.approx(1.0)


def test_case7_oncoming_lane_ddc_half_and_lane_keeping_fails() -> None:
    m = _straight_map(road_half_width=1.5 * LANE_W, opposite_lane=True)
    # make the roadblock span both lanes: y in [-1.75, 5.25]
    m = PDMMap(drivable=[box(-100, -LANE_W / 2, 300, 1.5 * LANE_W)], lanes=m.lanes, lane_on_route=m.lane_on_route,
               intersections=[], centerline=m.centerline)
    r = pdm_score([_scene(3.0, m, 12.0, y=LANE_W)], _plan(3.0))
    assert r.metrics["dac"][0] == 1.0
    assert r.metrics["ddc"][0] == 0.5
    assert r.metrics["lk"][0] == 0.0


def test_batch_equals_one_by_one() -> None:
    scenes = [_scene(10.0, _straight_map(), 40.0), _scene(5.0, _straight_map(), 40.0),
              _scene(10.0, _straight_map(), 20.0, (PACIFICA.front_m + 19.5, 0.5, 0.5, False))]
    plans = np.concatenate([_plan(10.0), _plan(5.0), _plan(10.0)])
    batch = pdm_score(scenes, plans)
    for i in range(3):
        one = pdm_score([scenes[i]], plans[i:i + 1])
        assert one.pdms[0] == pytest.approx(batch.pdms[i]) and one.epdms[0] == pytest.approx(batch.epdms[i])


def test_red_light_polygon_fails_tlc_only_in_v2() -> None:
    """A red-light connector polygon across the lane 20-25 m ahead, red throughout: TLC = 0, so EPDMS = 0; PDMS (v1
    has no TLC) stays 1."""
    sc = _scene(10.0, _straight_map(), 40.0)
    red = PDMScene(sc.initial_state, sc.objects, sc.object_valid, sc.object_speed, sc.object_is_agent, sc.object_id,
                   [box(20, -1.75, 25, 1.75)], np.ones((STEPS, 1), bool), sc.pdm_map, 40.0, sc.history)
    r = pdm_score([red], _plan(10.0))
    assert r.metrics["tlc"][0] == 0.0 and r.epdms[0] == 0.0 and r.pdms[0] == pytest.approx(1.0)
    off = PDMScene(sc.initial_state, sc.objects, sc.object_valid, sc.object_speed, sc.object_is_agent, sc.object_id,
                   [box(20, -1.75, 25, 1.75)], np.zeros((STEPS, 1), bool), sc.pdm_map, 40.0, sc.history)
    assert pdm_score([off], _plan(10.0)).metrics["tlc"][0] == 1.0


def test_human_filter_lifts_metrics_the_human_also_fails() -> None:
    """v2 filter: a sub-metric on which the logged human scores exactly 0 is set to 1 for the agent (case 4's DAC
    failure, with a human plan that drifts the same way); a human that stays on the road does not lift it."""
    from hipad_data.sim.pdm_score import PDMConfig

    m = _straight_map(road_half_width=3.5)
    cfg = PDMConfig(human_filter=True)
    drift = _plan(10.0, drift_y=5.0)
    lifted = pdm_score([_scene(10.0, m, 40.0)], drift, cfg, human_plans=drift)
    assert lifted.metrics["dac"][0] == 1.0
    kept = pdm_score([_scene(10.0, m, 40.0)], drift, cfg, human_plans=_plan(10.0))
    assert kept.metrics["dac"][0] == 0.0 and kept.pdms[0] == 0.0
