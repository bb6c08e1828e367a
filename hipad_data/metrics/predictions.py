"""The prediction file: loading and validation before any metric runs.

Format (JSON Schema: ``hipad_data/schemas/predictions.schema.json``)::

    {"meta": {...}, "results": {token: {"boxes": [box, ...], "plan": {granularity: [[x, y], ...]}}}}

A box has the nuScenes submission fields: translation (3, global), size (w, l, h), rotation (w, x, y, z,
global), velocity (2, global vx, vy; NaN allowed as the devkit allows it), detection_name (one of the 10
classes), detection_score, attribute_name ('' or a nuScenes attribute). A box without ``velocity`` (the key
absent, or ``null``) has *no velocity*: NaN, the devkit's value for a GT box without neighbours, which leaves
the box out of AVE. It is never read as [0, 0] (that scores a made-up standstill: mAVE 0.50 -> 1.03 on held-out
data); ``Predictions.velocity_missing`` marks these boxes and the report counts them. (The devkit itself
rejects such a file with a KeyError.) A plain nuScenes detection submission
(``results[token]`` is a list of boxes) is accepted as is. Every problem names the token and the field.

Tracking (nuScenes tracking submission fields): a box may carry ``tracking_id`` (a string, unique within its
sample; an integer is read as its decimal string), ``tracking_name`` (one of the 7 tracking classes) and
``tracking_score`` (finite), all three or none. A box with them may leave out ``detection_name`` /
``detection_score``: its tracking class and score then stand for them, so a plain nuScenes tracking
submission is accepted as is (and scores detection too, without attributes).

Files with boxes go through the fast columnar reader (:mod:`hipad_data.metrics.prediction_scan`); it declines
anything unusual or wrong, and those files (and plan-only ones) are read here record by record.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import orjson
from numpy.typing import ArrayLike, NDArray

from hipad_data._arrays import Problem
from hipad_data._values import is_number
from hipad_data.categories import DETECTION_CLASSES
from hipad_data.errors import HipadInputError
from hipad_data.metrics.detection.boxes import UNKNOWN_POINTS, DetBoxes
from hipad_data.metrics.detection.config import ATTRIBUTE_INDEX, CLASS_INDEX
from hipad_data.metrics.detection.ground_truth import yaw_of
from hipad_data.metrics.map.polylines import MapPolylines
from hipad_data.metrics.prediction_extras import read_map, read_trajs
from hipad_data.metrics.prediction_scan import read_writable, scan_boxes
from hipad_data.metrics.tracking.boxes import TRACKING_INDEX

if TYPE_CHECKING:
    from hipad_data.metrics.tracking.boxes import TrackBoxes

SCHEMA_PATH = Path(__file__).resolve().parents[1] / "schemas" / "predictions.schema.json"
MAX_BOXES_PER_SAMPLE = 500


@dataclass(frozen=True)
class Predictions:
    """A model's predictions, keyed by sample token: columnar boxes (in file order) and plans.

    - ``tokens``: (S,) the predicted samples, in file order;
    - ``box_sample``: (N,) int64, each box's index into ``tokens`` (a file's boxes are grouped by sample);
    - ``translation_m``: (N, 3) box centre, global frame (world, z up, metres);
    - ``size_wlh_m``: (N, 3) width, length, height (the devkit's w, l, h order), > 0;
    - ``rotation_wxyz``: (N, 4) global orientation quaternion (w, x, y, z), not necessarily normalised, not 0;
    - ``velocity_mps``: (N, 2) global vx, vy; NaN for no velocity;
    - ``velocity_missing``: (N,) bool, the box came without a velocity (the report counts these);
    - ``cls``: (N,) int64 :data:`CLASS_INDEX`; ``score``: (N,) detection score; ``attribute``: (N,) int64
      :data:`ATTRIBUTE_INDEX`, -1 for none;
    - ``plans``: token -> granularity (e.g. ``temporal_2hz``) -> (n, 2) plan points in the prediction frame
      (ego: x forward, y left; or lidar), metres;
    - ``meta``: the file's ``meta`` object; ``has_boxes``: at least one box;
    - ``tracking_id`` (N,) str (object) ids, '' for a box without tracking fields; ``tracking_cls`` (N,) int64
      :data:`CLASS_INDEX` of the tracking class, -1 for none; ``tracking_score`` (N,), NaN for none. All three
      are empty (length 0) when no box carries tracking fields.
    - ``map_lines``: the predicted map polylines (:class:`MapPolylines`, prediction frame, ``sample`` indexing
      ``tokens``) or None; ``trajs_m``: (N, K, T, 2) each box's forecasts as world x, y positions, or None;
      ``traj_scores``: (N, K) mode scores (NaN when not given) or None.

    Build one from a file with :func:`load_predictions` or from arrays with :meth:`from_arrays`; both validate
    with the same rules and name the token and the field of the first problem.
    """

    tokens: list[str]
    box_sample: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    translation_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    size_wlh_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    rotation_wxyz: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4)))
    velocity_mps: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    velocity_missing: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, bool))
    cls: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    score: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    attribute: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    plans: dict[str, dict[str, NDArray[np.float64]]] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    has_boxes: bool = False
    tracking_id: NDArray[np.object_] = field(default_factory=lambda: np.zeros(0, object))
    tracking_cls: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    tracking_score: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    # Map and motion (hipad_data.metrics.prediction_extras): predicted map lines (``sample`` indexes ``tokens``),
    # and per box (N, K, T, 2) world forecasts and (N, K) mode scores (NaN when not given); None when absent.
    map_lines: MapPolylines | None = None
    trajs_m: NDArray[np.float64] | None = None
    traj_scores: NDArray[np.float64] | None = None

    @staticmethod
    def from_arrays(tokens: Sequence[str], *, box_sample: ArrayLike | None = None,
                    translation_m: ArrayLike | None = None, size_wlh_m: ArrayLike | None = None,
                    rotation_wxyz: ArrayLike | None = None, detection_name: ArrayLike | None = None,
                    detection_score: ArrayLike | None = None, velocity_mps: ArrayLike | None = None,
                    attribute_name: ArrayLike | None = None, plans: Mapping[str, ArrayLike] | None = None,
                    meta: Mapping[str, Any] | None = None, max_boxes: int = MAX_BOXES_PER_SAMPLE,
                    tracking_id: ArrayLike | None = None, tracking_name: ArrayLike | None = None,
                    tracking_score: ArrayLike | None = None, trajs_m: ArrayLike | None = None,
                    traj_scores: ArrayLike | None = None, traj_type: str = "global",
                    map_lines: MapPolylines | None = None) -> Predictions:
        """A model's outputs as Predictions, scored without a file; validated with the file readers' rules, the
        first problem raising :class:`HipadInputError` that names the token and the field as they do
        (``record <token>: field boxes[2].size: sizes must be > 0``; ``boxes[k]`` counts the token's boxes).

        ``tokens``: (S,) distinct sample tokens. Boxes (all of them, or none): ``box_sample`` (N,) index into
        ``tokens``; ``translation_m`` (N, 3), ``size_wlh_m`` (N, 3) w, l, h > 0, ``rotation_wxyz`` (N, 4) non-zero,
        all global frame, metres; ``detection_name`` (N,) class names or :data:`CLASS_INDEX` indices;
        ``detection_score`` (N,) finite. Optional: ``velocity_mps`` (N, 2) global, NaN for none (default: none; a
        row of NaN counts as without velocity, as a file's absent velocity does); ``attribute_name`` (N,) names
        ('' for none) or :data:`ATTRIBUTE_INDEX` indices (-1 for none). ``plans``: granularity -> (S, n, 2)
        points (prediction frame, metres), row ``i`` the plan of ``tokens[i]``. ``max_boxes``: per sample.

        Tracking (all three or none; every box tracked): ``tracking_id`` (N,) strings or integers (read as their
        decimal strings), ``tracking_name`` (N,) tracking class names or :data:`CLASS_INDEX` indices of tracking
        classes, ``tracking_score`` (N,) finite. Motion: ``trajs_m`` (N, K, T, 2) forecasts, ``traj_type``
        ``"global"`` (world x, y positions at +1 .. +T steps, 2 Hz) or ``"offset"`` (displacements from the box
        centre, world axes); ``traj_scores`` (N, K) finite (default NaN: not given). Map: ``map_lines`` a
        :class:`~hipad_data.metrics.map.MapPolylines` (``MapPolylines.from_lines``) in the prediction frame whose
        ``sample`` indexes ``tokens``. Problems name ``boxes[k].tracking_name``, ``boxes[k].trajs``,
        ``map_lines.<field>`` as the file reader names its fields."""
        # Imported here: prediction_arrays builds on this module's type and reasons (one module would pass 500 lines).
        from hipad_data.metrics.prediction_arrays import predictions_from_arrays

        return predictions_from_arrays(tokens, box_sample=box_sample, translation_m=translation_m,
                                       size_wlh_m=size_wlh_m, rotation_wxyz=rotation_wxyz,
                                       detection_name=detection_name, detection_score=detection_score,
                                       velocity_mps=velocity_mps, attribute_name=attribute_name, plans=plans,
                                       meta=meta, max_boxes=max_boxes, tracking_id=tracking_id,
                                       tracking_name=tracking_name, tracking_score=tracking_score, trajs_m=trajs_m,
                                       traj_scores=traj_scores, traj_type=traj_type, map_lines=map_lines)

    def problems(self) -> list[Problem]:
        """Every violated structural rule (types, shapes, dtypes, ranges), each naming its field; [] when
        valid. The readers check more (the token of a bad box, the JSON); this is what the metrics rely on."""
        from hipad_data.metrics.prediction_arrays import prediction_problems

        return prediction_problems(self)

    def validate(self) -> None:
        """Raise :class:`HipadInputError` naming the first violated field (see :meth:`problems`)."""
        found = self.problems()
        if found:
            raise HipadInputError(found[0].message, field=f"Predictions.{found[0].field}")

    def track_boxes(self, tokens: Sequence[str], path: str | Path = "") -> TrackBoxes:
        """The boxes with tracking fields as :class:`~hipad_data.metrics.tracking.TrackBoxes` (file order) whose
        ``sample`` indexes ``tokens``; an error (naming ``path``) when no box carries them."""
        from hipad_data.metrics.tracking.boxes import TrackBoxes

        tracked = np.flatnonzero(self.tracking_cls >= 0) if len(self.tracking_cls) else np.zeros(0, np.int64)
        if not len(tracked):
            raise HipadInputError("no box carries tracking_id / tracking_name / tracking_score (--metrics "
                                  "tracking scores tracked boxes)", file=str(path), field="boxes.tracking_id")
        index = {t: i for i, t in enumerate(tokens)}
        unknown = next((t for t in self.tokens if t not in index), None)
        if unknown is not None:
            raise HipadInputError("unknown sample token (not a sample of the evaluation)", record=unknown,
                                  field="results")
        to_eval = np.array([index[t] for t in self.tokens], np.int64)
        uniq, inv = np.unique(self.tracking_id[tracked].astype(str), return_inverse=True)
        return TrackBoxes(to_eval[self.box_sample[tracked]], self.tracking_cls[tracked],
                          inv.astype(np.int64).reshape(-1), self.translation_m[tracked], self.tracking_score[tracked],
                          np.full(len(tracked), UNKNOWN_POINTS, np.int64), tuple(uniq.tolist()))

    def det_boxes(self, tokens: Sequence[str]) -> DetBoxes:
        """The predicted boxes as :class:`DetBoxes` (file order) whose ``sample`` indexes ``tokens`` (the
        evaluation's samples, e.g. ``gt_boxes(...).tokens``); a predicted token not among them is an error."""
        index = {t: i for i, t in enumerate(tokens)}
        unknown = next((t for t in self.tokens if t not in index), None)
        if unknown is not None:
            raise HipadInputError("unknown sample token (not a sample of the evaluation)", record=unknown,
                                  field="results")
        n = len(self.box_sample)
        to_eval = np.array([index[t] for t in self.tokens], np.int64)
        sample = to_eval[self.box_sample] if n else np.zeros(0, np.int64)
        return DetBoxes(sample, self.cls, self.translation_m, self.size_wlh_m, yaw_of(self.rotation_wxyz),
                        self.velocity_mps, self.attribute, self.score, np.full(n, UNKNOWN_POINTS, np.int64),
                        self.velocity_missing)

    def eval_samples(self, tokens: Sequence[str]) -> NDArray[np.int64]:
        """(S_pred,) the index in ``tokens`` (the evaluation's samples) of each predicted token; a predicted token
        not among them is an error."""
        index = {t: i for i, t in enumerate(tokens)}
        unknown = next((t for t in self.tokens if t not in index), None)
        if unknown is not None:
            raise HipadInputError("unknown sample token (not a sample of the evaluation)", record=unknown,
                                  field="results")
        return np.array([index[t] for t in self.tokens], np.int64)


#: The readers' reasons, shared by the file readers and :meth:`Predictions.from_arrays`.
SIZE_RULE = "sizes must be > 0"
ZERO_QUATERNION = "zero quaternion"
NON_FINITE = "NaN or infinite value"


def too_many(n: int, max_boxes: int) -> str:
    """The readers' reason for a sample with ``n`` > ``max_boxes`` boxes."""
    return f"{n} boxes; at most {max_boxes} per sample"


def unknown_class(name: object) -> str:
    """The readers' reason for a box whose class is not a detection class."""
    return f"unknown class {name!r} (expected one of {', '.join(DETECTION_CLASSES)})"


def _err(path: Path | str, token: str, fld: str, reason: str) -> HipadInputError:
    return HipadInputError(reason, file=str(path), record=token, field=fld)


def _vector(path: Path, token: str, fld: str, value: Any, n: int, allow_nan: bool = False) -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise _err(path, token, fld, f"expected a list of {n} numbers")
    out = []
    for v in value:
        if not is_number(v):
            if allow_nan and v is None:
                out.append(math.nan)
                continue
            raise _err(path, token, fld, f"expected numbers, got {v!r}")
        f = float(v)
        if not allow_nan and not math.isfinite(f):
            raise _err(path, token, fld, NON_FINITE)
        out.append(f)
    return out


def load_predictions(path: str | Path, max_boxes: int = MAX_BOXES_PER_SAMPLE) -> Predictions:
    """Load and validate; every problem raises a HipadInputError naming the token and the field."""
    p = Path(path)
    try:
        with open(p, "rb") as f:  # opened once: a pipe (--pred <(zcat preds.json.gz)) can be read only once
            if f.seekable():
                quick = scan_boxes(read_writable(f), max_boxes)
                if quick is None:  # the scan rewrote its buffer: read the file again for the slow reader
                    f.seek(0)
                    raw = f.read()
            else:
                raw = f.read()
                quick = scan_boxes(np.frombuffer(raw, np.uint8).copy(), max_boxes)
        if quick is not None:
            return Predictions(**quick)
    except OSError as e:
        raise HipadInputError(f"cannot read ({e.strerror})", file=str(p)) from e
    try:
        doc = orjson.loads(raw)
    except orjson.JSONDecodeError as e:
        try:  # Python's json writes NaN / Infinity, which strict JSON (and orjson) rejects; the devkit reads them
            doc = json.loads(raw)
        except (ValueError, UnicodeDecodeError):
            raise HipadInputError(f"invalid JSON ({e}); the file may be truncated", file=str(p)) from e
    if not isinstance(doc, dict) or not isinstance(doc.get("results"), dict):
        raise HipadInputError('expected an object with "results": {token: ...}', file=str(p), field="results")
    return _validate_slowly(doc, p, max_boxes)


def _validate_slowly(doc: dict[str, Any], p: Path, max_boxes: int) -> Predictions:
    """Record by record, so that the first problem is named precisely."""
    tokens = list(doc["results"])
    tr, sz, rot, vel, cls, score, attr, btok = [], [], [], [], [], [], [], []
    no_vel: list[bool] = []
    tid: list[str] = []
    tcls: list[int] = []
    tscore: list[float] = []
    plans: dict[str, dict[str, NDArray[np.float64]]] = {}
    has_boxes = False
    map_rows: list[tuple[int, int, float, NDArray[np.float64]]] = []  # (token index, class, score, points)
    tok_index = {t: i for i, t in enumerate(tokens)}
    trajs: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
    traj_shape: tuple[int, int] | None = None
    for token, entry in doc["results"].items():
        if isinstance(entry, list):
            boxes, plan = entry, None
        elif isinstance(entry, dict):
            unknown = set(entry) - {"boxes", "plan", "map"}
            if unknown:
                raise _err(p, token, sorted(unknown)[0], 'unknown key (expected "boxes", "plan" and "map")')
            boxes, plan = entry.get("boxes", []), entry.get("plan")
            if "map" in entry:
                for c, sc, pts in read_map(p, token, entry["map"]):
                    map_rows.append((tok_index[token], c, sc, pts))
        else:
            raise _err(p, token, "results", "expected a list of boxes or an object with boxes / plan")
        if not isinstance(boxes, list):
            raise _err(p, token, "boxes", "expected a list")
        if boxes:
            has_boxes = True
        if len(boxes) > max_boxes:
            raise _err(p, token, "boxes", too_many(len(boxes), max_boxes))
        for i, b in enumerate(boxes):
            f = f"boxes[{i}]"
            if not isinstance(b, dict):
                raise _err(p, token, f, "expected an object")
            if b.get("sample_token", token) != token:
                raise _err(p, token, f"{f}.sample_token", f"says {b.get('sample_token')!r}")
            trk = _tracking_fields(p, token, f, b)
            for key in ("translation", "size", "rotation", "detection_name", "detection_score"):
                if key not in b and not (trk and key.startswith("detection_")):
                    raise _err(p, token, f"{f}.{key}", "missing")
            tid.append(trk[0] if trk else "")
            tcls.append(trk[1] if trk else -1)
            tscore.append(trk[2] if trk else math.nan)
            tr.append(_vector(p, token, f"{f}.translation", b["translation"], 3))
            size = _vector(p, token, f"{f}.size", b["size"], 3)
            if min(size) <= 0:
                raise _err(p, token, f"{f}.size", SIZE_RULE)
            sz.append(size)
            q = _vector(p, token, f"{f}.rotation", b["rotation"], 4)
            if sum(v * v for v in q) == 0:
                raise _err(p, token, f"{f}.rotation", ZERO_QUATERNION)
            rot.append(q)
            v = b.get("velocity")  # absent or null: no velocity (NaN), never [0, 0]
            no_vel.append(v is None)
            vel.append([math.nan, math.nan] if v is None else _vector(p, token, f"{f}.velocity", v, 2, allow_nan=True))
            name = b["detection_name"] if "detection_name" in b else b["tracking_name"]
            if name not in CLASS_INDEX:
                raise _err(p, token, f"{f}.detection_name", unknown_class(name))
            cls.append(CLASS_INDEX[name])
            s = b["detection_score"] if "detection_score" in b else b["tracking_score"]
            if not is_number(s) or not math.isfinite(float(s)):
                raise _err(p, token, f"{f}.detection_score", f"expected a finite number, got {s!r}")
            score.append(float(s))
            a = b.get("attribute_name", "")
            if a != "" and a not in ATTRIBUTE_INDEX:
                raise _err(p, token, f"{f}.attribute_name", f"unknown attribute {a!r}")
            attr.append(ATTRIBUTE_INDEX.get(a, -1))
            btok.append(token)
            tr_i = read_trajs(p, token, f, b, traj_shape)
            if tr_i is None and trajs:
                raise _err(p, token, f"{f}.trajs", "missing (once a box has trajs, every box needs them)")
            if tr_i is not None:
                if len(trajs) != len(btok) - 1:
                    raise _err(p, token, f"{f}.trajs", "given, but earlier boxes have none (every box or none)")
                trajs.append(tr_i)
                traj_shape = (tr_i[0].shape[0], tr_i[0].shape[1])
        if plan is not None:
            if not isinstance(plan, dict):
                raise _err(p, token, "plan", "expected {granularity: [[x, y], ...]}")
            plans[token] = {}
            for gran, pts in plan.items():
                if not isinstance(pts, list) or not pts:
                    raise _err(p, token, f"plan.{gran}", "expected a non-empty list of [x, y]")
                arr = [_vector(p, token, f"plan.{gran}[{k}]", xy, 2) for k, xy in enumerate(pts)]
                plans[token][str(gran)] = np.asarray(arr, dtype=np.float64)
    where = {t: i for i, t in enumerate(tokens)}
    boxes_of: dict[str, Any] = {}
    if tr:
        boxes_of = {"translation_m": np.asarray(tr), "size_wlh_m": np.asarray(sz), "rotation_wxyz": np.asarray(rot),
                    "velocity_mps": np.asarray(vel), "cls": np.asarray(cls, np.int64), "score": np.asarray(score),
                    "attribute": np.asarray(attr, np.int64), "velocity_missing": np.asarray(no_vel, bool)}
        if any(c >= 0 for c in tcls):
            boxes_of.update(tracking_id=np.asarray(tid, dtype=object), tracking_cls=np.asarray(tcls, np.int64),
                            tracking_score=np.asarray(tscore, np.float64))
    extras: dict[str, Any] = {}
    if trajs:
        extras["trajs_m"] = np.stack([t for t, _ in trajs])
        extras["traj_scores"] = np.stack([s for _, s in trajs])
    if any("map" in e for e in doc["results"].values() if isinstance(e, dict)):
        extras["map_lines"] = MapPolylines.from_lines([r[0] for r in map_rows], [r[1] for r in map_rows],
                                                      [r[3] for r in map_rows], [r[2] for r in map_rows]) \
            if map_rows else MapPolylines.empty()
    return Predictions(tokens=tokens, box_sample=np.asarray([where[t] for t in btok], np.int64), plans=plans,
                       meta=dict(doc.get("meta") or {}), has_boxes=has_boxes, **boxes_of, **extras)


TRACKING_FIELDS = ("tracking_id", "tracking_name", "tracking_score")


def _tracking_fields(p: Path, token: str, f: str, b: dict[str, Any]) -> tuple[str, int, float] | None:
    """A box's (tracking_id, tracking class index, tracking_score), or None without tracking fields; all three
    or none, each checked (one error naming the field)."""
    have = [k for k in TRACKING_FIELDS if k in b]
    if not have:
        return None
    for k in TRACKING_FIELDS:
        if k not in b:
            raise _err(p, token, f"{f}.{k}",
                       f"missing (a box with {have[0]} needs all of {', '.join(TRACKING_FIELDS)})")
    tid = b["tracking_id"]
    if isinstance(tid, bool) or not isinstance(tid, str | int) or tid == "":
        raise _err(p, token, f"{f}.tracking_id", f"expected a non-empty string, got {tid!r}")
    name = b["tracking_name"]
    if name not in TRACKING_INDEX:
        raise _err(p, token, f"{f}.tracking_name", f"unknown tracking class {name!r} (expected one of "
                                                    f"{', '.join(TRACKING_INDEX)})")
    score = b["tracking_score"]
    if not is_number(score) or not math.isfinite(float(score)):
        raise _err(p, token, f"{f}.tracking_score", f"expected a finite number, got {score!r}")
    return str(tid), TRACKING_INDEX[name], float(score)


def check_tokens(preds: Predictions, known: list[str], path: str | Path, allow_missing: bool) -> None:
    """Unknown tokens are always an error; missing ones unless ``allow_missing`` (no boxes, no plan)."""
    known_set = set(known)
    for t in preds.tokens:
        if t not in known_set:
            raise HipadInputError("unknown sample token (not a keyframe of the cache)", file=str(path), record=t,
                                  field="results")
    if not allow_missing:
        have = set(preds.tokens)
        missing = [t for t in known if t not in have]
        if missing:
            raise HipadInputError(f"{len(missing)} keyframe(s) have no prediction (use --allow-missing to score "
                                  f"them as 'no boxes, no plan')", file=str(path), record=missing[0],
                                  field="results")
