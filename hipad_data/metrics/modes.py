"""The open-loop evaluation modes, as str-Enums (Typer options take them directly; no numpy here, so that
``hipad-eval --help`` stays quick)."""

from __future__ import annotations

from hipad_data._enums import ModeEnum


class Protocol(ModeEnum):
    """The open-loop planning protocol (conventions of one published implementation); each one's conventions are
    ``hipad_data.metrics.planning.PROTOCOLS[protocol]``."""

    SPARSEDRIVE = "sparsedrive"
    STP3 = "stp3"
    UNIAD = "uniad"
    BEVPLANNER = "bevplanner"


class PredFrame(ModeEnum):
    """The frame of the predicted plans: the ego frame (x forward, y left) or nuScenes' LIDAR_TOP frame (x right,
    y forward), as UniAD / VAD / SparseDrive emit them."""

    EGO = "ego"
    LIDAR = "lidar"


class Heading(ModeEnum):
    """The ego box's heading along a plan under the sparsedrive protocol (see :func:`trajectory_yaw`).

    ``official``: SparseDrive's ``get_yaw``, its atan2(0, 0) quirk included. ``corrected``: a zero difference
    keeps the heading of the step before (forward at the first step)."""

    OFFICIAL = "official"
    CORRECTED = "corrected"


class OpenLoopMetric(ModeEnum):
    """What ``hipad-eval open-loop`` scores: planning, detection, tracking, vector-map mAP, motion forecasting,
    the PDM score (any combination)."""

    PLANNING = "planning"
    DETECTION = "detection"
    TRACKING = "tracking"
    PDMS = "pdms"  # NAVSIM's PDM score of the plans (hipad_data.sim.pdm_eval; the CLI adds it to the report)
    MAP = "map"
    MOTION = "motion"


class MapVariant(ModeEnum):
    """Which reference the vector-map mAP reproduces: ``maptr`` (MapTR / VAD / HiP-AD: 100 points, 2 m buffer
    gate, float32 AP) or ``sparsedrive`` (200 points, no gate, GT simplified at 0.2 m); see
    ``hipad_data.metrics.map.config``."""

    MAPTR = "maptr"
    SPARSEDRIVE = "sparsedrive"


class MotionProtocol(ModeEnum):
    """Which reference the motion metrics reproduce: ``sparsedrive`` (= UniAD), ``vip3d`` or ``vad``; see
    ``hipad_data.metrics.motion.config``."""

    SPARSEDRIVE = "sparsedrive"
    VIP3D = "vip3d"
    VAD = "vad"
