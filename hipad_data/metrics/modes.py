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
    """What ``hipad-eval --pred`` scores: the planning metrics, the detection metrics, the tracking metrics (any
    combination)."""

    PLANNING = "planning"
    DETECTION = "detection"
    TRACKING = "tracking"
    PDMS = "pdms"  # NAVSIM's PDM score of the plans (hipad_data.sim.pdm_eval; the CLI adds it to the report)
