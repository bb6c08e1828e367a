"""Bench2Drive boxes -> columns: in bulk when every value is of its plain JSON type, else field by field.

A per-box read through :class:`Fields` was half the conversion time. The fast path pulls each field of every
box out as one column and accepts the columns only when every value has the plain type a good file gives
(:mod:`~hipad_data.converters.bench2drive.plain`: numbers ``int`` or ``float``, never ``bool``; strings ``str``;
flags ``bool``; point counts ``int``; centres and matrices finite).
When any check fails, the boxes are read again through :class:`Fields`, frame by frame, box by box and field by
field in the order the converter always read them: that raises the one error naming the frame file, the frame
and the field, or, where a value is good but not plain (a ``num_points`` of ``3.0``), gives the same columns.
Whatever the fast path accepts, :class:`Fields` accepts with the same values, so the two paths agree.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import chain, compress, repeat
from typing import Any

import numpy as np

from hipad_data.converters.bench2drive.fields import Fields
from hipad_data.converters.bench2drive.plain import (
    ABSENT,
    F64,
    Absent,
    column,
    only,
    plain_matrices,
    plain_numbers,
    plain_triples,
)

_ZERO3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class BoxColumns:
    """Every box of a clip but the ego's, in frame order, as read from the source (CARLA's left-handed world)."""

    frame: list[int]  # frame index
    track: list[str]  # the source id, as a string
    cls: list[str]  # CARLA class ("" where missing)
    type_id: list[str]  # "" where missing
    source: list[str]  # the type_id where present, else the class
    state: list[str]  # the class where missing
    center: F64  # (m, 3) left-handed world, finite
    rotation_deg: F64  # (m, 3) Unreal (pitch, roll, yaw)
    extent: F64  # (m, 3) half sizes
    static: list[int]  # rows of static boxes with a world2vehicle
    world2vehicle: F64  # (len(static), 4, 4), finite
    speed: F64  # (m,) NaN where null
    num_points: list[int]  # -1 where missing
    light_state: list[str]
    affects_ego: list[bool]


def read_boxes(frames: list[dict[str, Any]], fs: list[Fields]) -> BoxColumns:
    """The boxes of ``frames`` (``fs``: the same frames as :class:`Fields`, read only when the fast path fails)."""
    return _plain_columns(frames) or _checked_columns(fs)


def _plain_columns(frames: list[dict[str, Any]]) -> BoxColumns | None:
    """The fast path: None as soon as any value is not of its plain type (then :func:`_checked_columns` runs)."""
    per_frame = [f.get("bounding_boxes", []) for f in frames]
    if not (only(per_frame, list) and only(chain.from_iterable(per_frame), dict)):
        return None
    boxes: list[dict[str, Any]] = list(chain.from_iterable(b[1:] for b in per_frame))  # box 0 is the ego's
    frame = list(chain.from_iterable(repeat(i, len(b) - 1) for i, b in enumerate(per_frame)))
    cls = column(boxes, "class", "")
    if not only(cls, str):
        return None
    keep = [c != "ego_vehicle" for c in cls]
    if not all(keep):
        boxes, frame, cls = list(compress(boxes, keep)), list(compress(frame, keep)), list(compress(cls, keep))
    center = plain_triples(column(boxes, "center", ABSENT))
    rotation = plain_triples(column(boxes, "rotation", _ZERO3))
    extent = plain_triples(column(boxes, "extent", _ZERO3))
    if center is None or rotation is None or extent is None or not np.isfinite(center).all():
        return None
    states, type_ids = column(boxes, "state", ABSENT), column(boxes, "type_id", ABSENT)
    speed, points = plain_numbers(column(boxes, "speed", None)), column(boxes, "num_points", -1)
    lights, affects = column(boxes, "light_state", ""), column(boxes, "affects_ego", False)
    if not (only(states, str, Absent) and only(type_ids, str, Absent) and speed is not None and only(points, int)
            and only(lights, str) and only(affects, bool)):
        return None
    state = states if ABSENT not in states else [c if s is ABSENT else s for s, c in zip(states, cls, strict=True)]
    static = [r for r in compress(range(len(boxes)), map("static".__eq__, state)) if "world2vehicle" in boxes[r]]
    w2v = plain_matrices([boxes[r]["world2vehicle"] for r in static])
    if w2v is None:
        return None
    no_type = ABSENT in type_ids
    return BoxColumns(
        frame=frame, track=list(map(str, column(boxes, "id", ""))), cls=cls,
        type_id=[t if t is not ABSENT else "" for t in type_ids] if no_type else type_ids,
        source=[t if t is not ABSENT else c for t, c in zip(type_ids, cls, strict=True)] if no_type else type_ids,
        state=state, center=center, rotation_deg=rotation, extent=extent, static=static, world2vehicle=w2v,
        speed=speed, num_points=points, light_state=lights, affects_ego=affects)


def _checked_columns(fs: list[Fields]) -> BoxColumns:
    """Every box read through :class:`Fields`: the first bad value raises the error that names it."""
    rows: dict[str, list[Any]] = {k: [] for k in BoxColumns.__dataclass_fields__}
    w2v: list[F64] = []
    for i, f in enumerate(fs):
        for b in f.objects("bounding_boxes", [])[1:]:
            cls = b.string("class", "")
            if cls == "ego_vehicle":
                continue
            bid = str(b.get("id", ""))
            center = b.numbers("center", 3)
            if not np.isfinite(center).all():
                raise b.error(f"non-finite value in {center.tolist()}", "center")
            rotation = b.numbers("rotation", 3, _ZERO3)
            state = b.string("state", cls)
            if state == "static" and b.has("world2vehicle"):
                rows["static"].append(len(rows["frame"]))
                w2v.append(b.matrix("world2vehicle"))
            extent = b.numbers("extent", 3, _ZERO3)
            affects = b.get("affects_ego", False)
            if not isinstance(affects, bool):
                raise b.error(f"expected true or false, got {affects!r}", "affects_ego")
            type_id = b.string("type_id", "")
            values = {"frame": i, "track": bid, "cls": cls, "type_id": type_id,
                      "source": type_id if b.has("type_id") else cls, "state": state, "center": center,
                      "rotation_deg": rotation, "extent": extent, "speed": b.optional_number("speed"),
                      "num_points": b.integer("num_points", -1), "light_state": b.string("light_state", ""),
                      "affects_ego": affects}
            for k, v in values.items():
                rows[k].append(v)
    m = len(rows["frame"])
    return BoxColumns(
        frame=rows["frame"], track=rows["track"], cls=rows["cls"], type_id=rows["type_id"], source=rows["source"],
        state=rows["state"], center=np.array(rows["center"], np.float64).reshape(m, 3),
        rotation_deg=np.array(rows["rotation_deg"], np.float64).reshape(m, 3),
        extent=np.array(rows["extent"], np.float64).reshape(m, 3), static=rows["static"],
        world2vehicle=np.array(w2v, np.float64).reshape(len(w2v), 4, 4),
        speed=np.array([np.nan if s is None else s for s in rows["speed"]], np.float64).reshape(m),
        num_points=rows["num_points"], light_state=rows["light_state"], affects_ego=rows["affects_ego"])
