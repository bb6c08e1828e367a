"""Scene content of the synthetic nuScenes data: timestamps, ego motion and object tracks, with their exact truth.

Objects move linearly in time (p = anchor + v (t - t_ref)), so ``box_velocity``'s finite differences recover v
exactly whatever the timestamp jitter; special tracks exercise the devkit's NaN rules and the bike-rack filter.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hipad_data.testing.nuscenes.clearance import EGO_FORWARD_M, EGO_LENGTH_M, EGO_WIDTH_M, ego_clear
from hipad_data.testing.nuscenes.constants import CATEGORIES
from hipad_data.testing.nuscenes.motion import SCENE_KINDS, Motion, make_motion

F64 = NDArray[np.float64]
CATEGORY_NAMES = tuple(CATEGORIES)
#: Real-data class frequencies, roughly: cars dominate.
_COMMON = ("vehicle.car",) * 8 + ("human.pedestrian.adult",) * 4 + ("movable_object.barrier",) * 3 + (
    "movable_object.trafficcone",) * 2 + ("vehicle.truck", "vehicle.bus.rigid", "vehicle.bicycle",
                                          "vehicle.motorcycle", "vehicle.trailer", "vehicle.construction")
#: Every track keeps this far from the ego's footprint whenever it is annotated (see clearance.py).
CLEARANCE_M = 0.75
_TRIES = 40
#: The near-miss pedestrian: clear of the footprint by this much when the ego reaches the crossing.
NEAR_MISS_M = 0.3
RUN_MPS = 2.0
#: The graze: how far its box reaches into the ego's footprint at its keyframe.
GRAZE_M = 0.3


@dataclass
class Track:
    """One instance: its category and the samples it is annotated in (indices into the scene's samples)."""

    category: str
    samples: list[int]
    anchor_xyz: F64
    velocity_xy: F64
    yaw_rad: float
    size_wlh: tuple[float, float, float]
    role: str = ""  # "", "rack", "in_rack", "single", "gap"
    num_lidar_pts: list[int] = field(default_factory=list)
    num_radar_pts: list[int] = field(default_factory=list)
    visibility: list[str] = field(default_factory=list)
    attribute: list[str] = field(default_factory=list)

    def position(self, t_s: F64) -> F64:
        """Centre at scene times t_s (seconds from the scene start): linear motion."""
        t = np.asarray(t_s, dtype=np.float64)[..., None]
        p = self.anchor_xyz + np.concatenate([self.velocity_xy, [0.0]]) * t
        return np.asarray(p)


@dataclass
class SceneSpec:
    """The analytic truth of one synthetic nuScenes scene: its ego motion, sample and sweep timestamps (µs), the
    agent tracks and whether it has CAN bus data."""
    index: int
    name: str
    kind: str
    location: str
    motion: Motion
    t0_us: int
    sample_us: NDArray[np.int64]  # (S,) sample (= LIDAR_TOP keyframe) timestamps
    sweep_us: NDArray[np.int64]  # (L,) every LIDAR_TOP timestamp, keyframes included
    tracks: list[Track]
    has_can_bus: bool

    def t_s(self, us: NDArray[np.int64] | int) -> F64:
        """Microsecond timestamps to seconds since the scene start."""
        return np.asarray((np.asarray(us, dtype=np.int64) - self.t0_us) * 1e-6)


def _attribute(category: str, moving: bool, rng: np.random.Generator) -> str:
    cls = CATEGORIES[category][1]
    if category.startswith("vehicle.") and cls == "vehicle":
        return "vehicle.moving" if moving else str(rng.choice(["vehicle.stopped", "vehicle.parked"]))
    if cls == "cycle":
        return "cycle.with_rider" if moving else "cycle.without_rider"
    if category.startswith("human.pedestrian"):
        return "pedestrian.moving" if moving else str(rng.choice(["pedestrian.standing",
                                                                  "pedestrian.sitting_lying_down"]))
    return ""


def make_scene(index: int, name: str, location: str, n_samples: int, n_tracks: int, rng: np.random.Generator,
               origin_xy: tuple[float, float], t0_us: int, has_can_bus: bool) -> SceneSpec:
    """Draw one synthetic scene: an ego motion of the scene's kind (straight, turn, stop, ...) from ``origin_xy``,
    ``n_samples`` 2 Hz samples with 20 Hz sweeps from ``t0_us``, and ``n_tracks`` agent tracks clear of the ego."""
    kind = SCENE_KINDS[index % len(SCENE_KINDS)]
    duration = (n_samples - 1) * 0.5
    motion = make_motion(kind, duration, origin_xy, float(rng.uniform(-np.pi, np.pi)))
    # Keyframes at 2 Hz with a few ms of jitter; LIDAR_TOP sweeps at 20 Hz in between, jittered too.
    nominal = t0_us + np.arange(n_samples, dtype=np.int64) * 500_000
    sample_us = nominal + rng.integers(-4_000, 4_000, n_samples)
    sample_us[0] = t0_us
    sweeps = [sample_us[:1]]
    for k in range(n_samples - 1):
        inner = sample_us[k] + np.arange(1, 10, dtype=np.int64) * 50_000 + rng.integers(-1_500, 1_500, 9)
        inner = inner[(inner > sample_us[k] + 5_000) & (inner < sample_us[k + 1] - 5_000)]
        sweeps += [inner, sample_us[k + 1:k + 2]]
    sweep_us = np.concatenate(sweeps).astype(np.int64)
    tracks = _make_tracks(motion, n_samples, n_tracks, duration, rng, index)
    return SceneSpec(index, name, kind, location, motion, t0_us, sample_us, sweep_us, tracks, has_can_bus)


def _make_tracks(motion: Motion, n_samples: int, n_tracks: int, duration: float, rng: np.random.Generator,
                 scene_index: int, sample_dt_s: float = 0.5) -> list[Track]:
    """The scene's tracks: ``n_tracks`` placed on the synthetic road, the special tracks, one near miss and, in
    one scene of four, one graze.

    Every track keeps clear of the ego (``CLEARANCE_M`` from its footprint at every annotated instant, and the
    instants halfway between); a placement that does not is drawn again, and after ``_TRIES`` draws the object is
    parked far off the road. Samples are ``sample_dt_s`` apart (nominal times: the nuScenes keyframes' few ms of
    jitter are covered by the margin)."""
    s_end = float(motion.arc_length(np.array([duration]))[0])
    tracks: list[Track] = []
    for i in range(n_tracks):
        # The first 23 tracks of each scene cover every category; the rest follow real frequencies.
        category = CATEGORY_NAMES[(i + scene_index) % 23] if i < 23 else str(rng.choice(_COMMON))
        w, length, h = CATEGORIES[category][0]
        size = (w * rng.uniform(0.9, 1.1), length * rng.uniform(0.9, 1.1), h * rng.uniform(0.9, 1.1))
        for _ in range(_TRIES):
            tr = _place(category, size, motion, n_samples, s_end, rng, sample_dt_s)
            if _keeps_clear(tr, motion, sample_dt_s, CLEARANCE_M):
                break
        else:
            tr = _far_off_road(category, size, motion, n_samples, s_end, rng)
        tracks.append(tr)
    tracks += _special_tracks(motion, n_samples, rng, sample_dt_s)
    extra = [_near_miss(motion, n_samples, rng, sample_dt_s)]
    if scene_index % 4 == 2:
        extra.append(_graze(motion, n_samples, rng, sample_dt_s))
    tracks += [t for t in extra if t is not None]
    for tr in tracks:
        n = len(tr.samples)
        pts = rng.integers(1, 400, n)
        if tr.role not in ("in_rack", "near_miss", "graze"):  # those must count for every protocol
            pts[rng.random(n) < 0.1] = 0  # boxes with no lidar points (the eval drops them)
        tr.num_lidar_pts = [int(p) for p in pts]
        radar = CATEGORIES[tr.category][1] == "vehicle"
        tr.num_radar_pts = [int(r) for r in (rng.integers(0, 6, n) if radar else np.zeros(n, int))]
        tr.visibility = [str(v) for v in rng.choice(["1", "2", "3", "4"], n)]
        moving = bool(np.linalg.norm(tr.velocity_xy) > 0)
        tr.attribute = [_attribute(tr.category, moving, rng) for _ in range(n)]
    return tracks


def _place(category: str, size: tuple[float, float, float], motion: Motion, n_samples: int, s_end: float,
           rng: np.random.Generator, dt: float) -> Track:
    """One draw of a track's place and motion on the synthetic road (see map_writer): vehicles in the left lane
    (same direction), the opposing lane or parked on the right shoulder; cyclists at the road edges; pedestrians
    and static objects on the walkways. Nothing starts in the ego's own lane; moving objects go straight
    (linear motion), so in the turns they may cross the ego's path, which ``_keeps_clear`` judges."""
    cls = CATEGORIES[category][1]
    s = rng.uniform(-10.0, s_end + 10.0)
    xy, heading = motion.pose_at_s(np.array([s]))
    moving = cls in ("vehicle", "cycle", "ped") and rng.random() < 0.6
    backwards = False
    if cls == "vehicle":
        lane = int(rng.integers(0, 3)) if moving else 2
        lateral, backwards = [(3.5, False), (7.0, True), (-3.6, False)][lane]
    elif cls == "cycle":
        lateral = float(rng.choice([-2.6, 9.6]))
    elif cls == "ped":
        lateral = float(rng.choice([-3.25, 10.25]) + rng.uniform(-0.8, 0.8))
    else:
        lateral = float(rng.choice([-1.0, 1.0]) * rng.uniform(3.5, 6.0) + (8.75 if rng.random() < 0.5 else 0))
        lateral = lateral if abs(lateral) > 3.0 else -3.5
    normal = np.array([-np.sin(heading[0]), np.cos(heading[0])])
    anchor_xy = xy[0] + lateral * normal
    speed = {"vehicle": rng.uniform(2, 10), "cycle": rng.uniform(2, 5), "ped": rng.uniform(0.5, 1.6)}.get(cls, 0)
    direction = heading[0] + (np.pi if backwards else 0.0)
    if cls == "ped":
        direction += float(rng.choice([0.0, np.pi]))
    vel = np.array([np.cos(direction), np.sin(direction)]) * (speed if moving else 0.0)
    yaw = float(direction if moving else rng.uniform(-np.pi, np.pi))
    first = int(rng.integers(0, max(1, n_samples // 3)))
    last = int(rng.integers(min(n_samples - 1, first + n_samples // 2), n_samples))
    # Centre at the track's start time so that positions near t are exact to the metre.
    anchor = np.array([*anchor_xy, size[2] / 2]) - np.array([*vel, 0.0]) * (first * dt)
    return Track(category, list(range(first, last + 1)), anchor, vel, yaw, size)


def _far_off_road(category: str, size: tuple[float, float, float], motion: Motion, n_samples: int, s_end: float,
                  rng: np.random.Generator) -> Track:
    """The fallback placement: standing still 16 m right of the road."""
    s = rng.uniform(-10.0, s_end + 10.0)
    xy, heading = motion.pose_at_s(np.array([s]))
    normal = np.array([-np.sin(heading[0]), np.cos(heading[0])])
    anchor = np.array([*(xy[0] - 16.0 * normal), size[2] / 2])
    return Track(category, list(range(n_samples)), anchor, np.zeros(2), float(heading[0]), size)


def _keeps_clear(tr: Track, motion: Motion, dt: float, margin_m: float, halfway: bool = True) -> bool:
    """At every annotated sample (and halfway to the next), the box is ``margin_m`` or more from the ego."""
    k = np.asarray(tr.samples, dtype=np.float64)
    t = (np.concatenate([k, k + 0.5]) if halfway else k) * dt
    ego_xy, ego_yaw = motion.pose(t)
    box = tr.position(t)[:, :2]
    _, length, _ = tr.size_wlh
    return bool(ego_clear(ego_xy, ego_yaw, box, np.array(length), np.array(tr.size_wlh[0]), np.array(tr.yaw_rad),
                          margin_m).all())


def _special_tracks(motion: Motion, n_samples: int, rng: np.random.Generator, dt: float) -> list[Track]:
    """A bicycle inside a bicycle rack, a single-annotation track, and a track with gaps (velocity NaN rules),
    each on the first side (distance from the path) that keeps clear of the ego."""
    xy, heading = motion.pose_at_s(np.array([12.0]))
    normal = np.array([-np.sin(heading[0]), np.cos(heading[0])])
    forward = np.array([np.cos(heading[0]), np.sin(heading[0])])

    def rack_pair(lateral: float) -> list[Track]:
        rack_xy = xy[0] + lateral * normal
        rack = Track("static_object.bicycle_rack", list(range(n_samples)), np.array([*rack_xy, 0.6]), np.zeros(2),
                     float(heading[0]), (2.0, 5.0, 1.2), role="rack")
        bike = Track("vehicle.bicycle", list(range(n_samples)), np.array([*(rack_xy + 0.8 * forward), 0.65]),
                     np.zeros(2), float(heading[0] + np.pi / 2), (0.6, 1.7, 1.3), role="in_rack")
        return [rack, bike]

    xy2, h2 = motion.pose_at_s(np.array([20.0]))

    def single(lateral: float) -> list[Track]:
        return [Track("vehicle.car", [min(3, n_samples - 1)], np.array([*(xy2[0] + lateral * normal), 0.85]),
                      np.zeros(2), float(h2[0]), (1.9, 4.5, 1.7), role="single")]

    out = _first_clear(motion, dt, rack_pair, (-6.0, 6.0, -12.0, 12.0, -18.0))
    out += _first_clear(motion, dt, single, (8.0, -8.0, 14.0, -14.0, 20.0))
    if n_samples >= 9:
        # Annotated at samples 0, 4, 7, 8: one-sided gap 2 s > 1.5 s (NaN), centred gap 3.5 s > 3 s (NaN),
        # centred 2 s (valid), one-sided 0.5 s (valid).
        v = np.array([np.cos(h2[0]), np.sin(h2[0])]) * 4.0

        def gap(lateral: float) -> list[Track]:
            return [Track("vehicle.car", [0, 4, 7, 8], np.array([*(xy2[0] + lateral * normal), 0.85]), v,
                          float(h2[0]), (1.9, 4.5, 1.7), role="gap")]

        out += _first_clear(motion, dt, gap, (-9.0, 9.0, -15.0, 15.0, -21.0, 21.0))
    return out


def _first_clear(motion: Motion, dt: float, make: Callable[[float], list[Track]],
                 laterals: tuple[float, ...]) -> list[Track]:
    for lateral in laterals:
        tracks = make(lateral)
        if all(_keeps_clear(t, motion, dt, CLEARANCE_M) for t in tracks):
            return tracks
    return make(laterals[-1])  # far enough on any of the synthetic paths


def _moving_sample(motion: Motion, n_samples: int, rng: np.random.Generator, dt: float,
                   min_speed_mps: float) -> tuple[F64, int, float, F64, float] | None:
    """A sample drawn among those at least 3 s after the start and 2 s before the end where the ego drives faster
    than ``min_speed_mps``: (all sample times, its index, the ego's speed, xy and heading there); None if none."""
    t = np.arange(n_samples, dtype=np.float64) * dt
    speed = motion.speed(t)
    candidates = [k for k in range(round(3.0 / dt), n_samples - round(2.0 / dt)) if speed[k] > min_speed_mps]
    if not candidates:
        return None
    k = int(rng.choice(candidates))
    xy, heading = motion.pose(t[k:k + 1])
    return t, k, float(speed[k]), xy[0], float(heading[0])


def _axes(heading_rad: float) -> tuple[F64, F64]:
    """The unit vectors forward and to the left of a heading."""
    return (np.array([np.cos(heading_rad), np.sin(heading_rad)]),
            np.array([-np.sin(heading_rad), np.cos(heading_rad)]))


def _near_miss(motion: Motion, n_samples: int, rng: np.random.Generator, dt: float) -> Track | None:
    """A deliberate near miss: a pedestrian running across the ego's path just ahead of it, clear of its footprint
    by ``NEAR_MISS_M`` at the closest instant (when the ego's front reaches the crossing). The GT trajectory is
    clear; obstacles taken one keyframe (0.5 s) too early put the pedestrian inside the footprint."""
    pick = _moving_sample(motion, n_samples, rng, dt, 6.5)
    if pick is None:
        return None
    t, k, speed, xy, heading = pick
    fwd, normal = _axes(heading)
    side = float(rng.choice([-1.0, 1.0]))
    width = 0.7
    # The footprint's front reaches the pedestrian's near edge tau before keyframe k; the pedestrian must be past
    # the footprint's side (plus the margin) by then.
    tau = (EGO_LENGTH_M / 2 + width / 2) / speed
    offset = EGO_WIDTH_M / 2 + width / 2 + NEAR_MISS_M + tau * RUN_MPS  # from the path at keyframe k
    vel = side * RUN_MPS * normal
    anchor_xy = xy + EGO_FORWARD_M * fwd + side * offset * normal - vel * t[k]  # position = anchor + vel t
    samples = [j for j in range(n_samples) if -3.0 <= t[j] - t[k] <= 2.0]
    tr = Track("human.pedestrian.adult", samples, np.array([*anchor_xy, 0.875]), vel,
               float(np.arctan2(vel[1], vel[0])), (width, width, 1.75), role="near_miss")
    fine = np.arange(t[samples[0]], t[samples[-1]] + 1e-9, 0.02)
    ego_xy, ego_yaw = motion.pose(fine)
    clear = ego_clear(ego_xy, ego_yaw, tr.position(fine)[:, :2], np.array(width), np.array(width),
                      np.array(tr.yaw_rad), NEAR_MISS_M - 0.05)
    return tr if clear.all() else None


def _graze(motion: Motion, n_samples: int, rng: np.random.Generator, dt: float) -> Track | None:
    """A deliberate GT "collision", as real logs have about 1 % of them (annotation noise, close passes): an
    oncoming motorcycle whose box overlaps the ego's footprint by ``GRAZE_M`` at one keyframe, and keeps clear of
    it at the others. It keeps ``pred & ~gt`` (what the planning protocols report) exercised by the data."""
    pick = _moving_sample(motion, n_samples, rng, dt, 4.0)
    if pick is None:
        return None
    t, k, _, xy, heading = pick
    fwd, normal = _axes(heading)
    width, length = 0.8, 2.1
    lateral = EGO_WIDTH_M / 2 + width / 2 - GRAZE_M
    vel = -5.0 * fwd
    anchor_xy = xy + EGO_FORWARD_M * fwd + lateral * normal - vel * t[k]
    samples = [j for j in range(n_samples) if abs(t[j] - t[k]) <= 1.5]
    tr = Track("vehicle.motorcycle", samples, np.array([*anchor_xy, 0.75]), vel, heading + np.pi,
               (width, length, 1.5), role="graze")
    others = Track(tr.category, [j for j in samples if j != k], tr.anchor_xyz, vel, tr.yaw_rad, tr.size_wlh)
    return tr if others.samples and _keeps_clear(others, motion, dt, CLEARANCE_M, halfway=False) else None
