"""The renderer factory of ``hipad-sim run --cameras render``: the synthetic camera renderer of the clip's source
(a :data:`~hipad_data.sim.cameras.RendererFactory`)."""

from __future__ import annotations

from hipad_data.clip import Clip
from hipad_data.sim.cameras import CameraRenderer


def renderer_for_clip(clip: Clip) -> CameraRenderer:
    """A Bench2Drive clip: :class:`~hipad_data.testing.bench2drive_render.B2DCameraRenderer`; any other: the
    synthetic nuScenes renderer (:mod:`hipad_data.testing.nuscenes.sim_render`). Each refuses, with one
    :class:`~hipad_data.errors.HipadInputError` line, a clip its generator did not write."""
    if clip.provenance.source == "bench2drive":
        from hipad_data.testing.bench2drive_render import renderer_for_clip as b2d

        return b2d(clip)
    from hipad_data.testing.nuscenes.sim_render import renderer_for_clip as nuscenes

    return nuscenes(clip)
