"""nuScenes (v1.0-mini / trainval / test) JSON tables -> clips, without nuscenes-devkit."""

from hipad_data.converters.nuscenes.convert import box_velocity, convert_scene
from hipad_data.converters.nuscenes.units import SceneUnit, plan_units

__all__ = ["SceneUnit", "box_velocity", "convert_scene", "plan_units"]
