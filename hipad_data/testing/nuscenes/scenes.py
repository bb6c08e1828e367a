"""Scene content of the synthetic nuScenes data: timestamps, ego motion and object tracks, with their exact truth.

Objects move linearly in time (p = anchor + v (t - t_ref)), so ``box_velocity``'s finite differences recover v
exactly whatever the timestamp jitter; special tracks exercise the devkit's NaN rules and the bike-rack filter.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hipad_data.testing.nuscenes.constants import CATEGORIES
from hipad_data.testing.nuscenes.motion import SCENE_KINDS, Motion, make_motion

F64 = NDArray[np.float64]
CATEGORY_NAMES = tuple(CATEGORIES)
#: Real-data class frequencies, roughly: cars dominate.
_COMMON = ("vehicle.car",) * 8 + ("human.pedestrian.adult",) * 4 + ("movable_object.barrier",) * 3 + (
    "movable_object.trafficcone",) * 2 + ("vehicle.truck", "vehicle.bus.rigid", "vehicle.bicycle",
                                          "vehicle.motorcycle", "vehicle.trailer", "vehicle.construction")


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
                 scene_index: int) -> list[Track]:
    s_end = float(motion.arc_length(np.array([duration]))[0])
    tracks: list[Track] = []
    for i in range(n_tracks):
        # The first 23 tracks of each scene cover every category; the rest follow real frequencies.
        category = CATEGORY_NAMES[(i + scene_index) % 23] if i < 23 else str(rng.choice(_COMMON))
        w, length, h = CATEGORIES[category][0]
        size = (w * rng.uniform(0.9, 1.1), length * rng.uniform(0.9, 1.1), h * rng.uniform(0.9, 1.1))
        cls = CATEGORIES[category][1]
        s = rng.uniform(-10.0, s_end + 10.0)
        xy, heading = motion.pose_at_s(np.array([s]))
        # Where things are on the synthetic road (see map_writer): vehicles in the left lane (same direction),
        # the opposing lane or parked on the right shoulder; cyclists at the road edges; pedestrians and static
        # objects on the walkways. Nothing is placed in the ego's own lane.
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
        anchor = np.array([*anchor_xy, size[2] / 2]) - np.array([*vel, 0.0]) * (first * 0.5)
        tracks.append(Track(category, list(range(first, last + 1)), anchor, vel, yaw, size))
    tracks += _special_tracks(motion, n_samples, rng)
    for tr in tracks:
        n = len(tr.samples)
        pts = rng.integers(1, 400, n)
        if tr.role != "in_rack":
            pts[rng.random(n) < 0.1] = 0  # boxes with no lidar points (the eval drops them)
        tr.num_lidar_pts = [int(p) for p in pts]
        radar = CATEGORIES[tr.category][1] == "vehicle"
        tr.num_radar_pts = [int(r) for r in (rng.integers(0, 6, n) if radar else np.zeros(n, int))]
        tr.visibility = [str(v) for v in rng.choice(["1", "2", "3", "4"], n)]
        moving = bool(np.linalg.norm(tr.velocity_xy) > 0)
        tr.attribute = [_attribute(tr.category, moving, rng) for _ in range(n)]
    return tracks


def _special_tracks(motion: Motion, n_samples: int, rng: np.random.Generator) -> list[Track]:
    """A bicycle inside a bicycle rack, a single-annotation track, and a track with gaps (velocity NaN rules)."""
    xy, heading = motion.pose_at_s(np.array([12.0]))
    normal = np.array([-np.sin(heading[0]), np.cos(heading[0])])
    rack_xy = xy[0] - 6.0 * normal
    rack = Track("static_object.bicycle_rack", list(range(n_samples)), np.array([*rack_xy, 0.6]), np.zeros(2),
                 float(heading[0]), (2.0, 5.0, 1.2), role="rack")
    bike_xy = rack_xy + 0.8 * np.array([np.cos(heading[0]), np.sin(heading[0])])
    bike = Track("vehicle.bicycle", list(range(n_samples)), np.array([*bike_xy, 0.65]), np.zeros(2),
                 float(heading[0] + np.pi / 2), (0.6, 1.7, 1.3), role="in_rack")
    xy2, h2 = motion.pose_at_s(np.array([20.0]))
    single = Track("vehicle.car", [min(3, n_samples - 1)], np.array([*(xy2[0] + 8.0 * normal), 0.85]),
                   np.zeros(2), float(h2[0]), (1.9, 4.5, 1.7), role="single")
    out = [rack, bike, single]
    if n_samples >= 9:
        # Annotated at samples 0, 4, 7, 8: one-sided gap 2 s > 1.5 s (NaN), centred gap 3.5 s > 3 s (NaN),
        # centred 2 s (valid), one-sided 0.5 s (valid).
        v = np.array([np.cos(h2[0]), np.sin(h2[0])]) * 4.0
        out.append(Track("vehicle.car", [0, 4, 7, 8], np.array([*(xy2[0] - 9.0 * normal), 0.85]), v, float(h2[0]),
                         (1.9, 4.5, 1.7), role="gap"))
    return out
