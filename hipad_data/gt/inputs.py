"""The array types in and out of the ground truth: :class:`GTInput` (one clip's arrays) and :class:`GTBatch`
(every keyframe of a batch of clips). Frames, units and shapes are in the field names and comments."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

from hipad_data._arrow_numpy import arrow_strings
from hipad_data._checks import require, require_increasing, require_range
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True)
class GTInput:
    """The arrays of one clip that the ground truth needs (from a Clip, or straight from a cache file).

    K keyframes, T ego poses, M boxes. Poses are world_from_ego in the clip's world frame (right-handed, z up,
    metres; quaternions w, x, y, z). String columns are numpy str arrays or Arrow string arrays.
    """

    clip_id: str
    kf_timestamp_ns: I64  # (K,) int64 ns, increasing
    kf_token: Any  # (K,) source tokens
    kf_translation_m: F64  # (K, 3) world_from_ego translation at each keyframe
    kf_rotation_wxyz: F64  # (K, 4)
    ego_timestamp_ns: I64  # (T,) int64 ns, increasing
    ego_translation_m: F64  # (T, 3) world_from_ego translation of the ego track
    ego_rotation_wxyz: F64  # (T, 4)
    ego_velocity_mps: F64  # (T, 3) world frame
    ego_acceleration_mps2: F64  # (T, 3) world frame
    ego_yaw_rate_radps: F64  # (T,)
    ego_from_lidar: F64 | None  # (4, 4) LIDAR_TOP calibration (metres), None when the clip has none
    agent_frame_index: NDArray[np.int32]  # (M,) keyframe of each box
    agent_track_id: Any  # (M,)
    agent_category: Any  # (M,) unified category names
    agent_center_m: F64  # (M, 3) world frame
    source_command: NDArray[np.int64] | None = None  # (K,) the source's own command (Bench2Drive), else None

    @classmethod
    def from_clip(cls, clip: Clip) -> GTInput:
        """The arrays of ``clip`` (no copies); ``source_command`` is its ``command_near`` keyframe extra."""
        k, e, a = clip.keyframes, clip.ego, clip.agents
        return cls(clip_id=clip.clip_id, kf_timestamp_ns=k.timestamp_ns, kf_token=k.token,
                   kf_translation_m=k.ego_translation_m, kf_rotation_wxyz=k.ego_rotation_wxyz,
                   ego_timestamp_ns=e.timestamp_ns, ego_translation_m=e.translation_m,
                   ego_rotation_wxyz=e.rotation_wxyz, ego_velocity_mps=e.velocity_mps,
                   ego_acceleration_mps2=e.acceleration_mps2, ego_yaw_rate_radps=e.yaw_rate_radps,
                   ego_from_lidar=clip.ego_from_lidar, agent_frame_index=a.frame_index, agent_track_id=a.track_id,
                   agent_category=a.category, agent_center_m=a.center_m,
                   source_command=k.extra.get("command_near"))

    def validate(self) -> None:
        """Shapes, dtypes, finite poses, strictly increasing timestamps and keyframe indices inside [0, K); a
        :class:`HipadInputError` naming the first bad field otherwise (the cache's clips pass by construction)."""
        k = len(self.kf_timestamp_ns)
        require("GTInput.kf_timestamp_ns", self.kf_timestamp_ns, "i8", (k,))
        require_increasing("GTInput.kf_timestamp_ns", self.kf_timestamp_ns)
        _require_len("GTInput.kf_token", self.kf_token, k)
        require("GTInput.kf_translation_m", self.kf_translation_m, "f8", (k, 3), finite=True)
        require("GTInput.kf_rotation_wxyz", self.kf_rotation_wxyz, "f8", (k, 4), finite=True)
        t = len(self.ego_timestamp_ns)
        require("GTInput.ego_timestamp_ns", self.ego_timestamp_ns, "i8", (t,))
        require_increasing("GTInput.ego_timestamp_ns", self.ego_timestamp_ns)
        require("GTInput.ego_translation_m", self.ego_translation_m, "f8", (t, 3), finite=True)
        require("GTInput.ego_rotation_wxyz", self.ego_rotation_wxyz, "f8", (t, 4), finite=True)
        require("GTInput.ego_velocity_mps", self.ego_velocity_mps, "f8", (t, 3))
        require("GTInput.ego_acceleration_mps2", self.ego_acceleration_mps2, "f8", (t, 3))
        require("GTInput.ego_yaw_rate_radps", self.ego_yaw_rate_radps, "f8", (t,))
        if self.ego_from_lidar is not None:
            require("GTInput.ego_from_lidar", self.ego_from_lidar, "f8", (4, 4), finite=True)
        m = len(self.agent_frame_index)
        require("GTInput.agent_frame_index", self.agent_frame_index, "i4", (m,))
        require_range("GTInput.agent_frame_index", self.agent_frame_index.astype(np.int64), k)
        _require_len("GTInput.agent_track_id", self.agent_track_id, m)
        _require_len("GTInput.agent_category", self.agent_category, m)
        require("GTInput.agent_center_m", self.agent_center_m, "f8", (m, 3), finite=True)
        if self.source_command is not None:
            require("GTInput.source_command", self.source_command, "i8", (k,))

    #: The cache columns ``from_columns`` needs (see ``hipad_data.cache.clip_file.read_columns``).
    COLUMNS = ("keyframes.timestamp_ns", "keyframes.token", "keyframes.ego_translation_m",
               "keyframes.ego_rotation_wxyz", "ego.timestamp_ns", "ego.translation_m", "ego.rotation_wxyz",
               "ego.velocity_mps", "ego.acceleration_mps2", "ego.yaw_rate_radps", "calibration.ego_from_lidar")
    #: The box columns, needed for agent futures only.
    AGENT_COLUMNS = ("agents.frame_index", "agents.track_id", "agents.category", "agents.center_m")
    #: Read when the clip has them.
    OPTIONAL_COLUMNS = ("keyframes.extra.command_near",)

    @classmethod
    def from_columns(cls, cols: dict[str, Any], header: dict[str, Any]) -> GTInput:
        """From cache columns (``COLUMNS``, optionally ``AGENT_COLUMNS`` and ``OPTIONAL_COLUMNS``, by their cache
        names) and the clip file's header; without the agent columns the clip has no boxes."""
        c = cols
        if "agents.frame_index" not in c:  # planning ground truth only
            c = {**c, "agents.frame_index": np.zeros(0, np.int32), "agents.track_id": arrow_strings([]),
                 "agents.category": arrow_strings([]), "agents.center_m": np.zeros((0, 3))}
        calib = c["calibration.ego_from_lidar"]
        return cls(clip_id=header["clip_id"], kf_timestamp_ns=c["keyframes.timestamp_ns"],
                   kf_token=c["keyframes.token"], kf_translation_m=c["keyframes.ego_translation_m"],
                   kf_rotation_wxyz=c["keyframes.ego_rotation_wxyz"], ego_timestamp_ns=c["ego.timestamp_ns"],
                   ego_translation_m=c["ego.translation_m"], ego_rotation_wxyz=c["ego.rotation_wxyz"],
                   ego_velocity_mps=c["ego.velocity_mps"], ego_acceleration_mps2=c["ego.acceleration_mps2"],
                   ego_yaw_rate_radps=c["ego.yaw_rate_radps"], ego_from_lidar=calib[0] if len(calib) else None,
                   agent_frame_index=c["agents.frame_index"], agent_track_id=c["agents.track_id"],
                   agent_category=c["agents.category"], agent_center_m=c["agents.center_m"],
                   source_command=c.get("keyframes.extra.command_near"))


def _require_len(field: str, column: Any, n: int) -> None:
    """A string column (numpy or Arrow) of length ``n``."""
    if len(column) != n:
        raise HipadInputError(f"expected {n} values, got {len(column)}", field=field)


@dataclass(frozen=True)
class GTBatch:
    """The ground truth of every keyframe of a batch of clips (clip after clip, keyframes in order): K rows.

    Points are in the frame of their keyframe (the configuration's ``effective_frame``: ego, x forward, y left;
    or LIDAR_TOP, x right, y forward), metres: positions, or per-step offsets with ``as_offsets``.
    """

    clip_id: pa.Array  # (K,) string
    frame_index: NDArray[np.int32]  # (K,) keyframe index within its clip
    token: Any  # (K,) source tokens (Arrow string array)
    timestamp_ns: I64  # (K,) int64 ns, the keyframes' own timestamps
    points_m: dict[str, F64]  # granularity name -> (K, n, 2) waypoints (0 where invalid; nearest offsets: -1)
    valid: dict[str, NDArray[np.bool_]]  # granularity name -> (K, n)
    style_label: I64  # (K,) index of the driving-style bin
    style_speed_mps: F64  # (K,) the style speed that chose the bin
    style_active: NDArray[np.bool_]  # (K, n_bins * n_temporal): bin-major, temporal granularities in order
    command: NDArray[np.str_]  # (K,) left / right / straight
    source_command: NDArray[np.int64]  # (K,) the source's own command (Bench2Drive RoadOption), -1 where none
    ego_speed_mps: F64  # (K,) planar speed; NaN before the clip's first pose
    ego_accel_mps2: F64  # (K,) longitudinal (along the keyframe's heading), signed
    ego_yaw_rate_radps: F64  # (K,)
    #: One row per box (M): ``clip_id``, ``frame_index``, ``token``, ``track_id``, ``category`` (M,);
    #: ``future_m`` (M, steps, 2) and ``valid`` (M, steps): the centre at +1/hz ... +steps/hz s; ``current_m``
    #: (M, 2): the centre now; both in the frame of the box's keyframe, metres (see ``gt.agent_futures``).
    agents: dict[str, Any]
