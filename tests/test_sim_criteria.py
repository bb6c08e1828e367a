"""The log-replay infraction criteria against hand-worked cases of scenario_runner's criteria (Bench2Drive v0.0.4
``atomic_criteria.py``, ``timer.py``; reference/simulation.md 2.6-2.7). Each case names the rule it pins."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hipad_data._arrays import strings
from hipad_data.clip import MapElements
from hipad_data.sim.criteria import Blocked, Collisions, TickObjects
from hipad_data.sim.criteria_lanes import InRoute, OutsideRouteLanes
from hipad_data.sim.criteria_route import MinSpeed, RouteTimeout, YieldToEmergencyVehicle
from hipad_data.sim.criteria_signals import RedLights, StopSigns, light_triggers, stop_triggers
from hipad_data.sim.lane_map import LaneMap, lane_map
from hipad_data.sim.route import Route, RouteCompletion

EXTENT_X = 2.45


def _straight_route(length: int = 100) -> Route:
    return Route(np.stack([np.arange(length + 1.0), np.zeros(length + 1)], -1))


def _lane(x0: float, x1: float, y: float = 0.0, n: int = 41) -> np.ndarray:
    x = np.linspace(x0, x1, n)
    return np.stack([x, np.full(n, y)], -1)


def _map(elems: list[tuple[str, str, str, bool, np.ndarray]]) -> MapElements:
    pts = np.concatenate([np.concatenate([e[4], np.zeros((len(e[4]), 1))], 1) for e in elems])
    offs = np.cumsum([0] + [len(e[4]) for e in elems]).astype(np.int64)
    return MapElements(strings([e[0] for e in elems]), strings([e[1] for e in elems]),
                       strings([e[2] for e in elems]), np.array([e[3] for e in elems]), offs, pts)


def _light_polygon(x: float, half: float) -> np.ndarray:
    """A one-lane B2D traffic-light trigger at the junction entry x (lane along +x at y = 0): L, R at x, then
    R', L' 0.5 m before (+-half = 0.4 lane width)."""
    return np.array([[x, half], [x, -half], [x - 0.5, -half], [x - 0.5, half]])


# --- red light -------------------------------------------------------------------------------------------------

def _red_lights(xs: tuple[float, ...] = (0.0,)) -> RedLights:
    m = _map([("road1_lane-1_0", "lane_line", "Center", False, _lane(-50, 80))]
             + [(f"trigger{i}", "traffic_light_trigger", "TrafficLight", True, _light_polygon(x, 1.4))
                for i, x in enumerate(xs)])
    return RedLights(light_triggers(m), lane_map(m))


def _run_light(rl: RedLights, xy: tuple[float, float], yaw: float = 0.0, red: bool = True) -> None:
    n = len(rl.triggers)
    rl.update(np.array(xy), yaw, EXTENT_X, np.full(n, red), [f"40{i}" for i in range(n)],
              np.tile([[10.0, 5.0]], (n, 1)))


def test_red_light_stop_line_spans_0_6_lane_widths() -> None:
    """Lane width 3.5 (trigger points +-1.4 = 0.4 x 3.5): the stop line is x = 0, |y| <= 2.1. The tail segment
    (x - 1.96 .. x - 3.45 behind the centre) of an ego at (2.5, 2.0) crosses it at y = 2.0: an infraction naming
    the light and its location (CARLA frame, y flipped); at y = 2.3 it passes beside the line."""
    rl = _red_lights()
    assert rl.triggers[0].waypoints[0].width_m == pytest.approx(3.5)
    _run_light(rl, (2.5, 2.0))
    assert rl.messages == ["Agent ran a red light 400 at (x=10.0, y=-5.0, z=0.0)"]
    beside = _red_lights()
    _run_light(beside, (2.5, 2.3))
    assert beside.messages == []


def test_red_light_needs_red_lane_direction_and_tail_on_the_line() -> None:
    for kwargs in ({"red": False}, {"yaw": math.pi}):
        rl = _red_lights()
        _run_light(rl, (-0.5 if kwargs.get("yaw") else 2.5, 0.0), **kwargs)  # type: ignore[arg-type]
        assert rl.messages == []
    rl = _red_lights()
    _run_light(rl, (3.5, 0.0))  # the far tail point (x = 0.05) is past the line
    _run_light(rl, (1.9, 0.0))  # the close tail point (x = -0.06) has not reached it
    assert rl.messages == []


def test_red_light_only_the_last_light_is_skipped() -> None:
    """CARLA keeps one ``_last_red_light_id``: light A again after light B counts again."""
    rl = _red_lights((0.0, 20.0))
    for x in (2.5, 2.6, 22.5, 2.5):
        _run_light(rl, (x, 0.0))
    assert [m.split()[5] for m in rl.messages] == ["400", "401", "400"]


# --- stop sign -------------------------------------------------------------------------------------------------

def _stop_signs(centre: tuple[float, float], half: float) -> StopSigns:
    cx, cy = centre
    five = np.array([[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy], [cx + half, cy + half],
                     [cx - half, cy + half]])
    m = _map([("road1_lane-1_0", "lane_line", "Center", False, _lane(-50, 80)),
              ("trigger0", "stop_sign_trigger", "StopSign", True, five)])
    return StopSigns(stop_triggers(m), lane_map(m))


def _drive_stop(ss: StopSigns, speeds: np.ndarray, y: float = 0.0) -> None:
    x = 0.0
    for v in speeds:
        x += v * 0.05
        ss.update(np.array([x, y]), 0.0, np.array([v, 0.0]), float(v))


def test_stop_sign_left_at_0_2_vs_stopped_at_0_05() -> None:
    """Trigger at (10, 0.5), half extent 1.5 -> box x in (8.2, 11.8), |y - 0.5| < 1.8; the ego's lane waypoints
    0..4 m ahead enter it from x = 4.2 (trigger within 4 m of the first waypoint from x = 6)."""
    ss = _stop_signs((10.0, 0.5), 1.5)
    assert ss.signs[0].half_m == 1.5 and ss.signs[0].centre.tolist() == [10.0, 0.5]
    _drive_stop(ss, np.full(2000, 0.2))  # 20 m at 0.2 m/s
    assert ss.messages == ["Agent ran a stop with id=trigger0 at (x=10.0, y=-0.5, z=0.0)"]
    ok = _stop_signs((10.0, 0.5), 1.5)
    _drive_stop(ok, np.concatenate([np.full(700, 0.2), [0.05], np.full(1300, 0.2)]))  # stops once at x = 7
    assert ok.messages == []


def test_stop_sign_uses_the_lane_waypoints_not_the_ego_points() -> None:
    """A box covering the lane centre (|y + 0.3| < 1.0) but not the ego driving 1 m left of it: CARLA projects
    the ego onto its lane, so the sign still applies."""
    ss = _stop_signs((10.0, -0.3), 0.8333333333333334)
    _drive_stop(ss, np.full(400, 1.0), y=1.0)
    assert len(ss.messages) == 1


# --- outside route lanes ---------------------------------------------------------------------------------------

def _lanes_junction_then(direction: int) -> LaneMap:
    """A junction lane along +x on [0, 20] and, after it, a lane along +x (direction 1) or -x (-1) on [20, 60]."""
    after = _lane(20, 60) if direction > 0 else _lane(60, 20)
    return LaneMap([_lane(0, 20), after], ["junction", "after"], [3.5, 3.5],
                   [np.ones(40, bool), np.zeros(40, bool)])


def _drive_outside(lanes: LaneMap, ys: np.ndarray | float = 0.0) -> OutsideRouteLanes:
    route = Route(np.stack([np.arange(61.0), np.zeros(61)], -1))
    o = OutsideRouteLanes(route, lanes, np.array([0.5, 0.0]))
    for k, y in zip(range(50), np.broadcast_to(ys, (50,)), strict=True):
        o.update(np.array([k + 0.5, float(y)]), 0.0)
    return o


def test_wrong_direction_leaving_a_junction() -> None:
    """Ego at x = 0.5, 1.5, .., 49.5 passes route points 1..49 (49 m); it leaves the junction at x = 20.5 into a
    lane whose direction differs by 180 deg > 120 deg, so points 20..49 (30 m) are wrong: 61.22 %."""
    o = _drive_outside(_lanes_junction_then(-1))
    pct, msgs = o.result()
    assert o.total_m == 49.0 and o.wrong_m == 30.0
    assert pct == pytest.approx(100 * 30 / 49)
    assert msgs == ["Agent went outside its route lanes for about 30.0 meters (61.22% of the completed route)"]
    assert _drive_outside(_lanes_junction_then(1)).result() == (0.0, [])


def test_direction_flip_outside_junctions_toggles() -> None:
    """Outside junctions a lane change with a 180 deg jump toggles the flag (on, then off again)."""
    lanes = LaneMap([_lane(0, 20), _lane(40, 20), _lane(40, 60)], ["a", "b", "c"], [3.5] * 3,
                    [np.zeros(40, bool)] * 3)
    o = _drive_outside(lanes)
    assert o.wrong_m == 20.0  # points 20..39 driven in the opposite lane b


def test_outside_uses_the_lane_width_from_its_polygon() -> None:
    """Lane polygon 3.0 m wide: outside beyond 1.5 + 0.5 = 2.0 m; driving at 2.1 m from the centre line is
    outside the whole way (the 3.5-m default would allow 2.25 m)."""
    m = _map([("road1_lane-1_0", "lane_line", "Center", False, _lane(-10, 80)),
              ("lane:road1_lane-1_0", "lane", "", True, np.array([[-10, -1.5], [80, -1.5], [80, 1.5], [-10, 1.5]]))])
    lanes = lane_map(m)
    assert lanes.widths.tolist() == pytest.approx([3.0])
    assert _drive_outside(lanes, 2.1).wrong_m == 49.0
    assert _drive_outside(lanes, 1.9).wrong_m == 0.0


# --- route deviation, completion, timeout ----------------------------------------------------------------------

def test_route_dev_more_than_30_percent_driven_15_m_off() -> None:
    """Parallel to a 100-m route at 20 m (>= 15 m: not safe, < 30 m: not off): each metre advanced counts; the
    run deviates once more than 30 m of it (30 %) was driven so, at x = 31."""
    ir = InRoute(_straight_route())
    for x in range(40):
        if ir.update(np.array([float(x), 20.0])):
            break
    assert x == 31 and ir.message == "Agent deviated from the route at (x=31.0, y=-20.0, z=0.0)"
    near = InRoute(_straight_route())
    assert not any(near.update(np.array([float(x), 14.9])) for x in range(100))


def test_route_completion_compares_the_rounded_percentage() -> None:
    """Passed point at 99.004 % rounds to 99.0, which is not > 99: not complete although 0.996 m from the end."""
    rc = RouteCompletion(Route(np.array([[0.0, 0.0], [99.004, 0.0], [100.0, 0.0]])))
    assert rc.update(np.array([99.1, 0.0])) == 99.0 and not rc.complete


def test_route_timeout_formula() -> None:
    """36 km/h -> 10 % is 1 m/s: every route metre advanced adds 1 s to 300 s. Standing at x = 10.5 the window
    of 3 advances the index 3, 6, 9, 10: timeout 310 s, fired only once the elapsed time exceeds it."""
    rt = RouteTimeout(_straight_route(), speed_limit_kmh=36.0)
    for k in range(4):
        assert not rt.update(np.array([10.5, 0.0]), 0.05 * (k + 1))
    assert rt.index == 10 and rt.timeout_s == pytest.approx(310.0)
    assert not rt.update(np.array([10.5, 0.0]), 310.0)
    assert rt.update(np.array([10.5, 0.0]), 310.05)


# --- minimum speed, emergency vehicle --------------------------------------------------------------------------

def test_min_speed_checkpoints() -> None:
    """100-m route, 20 checkpoints of 5 m: the index (last passed point, window 2) is k at x = k + 0.5; an event
    when it is more than 5 m past the last one (k = 6, 12, .., 96: 16), plus one at the end (99 % > 95 %).
    Ego 5 m/s, background 10 m/s -> 50.0 %; with no background vehicles the value is the integer 100."""
    ms = MinSpeed(_straight_route())
    for k in range(100):
        ms.update(np.array([k + 0.5, 0.0]), 5.0, 10.0)
    ms.terminate()
    assert len(ms.messages) == 17
    assert set(ms.messages) == {"Average speed is 50.0% of the surrounding traffic's one"}
    alone = MinSpeed(_straight_route())
    for k in range(10):
        alone.update(np.array([k + 0.5, 0.0]), 5.0, None)
    assert alone.messages == ["Average speed is 100% of the surrounding traffic's one"]


def test_yield_to_emergency_vehicle_at_the_end() -> None:
    """Fails when, at the EV's last tick, EV forward . (ego - EV) > 0 (the EV still behind the ego)."""
    y = YieldToEmergencyVehicle()
    y.update(np.array([-10.0, 0.0]), np.array([0.0, 0.0]), 0.0)  # EV ahead of the ego
    y.update(np.array([10.0, 0.0]), np.array([0.0, 0.0]), 0.0)  # EV behind the ego
    y.update(np.array([20.0, 0.0]), None, 0.0)  # EV gone: the last status stays
    assert y.messages() == ["Agent failed to yield to an emergency vehicle"]
    ok = YieldToEmergencyVehicle()
    ok.update(np.array([10.0, 0.0]), np.array([0.0, 0.0]), 0.0)
    ok.update(np.array([10.0, 0.0]), np.array([15.0, 0.0]), 0.0)  # it passed
    assert ok.messages() == []


# --- collisions, blocked ---------------------------------------------------------------------------------------

def _box(x: float) -> np.ndarray:
    return np.array([[x + 1, 1.0], [x + 1, -1.0], [x - 1, -1.0], [x - 1, 1.0]])


def test_collision_only_the_last_actor_is_remembered() -> None:
    """Hit A at t = 0, B 10 m further at t = 1, A again at t = 2 (within 5 s of its first hit): CARLA keeps one
    ``_collision_id`` (B by then), so A counts again: 3 collisions."""
    c = Collisions()
    for t, x, aid in ((0.0, 0.0, "A"), (1.0, 10.0, "B"), (2.0, 20.0, "A")):
        objs = TickObjects(_box(x)[None], strings([aid]), strings(["vehicle.car"]), strings(["collisions_vehicle"]))
        c.update(t, _box(x), np.array([x, 0.0]), 5.0, objs)
    assert len(c.messages["collisions_vehicle"]) == 3


def test_blocked_counts_from_the_last_valid_tick() -> None:
    """Ticks of 0.5 s: moving at t = 0.5, stopped from t = 1.0; blocked once t - 0.5 > 60, at t = 61.0."""
    b = Blocked()
    fired = [k * 0.5 for k in range(1, 200) if b.update(k * 0.5, 1.0 if k == 1 else 0.0, np.zeros(2))]
    assert fired[0] == 61.0


# --- wired into run_route --------------------------------------------------------------------------------------

class _Crawl:
    """Plans 2 m/s straight ahead."""

    def reset(self) -> None:
        pass

    def plan(self, obs: object) -> object:
        from hipad_data.sim.planners import PlannerOutput

        k = np.arange(1, 7.0)
        return PlannerOutput(np.stack([0.4 * k, np.zeros(6)], -1), np.stack([2 * k, np.zeros(6)], -1))


def test_route_timeout_fires_with_a_raised_tick_limit() -> None:
    """The 4000-tick limit (200 s) comes first at CARLA's 30 km/h; with 8000 ticks and a 3600 km/h limit
    (timeout speed 100 m/s) the ego at about 2 m/s times out after 300 s + (metres advanced) / 100 m/s."""
    from hipad_data.sim.log_replay import SimConfig, run_route
    from hipad_data.testing.sim_clips import make_sim_clip

    r = run_route(make_sim_clip("straight", duration_s=320.0), _Crawl(), SimConfig(max_ticks=8000,
                                                                                  speed_limit_kmh=3600.0))
    o = r.outcome
    assert o.failure == "Agent timed out" and o.infractions["route_timeout"] == ["Route timeout."]
    advanced_m = o.completion / 100 * o.route_length_m
    assert o.duration_game_s == pytest.approx(300.0 + advanced_m / 100.0, abs=0.1)


def _ev_clip(behind: bool, scenario: str = "YieldToEmergencyVehicle") -> object:
    from dataclasses import replace

    from hipad_data.testing.sim_clips import make_sim_clip

    clip = make_sim_clip("straight", duration_s=8.0)
    ag = clip.agents
    lead = ag.track_id == "lead"
    src = np.where(lead, "vehicle.ford.ambulance", ag.source_category)
    centre = ag.center_m.copy()
    if behind:
        centre[lead, 0] -= 40.0  # 20 m behind the ego instead of 20 m ahead
    prov = replace(clip.provenance, attributes={"scenario": scenario})
    return replace(clip, agents=replace(ag, source_category=strings(src.tolist()), center_m=centre), provenance=prov)


def test_yield_to_emergency_vehicle_in_the_loop() -> None:
    from hipad_data.sim.log_replay import run_route
    from hipad_data.sim.planners import Expert

    def ev_list(clip: object) -> list[str]:
        return run_route(clip, Expert()).outcome.infractions["yield_emergency_vehicle_infractions"]  # type: ignore

    assert ev_list(_ev_clip(behind=True)) == ["Agent failed to yield to an emergency vehicle"]
    assert ev_list(_ev_clip(behind=False)) == []
    assert ev_list(_ev_clip(behind=True, scenario="Straight")) == []  # only in YieldToEmergencyVehicle routes


def test_lane_map_prefilter_finds_the_brute_force_nearest() -> None:
    """A map of more than BRUTE_FORCE_SEGMENTS segments (k-d tree candidates) answers like the full scan."""
    from hipad_data.sim import lane_map as lm

    rng = np.random.default_rng(0)
    lines = [np.cumsum(rng.normal(0, 1.5, (60, 2)), axis=0) + rng.uniform(-80, 80, 2) for _ in range(60)]
    big = LaneMap(lines, [f"l{i}" for i in range(60)], [3.5] * 60, [np.zeros(59, bool)] * 60)
    assert big._tree is not None
    for xy in rng.uniform(-100, 100, (200, 2)):
        got = big.nearest(xy)
        big_tree, big._tree = big._tree, None
        want = big.nearest(xy)
        big._tree = big_tree
        assert got is not None and want is not None
        assert (got.lane, got.s_m, got.dist_m) == pytest.approx((want.lane, want.s_m, want.dist_m))
    assert lm.BRUTE_FORCE_SEGMENTS < 60 * 59


def test_red_light_needs_the_tail_in_the_lights_lane() -> None:
    """A second lane at y = 3.5: the far tail point of an ego at (2.5, 2.0) is nearer that lane (1.5 m vs 2.0 m),
    so crossing the light's stop line there is not running the light (tail_wp lane != the light's lane)."""
    m = _map([("road1_lane-1_0", "lane_line", "Center", False, _lane(-50, 80)),
              ("road1_lane-2_0", "lane_line", "Center", False, _lane(-50, 80, y=3.5)),
              ("trigger0", "traffic_light_trigger", "TrafficLight", True, _light_polygon(0.0, 1.4))])
    rl = RedLights(light_triggers(m), lane_map(m))
    _run_light(rl, (2.5, 2.0))
    assert rl.messages == []


def test_stop_sign_ignored_against_the_lane() -> None:
    """Driving the lane against its direction (forward . lane direction = -1 < -0.17): no stop target."""
    ss = _stop_signs((10.0, 0.5), 1.5)
    x = 20.0
    for _ in range(400):
        x -= 0.05 * 0.2 * 20
        ss.update(np.array([x, 0.0]), math.pi, np.array([-4.0, 0.0]), 4.0)
    assert ss.target is None and ss.messages == []


def test_collision_lists_follow_the_sources_type_id() -> None:
    """Bench2Drive's type_id decides the list as CollisionTest does: 'static.prop.mesh' (a parked car) ->
    collisions_layout, 'vehicle.*' -> collisions_vehicle, 'walker.*' -> collisions_pedestrian; the message names
    the type_id."""
    from dataclasses import replace

    from hipad_data.sim.log_agents import logged_tracks
    from hipad_data.testing.sim_clips import make_sim_clip

    clip = make_sim_clip("straight", duration_s=2.0)
    ag = clip.agents
    names = {"lead": "vehicle.tesla.model3", "parked": "static.prop.mesh", "walker": "walker.pedestrian.0001"}
    src = strings([names[str(t)] for t in ag.track_id])
    tr = logged_tracks(replace(clip, agents=replace(ag, source_category=src)), int(clip.ego.timestamp_ns[0]))
    got = dict(zip(tr.id.tolist(), zip(tr.type_id.tolist(), tr.key.tolist(), strict=True), strict=True))
    assert got == {"lead": ("vehicle.tesla.model3", "collisions_vehicle"),
                   "parked": ("static.prop.mesh", "collisions_layout"),
                   "walker": ("walker.pedestrian.0001", "collisions_pedestrian")}
