"""CARLA-free closed loop (issue 17; reference/simulation.md): NAVSIM's PDM score (:mod:`.pdm_score`, PDMS v1 and
EPDMS v2 with every sub-metric, vectorised over samples) and a Bench2Drive-style log-replay simulator
(:mod:`.log_replay`, :mod:`.run`) writing leaderboard records that ``hipad-eval --closed-loop`` reads unchanged.

One idea per module: ``bicycle`` / ``lqr`` (NAVSIM tracking), ``plan_resample``, ``pdm_map`` / ``pdm_scene`` /
``pdm_metrics`` / ``pdm_comfort`` / ``pdm_score``, ``pdm_clip`` / ``pdm_eval`` (scenes from clips, ``--metrics
pdms``), ``pid_controller`` (HiP-AD's PID), ``vehicle_model`` (``carla_mkz_fit``) / ``fit_vehicle``, ``route``,
``criteria``, ``records``, ``log_agents`` (log replay, IDM), ``planners``, ``metric_info``, ``log_replay``, ``run``.
"""

from hipad_data.sim.log_replay import SimConfig, run_route
from hipad_data.sim.pdm_score import PDMConfig, PDMResult
from hipad_data.sim.planners import ConstantVelocity, Expert, Observation, Planner, PlannerOutput

__all__ = ["ConstantVelocity", "Expert", "Observation", "PDMConfig", "PDMResult", "Planner", "PlannerOutput",
           "SimConfig", "run_route"]
