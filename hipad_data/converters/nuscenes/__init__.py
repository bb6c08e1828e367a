"""nuScenes (v1.0-mini / trainval / test) JSON tables -> clips, without nuscenes-devkit."""

from hipad_data.converters.nuscenes.scene_clip import box_velocity, convert
from hipad_data.converters.nuscenes.units import SceneUnit, list_units

__all__ = ["SceneUnit", "box_velocity", "convert", "list_units"]
