"""The reference HiP-AD model as a closed-loop planner of ``hipad-sim run`` (``--planner hipad``): it sits above
both ``hipad_data.sim`` (the planner protocol, the camera inputs) and ``hipad_data.model`` (the network), which may
not import each other."""

from hipad_data.model_planner.plan_output import planner_output
from hipad_data.model_planner.planner import HipadModelPlanner, check_rig, load_model
from hipad_data.model_planner.route_inputs import command_one_hot, nuscenes_command, progress_time_ns

__all__ = ["HipadModelPlanner", "check_rig", "command_one_hot", "load_model", "nuscenes_command", "planner_output",
           "progress_time_ns"]
