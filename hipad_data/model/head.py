"""The unified HiP-AD decoder head: query initialisation, six layers in the official op order, per-task
deformable aggregation and refinement, and the temporal det cache.

Query order det, map, plan, ego. Layer 1 is single-frame; layers 2..6 start with temp_gnn. After layer 1's refine
the det bank keeps 600 cached + 300 fresh queries; after the last layer it caches the top 600 (:class:`DetMemory`).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from hipad_data.model.banks import DetInstanceBank, DetMemory, EgoInstanceBank, MapInstanceBank, PlanInstanceBank
from hipad_data.model.config import ModelConfig
from hipad_data.model.decoder_layer import DecoderLayer
from hipad_data.model.deformable import DeformableAggregation
from hipad_data.model.encoders import (
    BoxEncoder,
    PointsEncoder,
    TargetPointEncoder,
    command_encoder,
    motion_mode_encoder,
)
from hipad_data.model.keypoints import BoxKeyPoints, PolylineKeyPoints
from hipad_data.model.layers import sine_embedding
from hipad_data.model.plan_refine import PlanRefine
from hipad_data.model.refine import DetRefine, EgoRefine, MapRefine, MotionRefine
from hipad_data.model.sampling import PackedMaps, pack_maps


def pool_kernel(cfg: ModelConfig) -> tuple[int, int]:
    """The front encoders' AvgPool kernel ``(int(H / 32 / 2), int(W / 32 / 2))``, at least 1."""
    h, w = cfg.image_hw
    return max(1, int(h / 32 / 2)), max(1, int(w / 32 / 2))


def default_motion_anchors(cfg: ModelConfig) -> torch.Tensor:
    """(C, M, T, 2) cumulative agent-frame mode trajectories at 2 Hz: straight and gently turning lines at
    class-independent speeds (stand-ins for the official k-means file, which is not shipped)."""
    t = torch.arange(1, cfg.motion_steps + 1) * 0.5
    speed = torch.linspace(0.0, 10.0, cfg.motion_modes)
    curve = torch.linspace(-0.1, 0.1, cfg.motion_modes)
    heading = curve[:, None] * t[None]
    xy = torch.stack((heading.cos(), heading.sin()), -1) * (speed[:, None, None] * 0.5)
    traj = xy.cumsum(dim=1)
    return traj[None].expand(len(cfg.det_classes), -1, -1, -1).clone()


class HipadHead(nn.Module):
    """The decoder head (official ``onedecoder_head``). See :meth:`forward`."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        e, g, lv, nc, layers = cfg.embed_dims, cfg.num_groups, cfg.num_levels, cfg.num_cams, cfg.num_decoder_layers
        kernel = pool_kernel(cfg)
        self.det_instance_bank = DetInstanceBank(cfg.num_det, e, cfg.num_temp_det, cfg.confidence_decay,
                                                 cfg.max_time_interval_s, cfg.default_time_interval_s)
        self.map_instance_bank = MapInstanceBank(cfg.num_map, cfg.map_points, e)
        self.ego_instance_bank = EgoInstanceBank(e, kernel, cfg.ego_size_lwh_m, cfg.ground_z_m)
        self.plan_instance_bank = PlanInstanceBank(cfg.num_plan, cfg.plan_steps, e, kernel)
        self.det_anchor_encoder = BoxEncoder(e)  # also the ego encoder (one module object, trap 10)
        self.map_anchor_encoder = PointsEncoder(cfg.map_points * 2, e)
        self.plan_anchor_encoder = PointsEncoder(cfg.plan_steps * 2, e)

        def dfa(kps: nn.Module, from_embed: bool) -> DeformableAggregation:
            return DeformableAggregation(kps, e, g, lv, nc, from_embed, cfg.dfa_weight_dropout, cfg.checkpoint_dfa)

        self.det_deformable = nn.ModuleList(
            dfa(BoxKeyPoints(e, cfg.det_fix_points, cfg.det_learn_points), True) for _ in range(layers))
        self.map_deformable = nn.ModuleList(
            dfa(PolylineKeyPoints(e, cfg.map_points, cfg.map_heights_m, cfg.map_learn_points, cfg.ground_z_m), False)
            for _ in range(layers))
        self.ego_deformable = nn.ModuleList(
            dfa(BoxKeyPoints(e, cfg.ego_fix_points, cfg.ego_learn_points), True) for _ in range(layers))
        self.plan_deformable = nn.ModuleList(
            dfa(PolylineKeyPoints(e, cfg.plan_steps, cfg.plan_heights_m, cfg.plan_learn_points, cfg.ground_z_m),
                False) for _ in range(layers))
        self.det_refine = nn.ModuleList(DetRefine(e, len(cfg.det_classes)) for _ in range(layers))
        self.map_refine = nn.ModuleList(MapRefine(e, cfg.map_points, len(cfg.map_classes)) for _ in range(layers))
        self.ego_refine = nn.ModuleList(EgoRefine(e) for _ in range(layers))
        self.plan_refine = nn.ModuleList(PlanRefine(e, cfg.plan_groups, cfg.num_plan_modes, cfg.plan_steps)
                                         for _ in range(layers))
        self.motion_refine = nn.ModuleList(MotionRefine(e, cfg.motion_steps) for _ in range(layers))
        self.motion_anchor = nn.Parameter(default_motion_anchors(cfg), requires_grad=False)
        self.motion_anchor_encoder = motion_mode_encoder(e)
        self.command_embed_encoder = command_encoder(cfg.num_commands, e)
        self.target_point_encoder = TargetPointEncoder(e) if cfg.use_target_point else None
        self.fc_before = nn.Linear(e, 2 * e, bias=False)
        self.fc_after = nn.Linear(2 * e, e, bias=False)
        self.layers = nn.ModuleList(DecoderLayer(e, g, cfg.attn_dropout, cfg.ffn_dims, temporal=i > 0)
                                    for i in range(layers))
        static = [cfg.det_classes.index(c) for c in cfg.static_classes if c in cfg.det_classes]
        self.static_class_indices = static

    def motion_queries(self, cls: torch.Tensor, det_anchor: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Each det's class mode anchors rotated by its (detached) yaw: the mode queries (B, N, M, E) and the
        anchors (B, N, M, T, 2), ego frame, cumulative metres relative to the box centre."""
        anchors = self.motion_anchor[cls.argmax(dim=-1)]  # (B, N, M, T, 2)
        box = det_anchor.detach()
        yaw = torch.atan2(box[..., 6], box[..., 7])
        c, s = yaw.cos()[..., None, None], yaw.sin()[..., None, None]
        rotated = torch.stack((c * anchors[..., 0] - s * anchors[..., 1], s * anchors[..., 0] + c * anchors[..., 1]),
                              dim=-1)
        query = self.motion_anchor_encoder(sine_embedding(rotated[..., -1, :], self.cfg.embed_dims // 2))
        return query, rotated

    def forward(self, feature_maps: list[torch.Tensor], meta: dict[str, torch.Tensor],
                memory: DetMemory | None) -> tuple[dict[str, Any], DetMemory]:
        """One frame.

        ``feature_maps``: [(B, Nc, E, H_l, W_l)] (camera 0 = front). ``meta``: ``image_from_ego`` (B, Nc, 4, 4),
        ``image_wh`` (B, Nc, 2) pixels, ``command`` (B, n_cmd) one-hot, ``target_point`` (B, 2) ego metres (when
        configured), ``timestamp_s`` (B,) float64 seconds, ``ego_from_prev_ego`` (B, 4, 4), ``is_first`` (B,)
        bool. ``memory``: the previous frame's det cache or None. A batch whose samples are all ``is_first``
        drops the cache (a sequence change; the official code has no such check, §11).

        Returns (outputs, memory). ``outputs`` holds per-layer lists: ``det_anchor`` (B, Nd, 11), ``det_cls``
        (B, Nd, C), ``det_quality`` (B, Nd, 2), ``map_anchor`` (B, Nm, 2 S), ``map_cls`` (B, Nm, Cm),
        ``motion_cls`` (B, Nd, M), ``motion_reg`` (B, Nd, M, T, 2) per-step offsets, ``ego_status`` (B, 1, 6),
        ``plan_anchor`` (B, G M, 2 T) cumulative, ``plan_score`` (B, G M); and ``instance_id`` (B, Nd)."""
        cfg = self.cfg
        front = feature_maps[-1][:, 0]
        b = front.shape[0]
        is_first = meta["is_first"].bool()
        if memory is not None and bool(is_first.all()):
            memory = None
        bank = self.det_instance_bank
        det_f, det_a = bank.initial(b)
        cached_f, cached_a, tmask, dt = bank.temporal(memory, meta["timestamp_s"], meta["ego_from_prev_ego"])
        tmask = tmask & ~is_first
        dt = dt.to(det_a.dtype)
        map_f, map_a = self.map_instance_bank.initial(b)
        ego_f, ego_a = self.ego_instance_bank(front)
        plan_f, plan_a = self.plan_instance_bank(front)
        extra = self.command_embed_encoder(meta["command"].to(front.dtype))
        if self.target_point_encoder is not None:
            extra = extra + self.target_point_encoder(meta["target_point"].to(front.dtype))
        box_enc = self.det_anchor_encoder
        emb = {"det": box_enc(det_a), "map": self.map_anchor_encoder(map_a), "plan": self.plan_anchor_encoder(plan_a),
               "ego": box_enc(ego_a)}
        temp_pos = box_enc(cached_a.to(det_a.dtype)) if cached_a is not None else None
        feats = {"det": det_f, "map": map_f, "plan": plan_f, "ego": ego_f}
        instance_id = torch.full(det_a.shape[:2], -1, dtype=torch.long, device=det_a.device)
        out: dict[str, Any] = {k: [] for k in ("det_anchor", "det_cls", "det_quality", "map_anchor", "map_cls",
                                               "motion_cls", "motion_reg", "ego_status", "plan_anchor",
                                               "plan_score")}
        maps: list[torch.Tensor] | PackedMaps = (pack_maps(feature_maps, cfg.num_groups) if cfg.dfa_impl == "bag"
                                                 else feature_maps)
        proj, wh = meta["image_from_ego"].to(front.dtype), meta["image_wh"].to(front.dtype)
        det_cls = det_a.new_zeros(0)
        for i, layer_module in enumerate(self.layers):
            layer: DecoderLayer = layer_module  # type: ignore[assignment]
            cached = cached_f.to(det_a.dtype) if cached_f is not None else None
            feats = layer.attend(feats, emb, cached, temp_pos, self.fc_before, self.fc_after)
            sampled = {
                "det": self.det_deformable[i](feats["det"], det_a, emb["det"], maps, proj, wh),
                "map": self.map_deformable[i](feats["map"], map_a, emb["map"], maps, proj, wh),
                "ego": self.ego_deformable[i](feats["ego"], ego_a, emb["ego"], maps, proj, wh),
                "plan": self.plan_deformable[i](feats["plan"], plan_a, emb["plan"], maps, proj, wh),
            }
            feats = layer.feed_forward(sampled)
            det_a, det_cls, det_q = self.det_refine[i](feats["det"], det_a, emb["det"], dt)
            det_pred = det_a  # the layer's prediction: the refined anchors BEFORE the bank update (official)
            motion_cls_source = det_cls
            if i == 0 and memory is not None and cached_a is not None:
                feats["det"], det_a, instance_id = bank.update(feats["det"], det_a, det_cls, memory, cached_a, tmask)
            emb["det"] = box_enc(det_a)
            if i >= 1 and temp_pos is not None:
                temp_pos = emb["det"][:, : bank.num_temp]
            map_a, map_cls = self.map_refine[i](feats["map"], map_a, emb["map"])
            emb["map"] = self.map_anchor_encoder(map_a)
            # Layer 1 quirk (§8.3): the pre-update class argmax picks the anchors of the post-update queries.
            mode_query, _ = self.motion_queries(motion_cls_source, det_a)
            motion_cls, motion_reg = self.motion_refine[i](feats["det"], emb["det"], mode_query)
            ego_status = self.ego_refine[i](feats["ego"], emb["ego"])
            plan_a, plan_score, feats["plan"] = self.plan_refine[i](feats["plan"], emb["plan"], plan_a, feats["ego"],
                                                                    emb["ego"], extra)
            emb["plan"] = self.plan_anchor_encoder(plan_a)
            for key, value in (("det_anchor", det_pred), ("det_cls", det_cls), ("det_quality", det_q),
                               ("map_anchor", map_a), ("map_cls", map_cls), ("motion_cls", motion_cls),
                               ("motion_reg", motion_reg), ("ego_status", ego_status), ("plan_anchor", plan_a),
                               ("plan_score", plan_score)):
                out[key].append(value)
        next_id = memory.next_id if memory is not None else torch.zeros((), dtype=torch.long, device=det_a.device)
        new_memory, ids = bank.cache(feats["det"], det_a, det_cls, instance_id, memory, meta["timestamp_s"],
                                     self.static_class_indices, next_id)
        out["instance_id"] = ids
        return out, new_memory
