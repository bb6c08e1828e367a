"""Data-model validation: each broken field raises a ClipValidationError that names it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hipad_data._arrays import strings
from hipad_data.clip import Agents, Clip, EgoTrack, Keyframes, MapElements, clip_differences
from hipad_data.errors import ClipValidationError
from hipad_data.testing.clips import make_clip


def test_valid_clip_builds_and_equals_itself() -> None:
    clip = make_clip(1)
    assert clip.n_frames == 8
    assert clip_differences(clip, make_clip(1)) == []
    assert clip_differences(clip, make_clip(2)) != []


def _replace(part: object, **kw: object) -> object:
    return dataclasses.replace(part, **kw)  # type: ignore[type-var]


def _kf(**kw: object) -> object:
    return _replace(make_clip(0).keyframes, **kw)


CASES = [
    ("timestamp dtype", lambda: _kf(timestamp_ns=make_clip(0).keyframes.timestamp_ns.astype(np.float64)),
     "Keyframes.timestamp_ns", "dtype"),
    ("non-monotonic", lambda: _kf(timestamp_ns=make_clip(0).keyframes.timestamp_ns[::-1].copy()),
     "Keyframes.timestamp_ns", "strictly increasing"),
    ("equal timestamps", lambda: _kf(timestamp_ns=np.zeros(8, np.int64)), "Keyframes.timestamp_ns",
     "strictly increasing"),
    ("token shape", lambda: _kf(token=strings(["a"])), "Keyframes.token", "shape"),
    ("nan pose", lambda: _kf(ego_translation_m=np.where(np.arange(24).reshape(8, 3) == 7, np.nan,
                                                        make_clip(0).keyframes.ego_translation_m)),
     "Keyframes.ego_translation_m", "row 2"),
    ("quaternion norm", lambda: _kf(ego_rotation_wxyz=make_clip(0).keyframes.ego_rotation_wxyz * 2),
     "Keyframes.ego_rotation_wxyz", "norm"),
    ("object strings", lambda: _kf(token=np.array(["a"] * 8, dtype=object)), "Keyframes.token", "dtype"),
    ("extra rows", lambda: _kf(extra={"command": np.zeros(3)}), "Keyframes.keyframes.extra['command']", "rows"),
    ("ego velocity shape", lambda: _replace(make_clip(0).ego, velocity_mps=np.zeros((2, 3))), "EgoTrack.velocity_mps",
     "shape"),
    ("agent category", lambda: _replace(make_clip(0).agents, category=strings(["spaceship"] * 40)),
     "Agents.category", "spaceship"),
    ("agent yaw", lambda: _replace(make_clip(0).agents, yaw_rad=make_clip(0).agents.yaw_rad + 0.1),
     "Agents.yaw_rad", "rotation"),
    ("agent order", lambda: _replace(make_clip(0).agents, frame_index=make_clip(0).agents.frame_index[::-1].copy()),
     "Agents.frame_index", "sorted"),
    ("agent negative size", lambda: _replace(make_clip(0).agents, size_m=-make_clip(0).agents.size_m),
     "Agents.size_m", ">= 0"),
    ("duplicate track", lambda: _replace(make_clip(0).agents, track_id=strings(["x"] * 40)), "Agents.track_id",
     "twice"),
    ("map offsets", lambda: _replace(make_clip(0).map, point_offsets=make_clip(0).map.point_offsets + 1),
     "MapElements.point_offsets", "start at 0"),
    ("camera rigid", lambda: _replace(make_clip(0).cameras, ego_from_camera=make_clip(0).cameras.ego_from_camera * 2),
     "CameraRig.ego_from_camera", "rigid"),
]


@pytest.mark.parametrize(("build", "field", "text"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_part_validation_names_the_field(build, field: str, text: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ClipValidationError) as info:
        build()
    assert isinstance(info.value, ValueError)
    assert field in str(info.value)
    assert text in str(info.value)


def test_clip_level_rules() -> None:
    clip = make_clip(0)
    with pytest.raises(ClipValidationError, match=r"agents\.frame_index"):
        dataclasses.replace(clip, agents=_replace(clip.agents, frame_index=clip.agents.frame_index + 1))
    with pytest.raises(ClipValidationError, match="clip_id"):
        dataclasses.replace(clip, clip_id="../escape")
    with pytest.raises(ClipValidationError, match="ego_from_lidar"):
        dataclasses.replace(clip, ego_from_lidar=np.eye(4) * 3)
    with pytest.raises(ClipValidationError, match=r"cameras\.image_path"):
        dataclasses.replace(clip, cameras=make_clip(0, n_frames=3).cameras)
    empty_kf = Keyframes(np.zeros(0, np.int64), strings([]), np.zeros((0, 3)), np.zeros((0, 4)))
    with pytest.raises(ClipValidationError, match="at least one keyframe"):
        dataclasses.replace(clip, keyframes=empty_kf, agents=Agents.empty(),
                            cameras=dataclasses.replace(clip.cameras).empty(0))


def test_error_names_the_clip_record() -> None:
    clip = make_clip(0)
    bad = EgoTrack.unchecked(**{f.name: getattr(clip.ego, f.name) for f in dataclasses.fields(EgoTrack)}
                             | {"yaw_rate_radps": np.zeros(3)})
    with pytest.raises(ClipValidationError) as info:
        dataclasses.replace(clip, ego=bad)
    assert info.value.record == clip.clip_id
    assert info.value.field == "ego.yaw_rate_radps"


def test_empty_parts_are_valid() -> None:
    assert len(Agents.empty()) == 0
    assert len(MapElements.empty()) == 0
    clip = make_clip(5, agents_per_frame=0, n_cameras=0, with_map=False, with_lidar=False)
    assert isinstance(clip, Clip) and clip.ego_from_lidar is None


def test_a_clip_of_unchecked_parts_validates_them() -> None:
    """Construction trusts only parts that validated themselves; a part built with unchecked() is checked again
    (and Clip.problems(), what `hipad-data validate` runs, checks every part)."""
    clip = make_clip(1)
    a = clip.agents
    values = {f.name: getattr(a, f.name) for f in dataclasses.fields(a)}
    bad = Agents.unchecked(**{**values, "size_m": -a.size_m})
    parts = {f.name: getattr(clip, f.name) for f in dataclasses.fields(clip)}
    with pytest.raises(ClipValidationError, match="sizes must be >= 0") as e:
        Clip(**{**parts, "agents": bad})
    assert e.value.field == "agents.size_m" and e.value.record == clip.clip_id
    unchecked = Clip.unchecked(**{**parts, "agents": bad})
    assert [p.field for p in unchecked.problems()] == ["agents.size_m"]
    assert [p.field for p in unchecked.problems(trust_validated_parts=True)] == ["agents.size_m"]
    assert Clip(**parts).problems(trust_validated_parts=True) == []  # the validated parts pass as they are
