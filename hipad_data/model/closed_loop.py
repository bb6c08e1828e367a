"""Closed-loop wrapper: HiP-AD's 10 round-robin det memories at 20 Hz, so that each memory steps 0.5 s (the
training interval), behind the planner protocol ``plan(observation) -> waypoints`` a simulator calls.

Frame ``t`` uses memory ``t mod 10`` (the official ``with_close_loop`` deep copies of every bank); the wrapper
computes that memory's ``ego_from_prev_ego`` from the observation's ``world_from_ego`` and its own previous pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import torch
from numpy.typing import NDArray

from hipad_data.model.banks import DetMemory
from hipad_data.model.decode import DecodedFrame, decode
from hipad_data.model.hipad import HipAD

#: Controller inputs (simulation.md §2.2): lateral from the spatial 2 m plan, longitudinal from the 5 Hz style plan.
LATERAL_PLAN = "spatial_2m"
LONGITUDINAL_PLAN = "style_5hz"


class Planner(Protocol):
    """What a closed-loop simulator calls once per tick."""

    def plan(self, observation: dict[str, Any]) -> dict[str, NDArray[np.float64]]:
        """``observation``: one frame with the loader's sample keys (no batch axis) plus ``world_from_ego``
        (4, 4). Returns granularity -> (T, 2) ego-frame waypoints (metres)."""
        ...


@dataclass
class _Slot:
    memory: DetMemory | None = None
    world_from_ego: NDArray[np.float64] | None = None
    timestamp_ns: int = 0


@dataclass
class RoundRobinPlanner:
    """``model`` run at ``rate_hz`` (20) with ``rate_hz * interval_s`` (10) independent det memories."""

    model: HipAD
    rate_hz: float = 20.0
    interval_s: float = 0.5
    tick: int = 0
    last: DecodedFrame | None = None
    slots: list[_Slot] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.model.eval()
        self.slots = [_Slot() for _ in range(round(self.rate_hz * self.interval_s))]

    def plan(self, observation: dict[str, Any]) -> dict[str, NDArray[np.float64]]:
        """One tick: see :class:`Planner`. ``observation`` needs ``images``, ``image_from_ego``, ``command``,
        ``timestamp_ns``, ``world_from_ego`` (and ``target_point`` for Bench2Drive)."""
        slot = self.slots[self.tick % len(self.slots)]
        self.tick += 1
        pose = np.asarray(observation["world_from_ego"], np.float64)
        first = slot.world_from_ego is None
        cur_from_prev = np.eye(4) if slot.world_from_ego is None else np.linalg.inv(pose) @ slot.world_from_ego
        t_ns = int(observation["timestamp_ns"])
        batch: dict[str, torch.Tensor] = {k: torch.as_tensor(np.asarray(observation[k]))[None].float()
                 for k in ("images", "image_from_ego", "command") if k in observation}
        batch["target_point"] = torch.as_tensor(np.asarray(observation.get("target_point", np.zeros(2))))[None].float()
        batch["timestamp_ns"] = torch.tensor([t_ns])
        batch["ego_from_prev_ego"] = torch.as_tensor(cur_from_prev)[None]
        batch["is_first"] = torch.tensor([first])
        with torch.no_grad():
            out, slot.memory = self.model(batch, slot.memory)
        slot.world_from_ego, slot.timestamp_ns = pose, t_ns
        self.last = decode(out, self.model.cfg)[0]
        return self.last.plans
