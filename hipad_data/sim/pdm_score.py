"""The PDM score of NAVSIM: PDMS (v1) and EPDMS (v2) with every sub-metric, vectorised over samples
(reference/simulation.md 1.2-1.5).

    result = pdm_score(scenes, plans)          # plans: (N, 8, 3) rear-axle poses at 0.5 ... 4.0 s
    result.pdms, result.epdms, result.table()  # (N,) scores and one dict per sample
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray

from hipad_data.sim.lqr import LQRConfig, track
from hipad_data.sim.pdm_comfort import extended_comfort, is_comfortable
from hipad_data.sim.pdm_map import EgoAreas, PDMMap, ego_areas
from hipad_data.sim.pdm_metrics import (
    BatchObjects,
    drivable_area_compliance,
    driving_direction_compliance,
    lane_keeping,
    no_at_fault_collision,
    time_to_collision,
)
from hipad_data.sim.pdm_scene import PDMScene
from hipad_data.sim.plan_resample import SCORE_DT_S, SCORE_STEPS, resample_plan
from hipad_data.sim.vehicle_params import PACIFICA, VehicleParameters, vehicle_corners

F64 = NDArray[np.float64]
BOOL = NDArray[np.bool_]

#: v2 TTC checks steps 0 .. num_poses - 9 (the last 0.9 s are ignored, a NAVSIM quirk); v1 checks every step.
V2_TTC_LAST_STEP = SCORE_STEPS - 9
PROGRESS_THRESHOLD_M = 5.0
V1_WEIGHTS = {"ep": 5.0, "ttc": 5.0, "c": 2.0}
V2_WEIGHTS = {"ep": 5.0, "ttc": 5.0, "lk": 2.0, "hc": 2.0, "ec": 2.0}
SUB_METRICS = ("nc", "dac", "ddc", "tlc", "ep_v1", "ep_v2", "ttc_v1", "ttc_v2", "c", "lk", "hc", "ec")


@dataclass(frozen=True, slots=True)
class PDMConfig:
    """How the PDM score runs. vehicle: ego footprint (NAVSIM: the Pacifica for every scene). lqr: tracker.
    human_filter: v2 ``human_penalty_filter`` (needs ``human_plans``)."""

    vehicle: VehicleParameters = PACIFICA
    lqr: LQRConfig = field(default_factory=LQRConfig)
    human_filter: bool = False


@dataclass(frozen=True)
class PDMResult:
    """Per-sample scores, each (N,): ``pdms`` (v1), ``epdms`` (v2) and the sub-metrics of :data:`SUB_METRICS`
    (``ec`` NaN where no previous frame exists: EC and its weight are dropped). ``states``: (N, 41, 11)."""

    pdms: F64
    epdms: F64
    metrics: dict[str, F64]
    states: F64
    tlc_known: BOOL

    def table(self) -> list[dict[str, Any]]:
        """One dict per sample: pdms, epdms and every sub-metric (``ec`` None where dropped)."""
        rows = []
        for i in range(len(self.pdms)):
            row: dict[str, Any] = {"pdms": float(self.pdms[i]), "epdms": float(self.epdms[i])}
            for k, v in self.metrics.items():
                row[k] = None if np.isnan(v[i]) else float(v[i])
            row["tlc_known"] = bool(self.tlc_known[i])
            rows.append(row)
        return rows


def plans_to_world(plans: F64, initial: F64) -> F64:
    """Rear-axle-relative poses (N, K, 3) -> scene frame, with ``initial`` (N, 11) states giving the origin."""
    c, s = np.cos(initial[:, None, 2]), np.sin(initial[:, None, 2])
    x = initial[:, None, 0] + c * plans[..., 0] - s * plans[..., 1]
    y = initial[:, None, 1] + s * plans[..., 0] + c * plans[..., 1]
    return np.stack([x, y, plans[..., 2] + initial[:, None, 2]], axis=-1)


def _batch_objects(scenes: Sequence[PDMScene], n_steps: int) -> BatchObjects:
    n = len(scenes)
    m = max([sc.objects.shape[1] for sc in scenes] + [1])
    boxes = np.zeros((n, n_steps, m, 5))
    boxes[..., 3:] = 1.0
    valid = np.zeros((n, n_steps, m), bool)
    speed = np.zeros((n, n_steps, m))
    agent = np.zeros((n, m), bool)
    for i, sc in enumerate(scenes):
        s, k = min(sc.n_steps, n_steps), sc.objects.shape[1]
        boxes[i, :s, :k] = sc.objects[:s]
        valid[i, :s, :k] = sc.object_valid[:s]
        speed[i, :s, :k] = sc.object_speed[:s]
        agent[i, :k] = sc.object_is_agent
    radius = 0.5 * np.hypot(boxes[..., 3], boxes[..., 4])
    # per object, the rectangle around its circles over the valid steps (padding and unknown steps: empty)
    xy, r = boxes[..., :2], radius[..., None]
    lo, hi = xy - r, xy + r
    lo[~valid], hi[~valid] = np.inf, -np.inf
    bounds = np.concatenate([lo.min(axis=1), hi.max(axis=1)], axis=-1)
    return BatchObjects(boxes, valid, speed, agent, radius, bounds)


def _by_map(scenes: Sequence[PDMScene]) -> dict[int, tuple[PDMMap, NDArray[np.int64]]]:
    groups: dict[int, list[int]] = {}
    maps: dict[int, PDMMap] = {}
    for i, sc in enumerate(scenes):
        groups.setdefault(id(sc.pdm_map), []).append(i)
        maps[id(sc.pdm_map)] = sc.pdm_map
    return {k: (maps[k], np.array(v)) for k, v in groups.items()}


@dataclass(frozen=True, slots=True)
class _Geometry:
    corners: F64
    center: F64
    areas: EgoAreas
    progress: F64  # (N,) raw ego progress
    distance: F64  # (N, T) centre to centreline


def _geometry(states: F64, scenes: Sequence[PDMScene], vehicle: VehicleParameters) -> _Geometry:
    n, t = states.shape[:2]
    pose = states[..., :3]
    corners = vehicle_corners(pose, vehicle)
    d = vehicle.center_offset_m
    center = pose[..., :2] + d * np.stack([np.cos(pose[..., 2]), np.sin(pose[..., 2])], -1)
    fields_ = {k: np.zeros((n, t), bool) for k in EgoAreas.__slots__}
    progress = np.zeros(n)
    distance = np.zeros((n, t))
    for pdm_map, idx in _by_map(scenes).values():
        a = ego_areas(corners[idx], center[idx], pose[idx, :, :2], pdm_map)
        for k in fields_:
            fields_[k][idx] = getattr(a, k)
        s, dist = pdm_map.project(center[idx].reshape(-1, 2))
        s = s.reshape(len(idx), t)
        progress[idx] = np.maximum(s[:, -1] - s[:, 0], 0.0)
        distance[idx] = dist.reshape(len(idx), t)
    return _Geometry(corners, center, EgoAreas(**fields_), progress, distance)


def traffic_light_compliance(corners: F64, scenes: Sequence[PDMScene]) -> F64:
    """TLC (N,): 0 if the ego polygon (corners (N, T, 4, 2)) touches an active red-light polygon at any step."""
    n, t = corners.shape[:2]
    out = np.ones(n)
    for i, sc in enumerate(scenes):
        if not len(sc.red_lights):
            continue
        ego = shapely.polygons(corners[i])
        for r, poly in enumerate(sc.red_lights):
            active = sc.red_light_active[:t, r]
            if active.any() and shapely.intersects(poly, ego[: len(active)][active]).any():
                out[i] = 0.0
                break
    return out


def _progress_scores(raw: F64, product: F64, reference: F64) -> tuple[F64, F64]:
    """EP v1 and v2 (N,) from the raw progress, the multiplicative product and the reference's progress."""
    norm = np.maximum(raw * product, reference)
    big = norm > PROGRESS_THRESHOLD_M
    safe = np.where(big, norm, 1.0)
    v2 = np.where(big, np.clip(raw / safe, 0.0, 1.0), 1.0)
    v1 = np.where(big, raw * product / safe, np.where(product == 0, 0.0, 1.0))
    return v1, v2


def _sub_metrics(states: F64, scenes: Sequence[PDMScene], cfg: PDMConfig, previous: F64 | None) -> dict[str, F64]:
    n = states.shape[0]
    g = _geometry(states, scenes, cfg.vehicle)
    objs = _batch_objects(scenes, max(sc.n_steps for sc in scenes))
    (ttc_v1, ttc_v2), pairs = time_to_collision(states, g.corners, objs, g.areas, (SCORE_STEPS, V2_TTC_LAST_STEP))
    nc = no_at_fault_collision(states, g.corners, objs, g.areas, pairs)
    dac = drivable_area_compliance(g.areas)
    ddc = driving_direction_compliance(g.center, g.areas)
    tlc = traffic_light_compliance(g.corners, scenes)
    ref = np.array([sc.reference_progress_m for sc in scenes], float)
    ep_v1, _ = _progress_scores(g.progress, nc * dac * ddc, ref)
    _, ep_v2 = _progress_scores(g.progress, nc * dac * ddc * tlc, ref)
    lk = lane_keeping(g.distance, g.areas.center_in_intersection)
    d = cfg.vehicle.center_offset_m
    c = is_comfortable(states, SCORE_DT_S, d).astype(float)
    hc = np.empty(n)
    for h_len, idx in _group_by_history(scenes).items():
        hist = np.stack([scenes[i].history for i in idx]) if h_len else np.zeros((len(idx), 0, states.shape[2]))
        hc[idx] = is_comfortable(np.concatenate([hist, states[idx]], axis=1), SCORE_DT_S, d)
    ec = np.full(n, np.nan)
    if previous is not None:
        have = ~np.isnan(previous).any(axis=(1, 2))
        if have.any():
            ec[have] = extended_comfort(states[have], previous[have], SCORE_DT_S, d)
    return {"nc": nc, "dac": dac, "ddc": ddc, "tlc": tlc, "ep_v1": ep_v1, "ep_v2": ep_v2, "ttc_v1": ttc_v1,
            "ttc_v2": ttc_v2, "c": c, "lk": lk, "hc": hc, "ec": ec, "progress_m": g.progress}


def _group_by_history(scenes: Sequence[PDMScene]) -> dict[int, NDArray[np.int64]]:
    groups: dict[int, list[int]] = {}
    for i, sc in enumerate(scenes):
        groups.setdefault(sc.history.shape[0], []).append(i)
    return {k: np.array(v) for k, v in groups.items()}


def aggregate(m: dict[str, F64]) -> tuple[F64, F64]:
    """PDMS v1 = NC x DAC x (5 EP + 5 TTC + 2 C) / 12 and EPDMS v2 = NC x DAC x DDC x TLC x (5 EP + 5 TTC + 2 LK
    + 2 HC + 2 EC) / 16 (/ 14 without EC), each (N,)."""
    w1 = V1_WEIGHTS
    pdms = m["nc"] * m["dac"] * (w1["ep"] * m["ep_v1"] + w1["ttc"] * m["ttc_v1"] + w1["c"] * m["c"]) / sum(w1.values())
    w2 = V2_WEIGHTS
    ec = np.nan_to_num(m["ec"], nan=0.0)
    num = w2["ep"] * m["ep_v2"] + w2["ttc"] * m["ttc_v2"] + w2["lk"] * m["lk"] + w2["hc"] * m["hc"] + w2["ec"] * ec
    den = np.where(np.isnan(m["ec"]), sum(w2.values()) - w2["ec"], sum(w2.values()))
    epdms = m["nc"] * m["dac"] * m["ddc"] * m["tlc"] * num / den
    return pdms, epdms


def human_filter(agent: dict[str, F64], human: dict[str, F64]) -> dict[str, F64]:
    """v2 ``human_penalty_filter``: every sub-metric on which the logged human scores exactly 0 is set to 1 for
    the agent (a human 0.5 does not trigger it). EP and EC are not filtered (:func:`pdm_score` recomputes EP's
    product afterwards). Returns a new dict."""
    out = dict(agent)
    for k in ("nc", "dac", "ddc", "tlc", "ttc_v2", "lk", "hc"):
        out[k] = np.where(human[k] == 0.0, 1.0, agent[k])
    return out


def initial_states(scenes: Sequence[PDMScene]) -> F64:
    """(N, 11) initial bicycle states of the scenes."""
    return np.stack([sc.initial_state for sc in scenes])


def simulate(scenes: Sequence[PDMScene], plans: F64, cfg: PDMConfig = PDMConfig()) -> F64:
    """Track rear-axle plans (N, 8, 3) (0.5 s spacing, relative to the rear axle at t = 0) from each scene's
    initial state for 4 s. Returns (N, 41, 11) simulated states in the scene frame."""
    if plans.ndim != 3 or plans.shape[0] != len(scenes) or plans.shape[2] != 3:
        raise ValueError(f"plans must be (N={len(scenes)}, K, 3), got {plans.shape}")
    bad = ~np.isfinite(plans).all(axis=(1, 2))
    if bad.any():
        raise ValueError(f"plan {int(np.argmax(bad))} has non-finite values")
    init = initial_states(scenes)
    ref = plans_to_world(resample_plan(plans), init)
    return track(init, ref, SCORE_DT_S, cfg.lqr)


def pdm_score(scenes: Sequence[PDMScene], plans: F64, cfg: PDMConfig = PDMConfig(),
              previous_states: F64 | None = None, human_plans: F64 | None = None) -> PDMResult:
    """Score plans (N, 8, 3) on ``scenes`` (N). previous_states: (N, 41, 11) states of the same scene 0.5 s
    earlier (NaN rows where none) for EC. human_plans: (N, 8, 3) logged human futures for the v2 filter."""
    states = simulate(scenes, plans, cfg)
    m = _sub_metrics(states, scenes, cfg, previous_states)
    if cfg.human_filter:
        if human_plans is None:
            raise ValueError("human_filter needs human_plans")
        hm = _sub_metrics(simulate(scenes, human_plans, cfg), scenes, cfg, None)
        m = human_filter(m, hm)
        # the products are recomputed after the filter, and with them the progress normalisation
        ref = np.array([sc.reference_progress_m for sc in scenes], float)
        m["ep_v2"] = _progress_scores(m["progress_m"], m["nc"] * m["dac"] * m["ddc"] * m["tlc"], ref)[1]
    pdms, epdms = aggregate(m)
    known = np.array([sc.has_light_states for sc in scenes])
    return PDMResult(pdms, epdms, m, states, known)


__all__ = ["SUB_METRICS", "PDMConfig", "PDMResult", "aggregate", "human_filter", "pdm_score", "plans_to_world",
           "simulate", "traffic_light_compliance"]
