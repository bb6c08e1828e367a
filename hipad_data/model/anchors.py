"""The model's anchors clustered from a clip cache (``hipad-model anchors``), written as safetensors and copied into
a :class:`~hipad_data.model.hipad.HipAD`.

What the official scripts do (nullmax-vision/HiP-AD ``tools/kmeans/*.py``, read, not copied) and what we do, in the
toolkit's ego frame (x forward, y left, z up; metres):

- ``det`` (num_det, 11): k-means of the GT box centres (x, y, z) within 55 m (``DET_RANGE_M``, the official
  ``DIS_THRESH``) of the ego, then log sizes 1, 1, 1 (the official 2.72 m cube), sin 0, cos 1 (heading forward: the
  official sin 1, cos 0 in the lidar frame x right, y forward), velocity 0.
- ``map`` (num_map, 2 P) flattened (x, y) points. ``MapMode.OFFICIAL`` (default, the official quirk: it is *not* a
  k-means of polylines): k-means of the polyline *centres* (mean of each GT polyline's P points), then one straight
  segment of P points through each centre, of length uniform in [8, 20] m, along x (forward) with probability 0.7
  and along y otherwise (points from +L/2 to -L/2 in y, the official lidar x order). ``MapMode.POLYLINES``: k-means
  of the flattened GT polylines (P x 2). The official script reads every 100th frame; we read every keyframe.
- ``plan`` (num_plan, 2 T) cumulative waypoints in ``cfg.plan_groups`` order: the 5 m set is a k-means of the
  cumulative ``spatial_5m`` GT (fully valid samples only) per command, ``num_plan_modes / num_commands`` clusters
  each, in command order (official: 6 commands x 8 = 48), when that divides; else one k-means of all commands'
  samples into ``num_plan_modes`` (the ``tiny`` config: 4 modes, 6 commands). A command without samples takes the
  clusters of all commands' samples (noted). The official script fits a polynomial to the future path before its
  nearest-distance sampling; we use the GT file's ``spatial_5m`` as gen-gt wrote it. The 2 m set: each 5 m anchor's
  first segment (origin -> first point) resampled into T + 1 equal-arc-length points, the origin dropped
  (``sample_aligned_spatial.py``): straight anchors. Groups ``temp_5hz``, ``spat_2m``, ``speed_5hz`` take the 2 m
  set, the others the 5 m set (hipad-model.md §8.5).
- ``motion`` (C, M, T, 2): per class of ``cfg.det_classes``, k-means of the agent-frame cumulative futures (each GT
  future rotated by -yaw of its box; fully valid over T steps; box within 55 m). A class with fewer than M samples
  takes the clusters of all classes' samples (the official script drops such a class, which breaks the shape).
  Without any sample the motion anchors are zeros (noted).

k-means: :func:`hipad_data.model.kmeans.kmeans` (seeded, deterministic, thread-count independent), one seed stream
per anchor set.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hipad_data._atomic import atomic_write_bytes
from hipad_data._enums import ModeEnum, parse_mode
from hipad_data.cache.store import ClipStore
from hipad_data.errors import HipadInputError
from hipad_data.gt import GTConfig
from hipad_data.loader.config import LoaderConfig
from hipad_data.loader.gt_source import ClipGT, GTFile, compute_clip_gt
from hipad_data.loader.sample import build_sample
from hipad_data.model.config import ModelConfig
from hipad_data.model.inputs import model_loader_config
from hipad_data.model.kmeans import kmeans

if TYPE_CHECKING:
    from hipad_data.model.hipad import HipAD

F64 = NDArray[np.float64]
#: Boxes farther than this from the ego (xy, metres) are not clustered (official ``DIS_THRESH``).
DET_RANGE_M = 55.0
#: Official map segment lengths (metres) and the share of forward (x) segments.
MAP_SEGMENT_LENGTH_M = (8.0, 20.0)
MAP_FORWARD_RATIO = 0.7
#: Plan groups initialised from the 2 m set (the rest take the 5 m set).
TWO_M_GROUPS = frozenset({"temp_5hz", "spat_2m", "speed_5hz"})
#: The GT granularity the plan anchors are clustered from.
PLAN_GRANULARITY = "spatial_5m"
ANCHOR_KEYS = ("det", "map", "plan", "motion")
FORMAT = "hipad-anchors/1"
Progress = Callable[[int], Callable[[], None]]


class MapMode(ModeEnum):
    """How map anchors are made: ``official`` (k-means of polyline centres + straight segments, the released
    script) or ``polylines`` (k-means of the flattened GT polylines)."""

    OFFICIAL = "official"
    POLYLINES = "polylines"


class AnchorSet(dict[str, np.ndarray]):
    """``det``, ``map``, ``plan``, ``motion`` arrays (shapes: :func:`expected_shapes`) plus ``notes`` (warnings
    and fallbacks, one sentence each), ``counts`` (samples clustered per set), ``seed``, ``config`` and ``path``
    (the file it was read from, "" when computed)."""

    def __init__(self, arrays: dict[str, np.ndarray], notes: list[str] | None = None,
                 counts: dict[str, Any] | None = None, seed: int | None = None, config: str = "",
                 path: str = "") -> None:
        super().__init__(arrays)
        self.notes = list(notes or [])
        self.counts = dict(counts or {})
        self.seed = seed
        self.config = config
        self.path = path


def expected_shapes(cfg: ModelConfig) -> dict[str, tuple[int, ...]]:
    """Anchor name -> shape for ``cfg``: det (num_det, 11), map (num_map, 2 P), plan (num_plan, 2 T), motion
    (C, M, T, 2)."""
    return {"det": (cfg.num_det, 11), "map": (cfg.num_map, 2 * cfg.map_points),
            "plan": (cfg.num_plan, 2 * cfg.plan_steps),
            "motion": (len(cfg.det_classes), cfg.motion_modes, cfg.motion_steps, 2)}


def anchor_loader_config(cfg: ModelConfig) -> LoaderConfig:
    """The image-free :class:`LoaderConfig` whose targets match ``cfg`` (its classes, map classes and points,
    commands)."""
    return dataclasses.replace(model_loader_config(cfg), load_images=False, depth_targets=False)


def rotate_to_agent(future: F64, yaw: F64) -> F64:
    """(N, T, 2) cumulative futures (ego frame, relative to each box centre) rotated by ``-yaw`` (N,) radians into
    each box's frame (x along its heading, y to its left)."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    x, y = future[..., 0], future[..., 1]
    return np.stack((c * x + s * y, -s * x + c * y), axis=-1)


def derive_2m(plan_5m: F64) -> F64:
    """(M, T, 2) 2 m anchors of (M, T, 2) cumulative 5 m anchors: the segment origin -> first point resampled into
    T + 1 points of equal arc length, the origin dropped (point i = i / T times the first point)."""
    steps = plan_5m.shape[1]
    t = np.arange(1, steps + 1, dtype=np.float64) / steps
    return t[None, :, None] * np.asarray(plan_5m, np.float64)[:, :1, :]


def plan_anchor(plan_5m: F64, groups: tuple[tuple[str, str], ...]) -> F64:
    """(G M, 2 T) the full plan anchor: per group of ``groups`` (config order) the 2 m or the 5 m set (M, T, 2)."""
    two = derive_2m(plan_5m)
    return np.concatenate([(two if name in TWO_M_GROUPS else plan_5m).reshape(len(plan_5m), -1)
                           for name, _ in groups], axis=0)


class _Samples:
    """What the anchors are clustered from, gathered keyframe by keyframe."""

    def __init__(self, n_classes: int, map_points: int) -> None:
        self.map_width = 2 * map_points
        self.centres: list[F64] = []
        self.polylines: list[F64] = []
        self.plan: list[F64] = []
        self.plan_cmd: list[int] = []
        self.motion: list[list[F64]] = [[] for _ in range(n_classes)]
        self.keyframes = 0

    def add(self, s: dict[str, Any], steps: int, motion_steps: int) -> None:
        boxes = np.asarray(s["gt_boxes"], np.float64)
        near = np.hypot(boxes[:, 0], boxes[:, 1]) < DET_RANGE_M
        self.centres.append(boxes[near, :3])
        self.polylines.append(np.asarray(s["gt_map_points"], np.float64).reshape(-1, self.map_width))
        valid = np.asarray(s[f"plan_{PLAN_GRANULARITY}_valid"])
        if valid.all() and len(valid) == steps:
            self.plan.append(np.asarray(s[f"plan_{PLAN_GRANULARITY}"], np.float64))
            self.plan_cmd.append(int(np.argmax(s["command"])))
        fut_ok = np.asarray(s["gt_agent_future_valid"])[:, :motion_steps].all(axis=1) & near
        fut = rotate_to_agent(np.asarray(s["gt_agent_future"], np.float64)[fut_ok, :motion_steps], boxes[fut_ok, 6])
        labels = np.asarray(s["gt_labels"])[fut_ok]
        for c in np.unique(labels):
            self.motion[int(c)].append(fut[labels == c].reshape(-1, 2 * motion_steps))
        self.keyframes += 1


def _stack(parts: list[F64], width: int) -> F64:
    return np.concatenate(parts, axis=0) if parts else np.zeros((0, width))


def _cluster(x: F64, k: int, seed: tuple[int, ...], what: str, notes: list[str]) -> F64:
    res = kmeans(x, k, seed)
    notes.extend(f"{what}: {w}" for w in res.warnings)
    return res.centers


def _plan_5m(smp: _Samples, cfg: ModelConfig, seed: int, notes: list[str], where: str) -> tuple[F64, dict[str, int]]:
    t, modes, n_cmd = cfg.plan_steps, cfg.num_plan_modes, cfg.num_commands
    x = _stack([p.reshape(1, -1) for p in smp.plan], 2 * t)
    cmd = np.asarray(smp.plan_cmd, np.int64)
    if not len(x):
        raise HipadInputError(f"no keyframe with a fully valid {PLAN_GRANULARITY} GT (the ego moves less than "
                              f"{t * 5} m in the clips' futures)", file=where, field=PLAN_GRANULARITY)
    counts = {f"command_{c}": int((cmd == c).sum()) for c in range(n_cmd)}
    if modes % n_cmd:
        notes.append(f"plan: {modes} modes do not divide into {n_cmd} commands: one k-means over all commands")
        return _cluster(x, modes, (seed, 2, n_cmd), "plan", notes).reshape(modes, t, 2), counts
    per = modes // n_cmd
    pooled: F64 | None = None
    out = []
    for c in range(n_cmd):
        if counts[f"command_{c}"]:
            out.append(_cluster(x[cmd == c], per, (seed, 2, c), f"plan command {c}", notes))
            continue
        if pooled is None:
            pooled = _cluster(x, per, (seed, 2, n_cmd), "plan (all commands)", notes)
        notes.append(f"plan: no sample of command {c}: its {per} anchors are the clusters of all commands")
        out.append(pooled)
    return np.concatenate(out).reshape(modes, t, 2), counts


def _motion(smp: _Samples, cfg: ModelConfig, seed: int, notes: list[str]) -> tuple[F64, dict[str, int]]:
    t, m = cfg.motion_steps, cfg.motion_modes
    per_class = [_stack(p, 2 * t) for p in smp.motion]
    counts = {name: len(x) for name, x in zip(cfg.det_classes, per_class, strict=True)}
    pooled_x = _stack(per_class, 2 * t)
    if not len(pooled_x):
        notes.append(f"motion: no box with a fully valid {t}-step future: the motion anchors are zeros")
        return np.zeros((len(per_class), m, t, 2)), counts
    pooled: F64 | None = None
    out = []
    for c, (name, x) in enumerate(zip(cfg.det_classes, per_class, strict=True)):
        if len(x) >= m:
            out.append(_cluster(x, m, (seed, 3, c), f"motion {name}", notes))
            continue
        if pooled is None:
            pooled = _cluster(pooled_x, m, (seed, 3, len(per_class)), "motion (all classes)", notes)
        notes.append(f"motion: {len(x)} samples of class {name} (< {m} modes): it takes the clusters of all classes")
        out.append(pooled)
    return np.stack(out).reshape(len(per_class), m, t, 2), counts


def _map(smp: _Samples, cfg: ModelConfig, seed: int, mode: MapMode, notes: list[str], where: str) -> F64:
    p = cfg.map_points
    lines = _stack(smp.polylines, 2 * p)
    if not len(lines):
        raise HipadInputError(f"no GT map polyline of the config's map classes ({', '.join(cfg.map_classes)}) in "
                              "the map range", file=where, field="gt_map_points")
    if mode is MapMode.POLYLINES:
        return _cluster(lines, cfg.num_map, (seed, 1), "map", notes)
    centres = _cluster(lines.reshape(len(lines), p, 2).mean(axis=1), cfg.num_map, (seed, 1), "map", notes)
    rng = np.random.default_rng((seed, 1, 1))
    lo, hi = MAP_SEGMENT_LENGTH_M
    out = np.zeros((cfg.num_map, p, 2))
    for k in range(cfg.num_map):
        length = rng.uniform(lo, hi)
        forward = rng.uniform() < MAP_FORWARD_RATIO
        delta = np.linspace(-length / 2, length / 2, p)
        out[k, :, 0 if forward else 1] = delta if forward else -delta
        out[k] += centres[k]
    return out.reshape(cfg.num_map, 2 * p)


def _gt_source(gt: str | Path | None, cfg: ModelConfig) -> tuple[GTFile | None, GTConfig]:
    gtf = GTFile(gt) if gt is not None else None
    gcfg = gtf.cfg if gtf is not None else GTConfig()
    where = str(gt) if gt is not None else "default GTConfig"
    spec = {s.name: s for s in gcfg.spatial}.get(PLAN_GRANULARITY)
    if spec is None:
        have = ", ".join([t.name for t in gcfg.temporal] + [s.name for s in gcfg.spatial])
        raise HipadInputError(f"no GT granularity {PLAN_GRANULARITY} (the file has {have})", file=where,
                              field=PLAN_GRANULARITY)
    if spec.n != cfg.plan_steps:
        raise HipadInputError(f"{PLAN_GRANULARITY} has {spec.n} points, config {cfg.name!r} plans {cfg.plan_steps}",
                              file=where, field=PLAN_GRANULARITY)
    if gcfg.agent_future_steps < cfg.motion_steps:
        raise HipadInputError(f"agent futures have {gcfg.agent_future_steps} steps, config {cfg.name!r} needs "
                              f"{cfg.motion_steps}", file=where, field="agent_future_steps")
    return gtf, gcfg


def compute_anchors(cache: str | Path, gt: str | Path | None, cfg: ModelConfig, seed: int = 0,
                    progress: Progress | None = None, map_mode: MapMode | str = MapMode.OFFICIAL) -> AnchorSet:
    """The anchors of ``cfg`` clustered from every keyframe of the clip cache ``cache`` (read through the loader,
    without images; see the module docstring for each set).

    gt: a ``GT.parquet`` (with its agents file; it must have ``spatial_5m`` with ``cfg.plan_steps`` points) or None
    (computed per clip, default :class:`GTConfig`). seed: int >= 0. progress: called once with the number of
    keyframes, returns a callable invoked after each keyframe. Errors (:class:`HipadInputError`): no clip, no GT
    granularity ``spatial_5m``, no box / polyline / fully valid plan sample to cluster."""
    where = str(cache)
    mode = parse_mode(MapMode, map_mode, "map_mode")
    if seed < 0:
        raise HipadInputError(f"must be >= 0, got {seed}", field="seed")
    store = ClipStore(cache)
    ids = store.clip_ids()
    if not ids:
        raise HipadInputError("no clips in the cache", file=where)
    gtf, gcfg = _gt_source(gt, cfg)
    lcfg = anchor_loader_config(cfg)
    clips = [store.open(c) for c in ids]
    advance = progress(sum(c.n_frames for c in clips)) if progress is not None else None
    smp = _Samples(len(cfg.det_classes), cfg.map_points)
    for clip in clips:
        cgt: ClipGT = gtf.clip_gt(clip) if gtf is not None else compute_clip_gt(clip)
        for k in range(clip.n_frames):
            smp.add(build_sample(clip, k, cgt, lcfg), cfg.plan_steps, cfg.motion_steps)
            if advance is not None:
                advance()
    notes: list[str] = []
    if gcfg.agent_future_hz != 2.0:
        notes.append(f"motion: agent futures at {gcfg.agent_future_hz:g} Hz (the official anchors are 2 Hz)")
    centres = _stack(smp.centres, 3)
    if not len(centres):
        raise HipadInputError(f"no GT box of the config's classes within {DET_RANGE_M:g} m", file=where,
                              field="gt_boxes")
    det = np.zeros((cfg.num_det, 11))
    det[:, :3] = _cluster(centres, cfg.num_det, (seed, 0), "det", notes)
    det[:, 3:6] = 1.0
    det[:, 7] = 1.0
    map_anchor = _map(smp, cfg, seed, mode, notes, where)
    plan_5m, plan_counts = _plan_5m(smp, cfg, seed, notes, where)
    motion, motion_counts = _motion(smp, cfg, seed, notes)
    counts = {"keyframes": smp.keyframes, "clips": len(clips), "det": len(centres),
              "map": int(sum(len(p) for p in smp.polylines)), "plan": len(smp.plan), "plan_per_command": plan_counts,
              "motion_per_class": motion_counts, "map_mode": str(mode)}
    arrays = {"det": det, "map": map_anchor, "plan": plan_anchor(plan_5m, cfg.plan_groups), "motion": motion}
    return AnchorSet({k: v.astype(np.float32) for k, v in arrays.items()}, notes, counts, seed, cfg.name)


def check_anchors(anchors: dict[str, np.ndarray], cfg: ModelConfig, where: str = "anchors") -> None:
    """Each of ``det``, ``map``, ``plan``, ``motion`` present, finite and of :func:`expected_shapes`; no other
    tensor. Else a one-line :class:`HipadInputError` naming ``where`` (the file) and the tensor."""
    shapes = expected_shapes(cfg)
    for name, shape in shapes.items():
        if name not in anchors:
            raise HipadInputError(f"tensor missing (config {cfg.name!r} expects shape {shape})", file=where,
                                  field=name)
        got = tuple(np.shape(anchors[name]))
        if got != shape:
            raise HipadInputError(f"shape {got} != {shape} expected by config {cfg.name!r}", file=where, field=name)
        if not np.isfinite(np.asarray(anchors[name])).all():
            raise HipadInputError("non-finite values", file=where, field=name)
    extra = sorted(set(anchors) - set(shapes))
    if extra:
        raise HipadInputError(f"unexpected tensor (expected {', '.join(ANCHOR_KEYS)})", file=where, field=extra[0])


def save_anchors(path: str | Path, anchors: dict[str, np.ndarray], cfg: ModelConfig, seed: int | None = None) -> None:
    """Write ``anchors`` (checked against ``cfg``) as float32 safetensors, atomically. Metadata: ``format``,
    ``config`` (name), ``seed`` (``seed``, else the :class:`AnchorSet`'s; "" unknown), ``notes`` and ``counts``
    (JSON)."""
    from safetensors.numpy import save

    check_anchors(anchors, cfg, str(path))
    s = seed if seed is not None else getattr(anchors, "seed", None)
    meta = {"format": FORMAT, "config": cfg.name, "seed": "" if s is None else str(int(s)),
            "notes": json.dumps(getattr(anchors, "notes", [])), "counts": json.dumps(getattr(anchors, "counts", {}))}
    tensors = {k: np.ascontiguousarray(anchors[k], np.float32) for k in ANCHOR_KEYS}
    atomic_write_bytes(Path(path), save(tensors, metadata=meta))


def load_anchors(path: str | Path) -> AnchorSet:
    """The anchors of a :func:`save_anchors` file (arrays float32; ``notes``, ``counts``, ``seed``, ``config``
    from its metadata; ``path`` set). A missing or unreadable file is a :class:`HipadInputError` naming it."""
    from safetensors import SafetensorError, safe_open

    p = Path(path)
    if not p.is_file():
        raise HipadInputError("no such anchors file", file=str(p))
    try:
        with safe_open(str(p), framework="numpy") as f:
            meta = f.metadata() or {}
            arrays = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError, ValueError) as e:
        raise HipadInputError(f"not a readable safetensors file ({e})", file=str(p)) from None
    try:
        notes, counts = json.loads(meta.get("notes", "[]")), json.loads(meta.get("counts", "{}"))
    except ValueError:
        notes, counts = [], {}
    seed = int(meta["seed"]) if meta.get("seed", "").isdigit() else None
    return AnchorSet(arrays, notes, counts, seed, meta.get("config", ""), str(p))


def apply_anchors(model: HipAD, anchors: dict[str, np.ndarray]) -> None:
    """Copy ``anchors`` (checked against ``model.cfg``; errors name the anchors' ``path`` and the tensor) into
    ``head.det_instance_bank.anchor`` (num_det, 11), ``head.map_instance_bank.anchor`` (num_map, 2 P),
    ``head.plan_instance_bank.anchor`` (num_plan, 2 T) and ``head.motion_anchor`` (C, M, T, 2), in place."""
    import torch

    check_anchors(anchors, model.cfg, getattr(anchors, "path", "") or "anchors")
    head = model.head
    targets = {"det": head.det_instance_bank.anchor, "map": head.map_instance_bank.anchor,
               "plan": head.plan_instance_bank.anchor, "motion": head.motion_anchor}
    with torch.no_grad():
        for name, param in targets.items():
            param.copy_(torch.as_tensor(np.asarray(anchors[name], np.float32)).to(param))
