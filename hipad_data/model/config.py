"""Frozen configurations of the reference HiP-AD model: ``paper-b2d``, ``paper-nuscenes``, ``tiny`` and ``tiny-b2d``.

Every number is the released Bench2Drive stage-2 model's (``shared/reference/hipad-model.md``) unless the field says
otherwise. The model frame is the toolkit's ego frame (x forward, y left, z up, metres): the official lidar frame of
Bench2Drive (x right, y forward) is not used anywhere, so the anchors' forward heading is yaw 0 (sin 0, cos 1).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

#: The HiP-AD plan groups: (name, kind) with kind "temporal"/"spatial" (fused into the align query) or "speed".
B2D_PLAN_GROUPS: tuple[tuple[str, str], ...] = (
    ("temp_5hz", "align"), ("spat_2m", "align"), ("temp_2hz", "align"), ("spat_5m", "align"),
    ("speed_5hz", "speed"), ("speed_5hz", "speed"), ("speed_5hz", "speed"),
    ("speed_2hz", "speed"), ("speed_2hz", "speed"), ("speed_2hz", "speed"),
)
#: The toolkit's granularity names of the official plan group names.
GROUP_GRANULARITY = {"temp_5hz": "temporal_5hz", "spat_2m": "spatial_2m", "temp_2hz": "temporal_2hz",
                     "spat_5m": "spatial_5m", "speed_5hz": "style_5hz", "speed_2hz": "style_2hz"}

B2D_DET_CLASSES = ("car", "van", "truck", "bicycle", "traffic_sign", "traffic_cone", "traffic_light", "pedestrian",
                   "others")
NUSCENES_DET_CLASSES = ("car", "truck", "construction_vehicle", "bus", "trailer", "barrier", "motorcycle", "bicycle",
                        "pedestrian", "traffic_cone")
#: Bench2Drive class -> nuScenes submission name (None: not written to preds.json).
B2D_SUBMISSION_NAMES: dict[str, str | None] = {
    "car": "car", "van": "car", "truck": "truck", "bicycle": "bicycle", "traffic_sign": None,
    "traffic_cone": "traffic_cone", "traffic_light": None, "pedestrian": "pedestrian", "others": None}


@dataclass(frozen=True)
class ModelConfig:
    """One HiP-AD network. Image sizes in pixels, lengths in metres (ego frame), times in seconds.

    ``backbone_depths`` / ``backbone_width``: ResNet bottleneck stages (ResNet-50: (3, 4, 6, 3), 64); the stage
    outputs have ``4 * width * 2**i`` channels. ``embed_dims`` E (256) = ``num_groups`` (8) * channel group width.
    ``plan_groups``: the plan groups in the official order (name, "align" | "speed"); a name repeated over the speed
    bins shares one regression branch (the official ``setattr`` quirk, trap 3).
    """

    name: str
    image_hw: tuple[int, int] = (352, 640)
    num_cams: int = 6
    backbone_depths: tuple[int, ...] = (3, 4, 6, 3)
    backbone_width: int = 64
    embed_dims: int = 256
    num_groups: int = 8
    num_levels: int = 4
    num_decoder_layers: int = 6
    num_det: int = 900
    num_temp_det: int = 600
    num_map: int = 100
    num_plan_modes: int = 48
    plan_groups: tuple[tuple[str, str], ...] = B2D_PLAN_GROUPS
    plan_steps: int = 6
    det_classes: tuple[str, ...] = B2D_DET_CLASSES
    submission_names: dict[str, str | None] = field(default_factory=lambda: dict(B2D_SUBMISSION_NAMES))
    static_classes: tuple[str, ...] = ("traffic_sign", "traffic_cone", "traffic_light")
    map_classes: tuple[str, ...] = ("Broken", "Solid", "SolidSolid", "Center")
    map_points: int = 20
    motion_modes: int = 6
    motion_steps: int = 6
    num_commands: int = 6
    use_target_point: bool = True
    ego_size_lwh_m: tuple[float, float, float] = (4.89, 1.84, 1.49)
    ground_z_m: float = 0.0
    det_fix_points: tuple[tuple[float, float, float], ...] = (
        (0, 0, 0), (0.45, 0, 0), (-0.45, 0, 0), (0, 0.45, 0), (0, -0.45, 0), (0, 0, 0.45), (0, 0, -0.45))
    det_learn_points: int = 6
    ego_fix_points: tuple[tuple[float, float, float], ...] = ((0.45, 0, 0),)
    ego_learn_points: int = 12
    map_heights_m: tuple[float, ...] = (0.0, 0.5, -0.5, 1.0, -1.0)
    map_learn_points: int = 3
    plan_heights_m: tuple[float, ...] = (0.0, 0.5, -0.5, 1.0, -1.0)
    plan_learn_points: int = 3
    attn_dropout: float = 0.1
    dfa_weight_dropout: float = 0.15
    ffn_dims: int = 1024
    confidence_decay: float = 0.6
    max_time_interval_s: float = 2.0
    default_time_interval_s: float = 0.5
    num_det_out: int = 300
    num_map_out: int = 100
    collision_score_thresh: float = 0.15
    checkpoint_dfa: bool = True
    #: the DFA sum: "bag" (one ``embedding_bag`` over channels-last packed maps) or "grid" (``grid_sample`` per
    #: level); the same numbers (tests), "bag" several times faster on CPU
    dfa_impl: str = "bag"

    @property
    def num_plan(self) -> int:
        """Plan queries: groups x modes (480 on Bench2Drive)."""
        return len(self.plan_groups) * self.num_plan_modes

    @property
    def level_channels(self) -> tuple[int, ...]:
        """Backbone output channels of C2..C5."""
        return tuple(self.backbone_width * 4 * 2**i for i in range(len(self.backbone_depths)))

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (tuples as lists) that :func:`config_from_json` reads back."""
        return dataclasses.asdict(self)


def config_from_json(doc: dict[str, Any]) -> ModelConfig:
    """The :class:`ModelConfig` of a :meth:`ModelConfig.to_json` dict (lists back to tuples); unknown keys are an
    error (``ValueError`` naming the key)."""
    names = {f.name for f in dataclasses.fields(ModelConfig)}
    unknown = sorted(set(doc) - names)
    if unknown:
        raise ValueError(f"unknown model config field {unknown[0]!r}")

    def tup(v: Any) -> Any:
        return tuple(tup(x) for x in v) if isinstance(v, list) else v

    values: dict[str, Any] = {k: (v if isinstance(v, dict) else tup(v)) for k, v in doc.items()}
    return ModelConfig(**values)


PAPER_B2D = ModelConfig(name="paper-b2d")

#: The inferred nuScenes model (§13.2): two plan granularities without driving styles, 1 command x 48 modes.
PAPER_NUSCENES = ModelConfig(
    name="paper-nuscenes", image_hw=(256, 704), det_classes=NUSCENES_DET_CLASSES,
    submission_names={c: c for c in NUSCENES_DET_CLASSES}, static_classes=("barrier", "traffic_cone"),
    map_classes=("divider", "ped_crossing", "boundary"), motion_steps=12, num_commands=3, use_target_point=False,
    plan_groups=(("temp_2hz", "align"), ("spat_2m", "align")), ego_size_lwh_m=(4.08, 1.73, 1.56))

#: Trains on 2 CPU cores with the same code paths: small images, backbone, width, queries and layers. The
#: nuScenes flavour (its 10 detection classes, MapTR's 3 map classes, 3 commands, no target point, nuScenes ego
#: size, 12 motion steps at 2 Hz) with all 10 HiP-AD plan groups, so that it trains on nuScenes-format caches (the
#: model demo). Its deformable sum is the ``grid`` form without recomputation: the same numbers, faster than
#: ``bag`` at this size in training (0.18 vs 0.28 s CPU per step, batch 1). Learning fields chosen on one synthetic
#: training clip (``benchmarks/learn_one_clip.py``, 600 steps; BENCHMARKS.md "tiny on one clip"), never on a
#: validation split: 200 det queries (100 carried, 50 output; with 40 for ~20 objects the Hungarian matching
#: paired most queries with far objects), 3 decoder layers (2: too little refinement; 4: worse), and no DFA
#: weight dropout (the paper's 0.15 regularises a network that has not fitted yet). Against 40 queries, 2 layers,
#: dropout 0.15: det loss -80 % instead of -55 %, mAP on the clip 0.035 instead of 0.001, 1.3x the step time.
#: 20 map queries (20 output) for the clip's up to 12 polylines (10: map loss -72 %; 20: -81 %, with the recipe's
#: det classification weight, ``train_config.TINY_LOSS_WEIGHTS``).
TINY = ModelConfig(
    name="tiny", image_hw=(64, 128), backbone_depths=(1, 1, 1, 1), backbone_width=8, embed_dims=64, num_groups=4,
    num_decoder_layers=3, num_det=200, num_temp_det=100, num_map=20, num_plan_modes=4, ffn_dims=128,
    det_learn_points=2, ego_learn_points=2, map_points=8, map_heights_m=(0.0, 0.5), map_learn_points=1,
    plan_heights_m=(0.0, 0.5), plan_learn_points=1, num_det_out=50, num_map_out=20,
    det_classes=NUSCENES_DET_CLASSES, submission_names={c: c for c in NUSCENES_DET_CLASSES},
    static_classes=("barrier", "traffic_cone"), map_classes=("divider", "ped_crossing", "boundary"), num_commands=3,
    use_target_point=False, ego_size_lwh_m=(4.08, 1.73, 1.56), motion_steps=12, dfa_impl="grid", checkpoint_dfa=False,
    dfa_weight_dropout=0.0)

#: ``tiny`` in the Bench2Drive flavour (its 9 classes, 4 lane-line types, 6 commands, the target point).
TINY_B2D = dataclasses.replace(
    TINY, name="tiny-b2d", det_classes=B2D_DET_CLASSES, submission_names=dict(B2D_SUBMISSION_NAMES),
    static_classes=("traffic_sign", "traffic_cone", "traffic_light"),
    map_classes=("Broken", "Solid", "SolidSolid", "Center"), num_commands=6, use_target_point=True,
    ego_size_lwh_m=(4.89, 1.84, 1.49), motion_steps=6)

CONFIGS: dict[str, ModelConfig] = {c.name: c for c in (PAPER_B2D, PAPER_NUSCENES, TINY, TINY_B2D)}


def get_config(name: str) -> ModelConfig:
    """The named configuration (``paper-b2d``, ``paper-nuscenes``, ``tiny``, ``tiny-b2d``); ``ValueError`` otherwise."""
    if name not in CONFIGS:
        raise ValueError(f"unknown model config {name!r} (expected one of {', '.join(CONFIGS)})")
    return CONFIGS[name]
