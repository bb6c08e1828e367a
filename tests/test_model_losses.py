"""HiP-AD losses (hipad_data.model.losses): elementwise losses and reductions against hand-worked values (mmdet
formulas: FocalLoss, GaussianFocalLoss, L1Loss, smooth-L1 ``LinesL1Loss``, ``weight_reduce_loss``), and the
``tiny`` network trained one step through them."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from model_batches import synthetic_batch  # noqa: E402

from hipad_data.model.config import TINY_B2D as TINY  # noqa: E402
from hipad_data.model.config import ModelConfig, get_config  # noqa: E402
from hipad_data.model.hipad import HipAD  # noqa: E402
from hipad_data.model.losses import (  # noqa: E402
    HipadLoss,
    LossWeights,
    gaussian_focal_loss,
    sigmoid_focal_loss,
    style_bins,
)
from hipad_data.model.matching import encode_gt_boxes  # noqa: E402

EPS32 = float(np.finfo(np.float32).eps)


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    """One intra-op thread: on the shared 2-core machine two threads thrash (the forward tests ran 5x slower)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
LN2 = math.log(2.0)


def _sig(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


def _focal(logit: float, t: int) -> float:
    """Sigmoid focal loss of one element, written out: alpha 0.25, gamma 2."""
    p = _sig(logit)
    return -0.25 * (1 - p) ** 2 * math.log(p) if t else -0.75 * p**2 * math.log(1 - p)


def test_sigmoid_focal_loss_by_hand() -> None:
    # logit 0 (p = 1/2): positive 0.25 * 1/4 * ln 2; negative 0.75 * 1/4 * ln 2. logit ln 3 (p = 3/4), negative:
    # 0.75 * (3/4)^2 * ln 4. Label 2 = background for C = 2: both targets 0.
    got = sigmoid_focal_loss(torch.tensor([[0.0, 0.0], [math.log(3.0), 0.0], [0.0, math.log(3.0)]],
                                          dtype=torch.float64), torch.tensor([0, 1, 2]))
    want = [[0.0625 * LN2, 0.1875 * LN2], [0.421875 * 2 * LN2, 0.0625 * LN2], [0.1875 * LN2, 0.421875 * 2 * LN2]]
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-12)


def test_gaussian_focal_loss_by_hand() -> None:
    got = gaussian_focal_loss(torch.tensor([0.5, 0.5, 0.2], dtype=torch.float64),
                              torch.tensor([1.0, 0.0, 0.5], dtype=torch.float64))
    # p 1/2, t 1: -ln(1/2) (1/2)^2; p 1/2, t 0: -ln(1/2) (1/2)^2 1; p 0.2, t 0.5: -ln(0.8) 0.04 0.5^4
    want = [0.25 * LN2, 0.25 * LN2, -math.log(0.8) * 0.04 * 0.0625]
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-9)


def test_style_bins_by_hand() -> None:
    # 5 Hz steps of 0.4 m: 2 m/s -> bin 1; 1.2 m -> 6 m/s -> bin 2; 0.01 m -> 0.05 m/s -> bin 0; 300 m -> 1500 m/s
    # is in no area -> the default bin 1; nothing valid -> speed 0 -> bin 0.
    steps = torch.tensor([0.4, 1.2, 0.01, 300.0, 1.0], dtype=torch.float64)
    pts = torch.zeros(5, 6, 2, dtype=torch.float64)
    pts[..., 0] = steps[:, None] * torch.arange(1, 7, dtype=torch.float64)
    valid = torch.ones(5, 6, dtype=torch.bool)
    valid[4] = False
    pts[4] = 0.0
    assert style_bins(pts, valid, 0.2).tolist() == [1, 2, 0, 1, 0]
    # 3 valid steps of 1 m then invalid (0): 3 m / (3 * 0.2 + 1e-4) s = 4.999 m/s -> bin 2
    p = torch.zeros(1, 6, 2, dtype=torch.float64)
    p[0, :3, 0] = torch.tensor([1.0, 2.0, 3.0])
    assert style_bins(p, torch.tensor([[True] * 3 + [False] * 3]), 0.2).tolist() == [2]


def _det_case() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Three queries, two GT: query 0 near GT 0 (car, confident), query 1 near GT 1 (traffic cone, max sigmoid
    below 0.05), query 2 far away."""
    gt = torch.tensor([[0.0, 0.0, 0.0, 4.0, 2.0, 1.5, 0.0, 1.0, 0.0],
                       [10.0, 5.0, 0.0, 1.0, 1.0, 1.0, 0.5, 0.0, 0.0]], dtype=torch.float64)
    labels = torch.tensor([0, 5])
    enc = encode_gt_boxes(gt)
    anchor = torch.zeros(1, 3, 11, dtype=torch.float64)
    anchor[0, :2, :10] = enc
    anchor[0, 0, :10] += torch.tensor([0.5, 0, 0, 0.1, 0, 0, 0, 0, 0.2, 0], dtype=torch.float64)
    anchor[0, 1, :10] += torch.tensor([0, 0.2, 0, 0, 0, 0, 0.3, 0, 0, 0], dtype=torch.float64)
    anchor[0, 2, :3] = torch.tensor([100.0, 0, 0])
    cls = torch.full((1, 3, 9), -5.0, dtype=torch.float64)
    cls[0, 0, 0] = 2.0
    cls[0, 1, 5] = -3.5  # sigmoid 0.029
    cls[0, 2] = -6.0
    quality = torch.zeros(1, 3, 2, dtype=torch.float64)
    quality[0, 0, 0] = 0.3
    return cls, anchor, quality, gt, labels


def test_det_reduction_num_pos_and_threshold_gating_by_hand() -> None:
    cls, anchor, quality, gt, labels = _det_case()
    loss = HipadLoss(TINY)
    terms, matches, num_pos = loss.det_layer(cls, anchor, quality, [gt], [labels])
    assert float(num_pos) == 2.0
    assert matches[0][0].tolist() == [0, 1] and matches[0][1].tolist() == [0, 1]
    targets = {(0, 0): 1, (1, 5): 1}
    cls_sum = sum(_focal(float(cls[0, q, c]), targets.get((q, c), 0)) for q in range(3) for c in range(9))
    assert float(terms["det_cls"]) == pytest.approx(2.0 * cls_sum / (2 + EPS32), rel=1e-9)
    # only query 0 is regressed: weights 2 (x) and 1 (log l, vx): (2 * 0.5 + 0.1 + 0.2) / 2 * 0.25
    assert float(terms["det_box"]) == pytest.approx(0.25 * 1.3 / (2 + EPS32), rel=1e-9)
    t = math.exp(-0.5)
    bce = -(t * math.log(_sig(0.3)) + (1 - t) * math.log(1 - _sig(0.3)))
    assert float(terms["det_centerness"]) == pytest.approx(bce / (2 + EPS32), rel=1e-9)
    assert float(terms["det_yawness"]) == pytest.approx(0.25 * LN2 / (2 + EPS32), rel=1e-9)
    # a lower threshold lets query 1 in: the cone weights (2, 2, 2, 1, 1, 1, 0, 0, 1, 1) x (2, 2, 2, 1, ...) give
    # y weight 4 and no yaw: + 4 * 0.2
    low, _, _ = HipadLoss(TINY, reg_score_threshold=0.01).det_layer(cls, anchor, quality, [gt], [labels])
    assert float(low["det_box"]) == pytest.approx(0.25 * (1.3 + 0.8) / (2 + EPS32), rel=1e-9)


def test_det_without_gt_divides_by_one() -> None:
    cls, anchor, quality, _, _ = _det_case()
    terms, matches, num_pos = HipadLoss(TINY).det_layer(cls, anchor, quality, [torch.zeros(0, 9)],
                                                        [torch.zeros(0, dtype=torch.long)])
    cls_sum = sum(_focal(float(cls[0, q, c]), 0) for q in range(3) for c in range(9))
    assert float(num_pos) == 1.0 and len(matches[0][0]) == 0
    assert float(terms["det_cls"]) == pytest.approx(2.0 * cls_sum / (1 + EPS32), rel=1e-9)
    assert float(terms["det_box"]) == 0.0


def test_map_line_loss_takes_the_best_permutation_by_hand() -> None:
    p = TINY.map_points
    gt = torch.zeros(1, p, 2, dtype=torch.float64)
    gt[0, :, 0] = torch.linspace(-10, 10, p, dtype=torch.float64)
    gt[0, :, 1] = 2.0
    pred = gt[0].flip(0).clone()
    pred[:, 0] += 0.3  # 0.3 m in x: 0.3 / 60.00001 = 0.005 < beta -> 0.5 d^2 / 0.01 per x coordinate
    cls = torch.full((1, 2, 4), -5.0, dtype=torch.float64)
    cls[0, 0, 1] = 1.0
    points = torch.stack([pred.flatten(), torch.full((2 * p,), 25.0, dtype=torch.float64)])[None]
    terms, num_pos = HipadLoss(TINY).map_layer(cls, points, [gt], [torch.tensor([1])])
    d = 0.3 / (60.0 + 1e-5)
    assert float(num_pos) == 1.0
    assert float(terms["map_line"]) == pytest.approx(10.0 * p * 0.5 * d * d / 0.01 / (1 + EPS32) / p, rel=1e-9)
    cls_sum = sum(_focal(float(cls[0, q, c]), int(q == 0 and c == 1)) for q in range(2) for c in range(4))
    assert float(terms["map_cls"]) == pytest.approx(cls_sum / (1 + EPS32), rel=1e-9)


def test_motion_winner_take_all_by_hand() -> None:
    # one matched query (query 1 <-> GT 0), 2 modes, T = 2 predicted steps, S = 3 GT steps (first 2 used)
    reg = torch.zeros(1, 2, 2, 2, 2, dtype=torch.float64)
    reg[0, 1, 0] = torch.tensor([[1.0, 0.0], [1.0, 0.0]])  # cumulative (1, 0), (2, 0)
    reg[0, 1, 1] = torch.tensor([[0.0, 1.0], [0.0, 1.0]])  # cumulative (0, 1), (0, 2)
    cls = torch.tensor([[[0.0, 0.0], [0.5, -0.5]]], dtype=torch.float64)
    fut = torch.tensor([[[0.0, 1.5], [0.0, 5.0], [9.0, 9.0]]], dtype=torch.float64)
    ok = torch.tensor([[True, False, True]])
    matches = [(torch.tensor([1]), torch.tensor([0]))]
    terms = HipadLoss(TINY).motion_layer(cls, reg, matches, [fut], [ok])
    # mode 0: |(1, 0) - (0, 1.5)| = 1.803; mode 1: 0.5 -> winner 1; L1 on the valid step: |0 - 0| + |1 - 1.5|
    want_cls = _focal(0.5, 0) + _focal(-0.5, 1)
    assert float(terms["motion_cls"]) == pytest.approx(0.2 * want_cls / (1 + EPS32), rel=1e-9)
    assert float(terms["motion_reg"]) == pytest.approx(0.2 * 0.5 / (1 + EPS32), rel=1e-9)


def _plan_cfg() -> ModelConfig:
    return dataclasses.replace(TINY, plan_groups=(("temp_2hz", "align"), ("spat_2m", "align")), num_plan_modes=2)


def test_plan_reference_mode_from_spatial_2m_shared_by_every_align_group_by_hand() -> None:
    cfg = _plan_cfg()
    t = cfg.plan_steps
    gt_s = torch.zeros(1, t, 2, dtype=torch.float64)
    gt_s[0, :, 0] = torch.arange(1, t + 1) * 2.0
    gt_t = gt_s * 0.5
    traj = torch.zeros(1, 2, 2, t, 2, dtype=torch.float64)  # (B, group, mode, T, 2)
    traj[0, 1, 0] = gt_s[0] + 0.1  # spat_2m: mode 0 is best
    traj[0, 1, 1] = gt_s[0] + 1.0
    traj[0, 0, 0] = gt_t[0] + 2.0  # temp_2hz: mode 1 is closer to its own GT, yet mode 0 is the target
    traj[0, 0, 1] = gt_t[0]
    score = torch.tensor([[0.0, 1.0, 0.5, -0.5]], dtype=torch.float64)  # the same score layout (group, mode)
    valid = torch.ones(1, t, dtype=torch.bool)
    valid_t = valid.clone()
    valid_t[0, -2:] = False  # masked steps count in the mean
    batch = {"plan_spatial_2m": gt_s, "plan_spatial_2m_valid": valid, "plan_temporal_2hz": gt_t,
             "plan_temporal_2hz_valid": valid_t}
    terms = HipadLoss(cfg).plan_layer(traj.flatten(1, 2).flatten(2), score, batch)
    cls_mean = ((_focal(0.0, 1) + _focal(1.0, 0)) / 2 + (_focal(0.5, 1) + _focal(-0.5, 0)) / 2)
    assert float(terms["plan_cls"]) == pytest.approx(0.5 * cls_mean, rel=1e-9)
    reg_temp = 2.0 * 2 * (t - 2) / (t * 2)  # |2| in x and y on the t - 2 valid steps, mean over T x 2
    reg_spat = 0.1 * 2 * t / (t * 2)  # mode 0: 0.1 in x and y
    assert float(terms["plan_reg"]) == pytest.approx(reg_temp + reg_spat, rel=1e-9)
    assert "plan_style_cls" not in terms


def test_plan_style_bin_by_hand() -> None:
    cfg = dataclasses.replace(TINY, plan_groups=(("spat_2m", "align"),) + (("speed_5hz", "speed"),) * 3,
                              num_plan_modes=2)
    t = cfg.plan_steps
    gt = torch.zeros(1, t, 2, dtype=torch.float64)
    gt[0, :, 0] = torch.arange(1, t + 1) * 0.4  # 2 m/s at 5 Hz -> bin 1
    traj = torch.zeros(1, 4, 2, t, 2, dtype=torch.float64)
    traj[0, 0, 1] = gt[0]  # reference mode 1
    traj[0, 2, 1] = gt[0] + torch.tensor([0.0, 0.3], dtype=torch.float64)  # bin 1 at mode 1: 0.3 off in y
    traj[0, 2, 0] = 100.0  # other modes of the bin never read
    score = torch.zeros(1, 8, dtype=torch.float64)
    score[0, 3] = 0.7  # bin 1, mode 1 (group 2 -> index 2 * 2 + 1 = 5); group 1 mode 1 = index 3
    score[0, 5] = -0.2
    ok = torch.ones(1, t, dtype=torch.bool)
    batch = {"plan_spatial_2m": gt, "plan_spatial_2m_valid": ok, "plan_temporal_5hz": gt,
             "plan_temporal_5hz_valid": ok}
    terms = HipadLoss(cfg).plan_layer(traj.flatten(1, 2).flatten(2), score, batch)
    # bin scores at mode 1: (0.7, -0.2, 0); label 1
    want_cls = (_focal(0.7, 0) + _focal(-0.2, 1) + _focal(0.0, 0)) / 3
    assert float(terms["plan_style_cls"]) == pytest.approx(0.5 * want_cls, rel=1e-9)
    assert float(terms["plan_style_reg"]) == pytest.approx(0.3 * t / (t * 2), rel=1e-9)


def test_ego_status_and_depth_by_hand() -> None:
    loss = HipadLoss(TINY)
    batch = {"ego_status": torch.tensor([[1.0, 2.0, 3.0, 4.0]]),
             "ego_status_valid": torch.tensor([[True, True, False, True]])}
    status = torch.zeros(1, 1, 6)
    status[0, 0, 4:] = 9.0  # unsupervised entries
    assert float(loss.ego_layer(status, batch)) == pytest.approx((1 + 2 + 4) / 6)
    depth = [torch.full((1, 1, 2, 2), 70.0), torch.full((1, 1, 1, 2), 10.0), torch.full((1, 1, 1, 1), 5.0)]
    gt = {"gt_depth_s4": torch.tensor([[[[50.0, 0.0], [0.0, 55.0]]]]), "gt_depth_s8": torch.tensor([[[[12.0, 0.0]]]]),
          "gt_depth_s16": torch.zeros(1, 1, 1, 1)}
    # level 0: (10 + 5) / (2 * 3); level 1: 2 / (1 * 3); level 2: nothing valid -> 0 / 1
    assert float(loss.depth_loss(depth, gt)) == pytest.approx(0.2 * (15 / 6 + 2 / 3), rel=1e-6)


def _loader_like_batch(cfg: ModelConfig, batch: int = 2, depth: bool = True) -> dict:
    """A batch shaped like the collated loader batch (issue 13 keys, lists for the variable-length GT)."""
    g = torch.Generator().manual_seed(3)
    b = synthetic_batch(cfg, batch=batch)

    def boxes(n: int) -> torch.Tensor:
        x = torch.rand(n, 9, generator=g)
        x[:, :2] = x[:, :2] * 30 - 15
        x[:, 3:6] = x[:, 3:6] * 3 + 0.5
        x[:, 6] = x[:, 6] * 6 - 3
        return x

    counts = [4, 0, 2][:batch]
    b["gt_boxes"] = [boxes(n) for n in counts]
    b["gt_labels"] = [torch.randint(0, len(cfg.det_classes), (n,), generator=g) for n in counts]
    b["gt_agent_future"] = [torch.randn(n, 12, 2, generator=g).cumsum(1) for n in counts]
    b["gt_agent_future_valid"] = [torch.rand(n, 12, generator=g) > 0.3 for n in counts]
    b["gt_map_points"] = [torch.randn(3, cfg.map_points, 2, generator=g).cumsum(1) * 3 for _ in counts]
    b["gt_map_labels"] = [torch.randint(0, len(cfg.map_classes), (3,), generator=g) for _ in counts]
    for name in ("temporal_2hz", "temporal_5hz", "spatial_2m", "spatial_5m"):
        b[f"plan_{name}"] = torch.randn(batch, 6, 2, generator=g).abs().cumsum(1)
        b[f"plan_{name}_valid"] = torch.rand(batch, 6, generator=g) > 0.2
    b["style_label"] = torch.ones(batch, dtype=torch.long)
    b["ego_status"] = torch.randn(batch, 4, generator=g)
    b["ego_status_valid"] = torch.ones(batch, 4, dtype=torch.bool)
    if depth:
        h, w = cfg.image_hw
        b["focal_px"] = torch.full((batch, cfg.num_cams), w / 2)
        for s in (4, 8, 16):
            shape = (batch, cfg.num_cams, h // s, w // s)
            b[f"gt_depth_s{s}"] = torch.rand(shape, generator=g) * 40 * (torch.rand(shape, generator=g) > 0.7)
    return b


STAGE2_KEYS = {"det_cls", "det_box", "det_centerness", "det_yawness", "map_cls", "map_line", "motion_cls",
               "motion_reg", "plan_cls", "plan_reg", "plan_style_cls", "plan_style_reg", "ego_status", "depth",
               "loss", "num_pos_det", "num_pos_map"}


def test_tiny_forward_gives_finite_losses_and_gradients_reach_the_anchors() -> None:
    cfg = get_config("tiny")
    torch.manual_seed(0)
    model = HipAD(cfg).train()
    batch = _loader_like_batch(cfg)
    out, _ = model(batch)
    # let a few queries pass the 0.05 regression gate, so that every det / map term has a gradient path
    for i in range(cfg.num_decoder_layers):
        out["det_cls"][i] = out["det_cls"][i] + 3.0
        out["map_cls"][i] = out["map_cls"][i] + 3.0
    losses = HipadLoss(cfg)(out, batch)
    assert set(losses) == STAGE2_KEYS
    assert all(bool(torch.isfinite(v)) for v in losses.values())
    assert float(losses["num_pos_det"]) == 4.0 and float(losses["num_pos_map"]) == 6.0
    terms = [v.item() for k, v in losses.items() if k not in ("loss", "num_pos_det", "num_pos_map")]
    assert losses["loss"].item() == pytest.approx(sum(terms), rel=1e-6)
    assert all(v > 0 for v in terms)
    losses["loss"].backward()
    head = model.head
    for anchor in (head.det_instance_bank.anchor, head.map_instance_bank.anchor, head.plan_instance_bank.anchor):
        assert anchor.grad is not None and float(anchor.grad.abs().sum()) > 0
    assert model.depth_branch.depth_layers[0].weight.grad is not None


def test_stage1_zeroes_plan_and_ego_and_drops_motion_and_depth_needs_targets() -> None:
    cfg = dataclasses.replace(get_config("tiny"), plan_groups=(("temp_2hz", "align"),))
    torch.manual_seed(1)
    model = HipAD(cfg).train()
    batch = _loader_like_batch(cfg, depth=False)
    out, _ = model(batch)
    losses = HipadLoss(cfg, stage=1)(out, batch)
    assert set(losses) == {"det_cls", "det_box", "det_centerness", "det_yawness", "map_cls", "map_line",
                           "plan_cls", "plan_reg", "ego_status", "loss", "num_pos_det", "num_pos_map"}
    assert losses["plan_cls"].item() == 0.0 and losses["plan_reg"].item() == 0.0
    assert losses["ego_status"].item() == 0.0
    stage2 = HipadLoss(cfg, stage=2)(out, batch)
    assert stage2["plan_reg"].item() > 0 and stage2["ego_status"].item() > 0 and "motion_cls" in stage2
    assert LossWeights.for_stage(1).motion is False
    with pytest.raises(ValueError, match="stage"):
        LossWeights.for_stage(3)


def test_a_missing_granularity_is_named() -> None:
    cfg = _plan_cfg()
    batch = {"plan_temporal_2hz": torch.zeros(1, 6, 2), "plan_temporal_2hz_valid": torch.ones(1, 6, dtype=torch.bool)}
    with pytest.raises(KeyError, match="plan_spatial_2m"):
        HipadLoss(cfg).plan_layer(torch.zeros(1, 4, 12), torch.zeros(1, 4), batch)


def test_half_precision_outputs_are_cast_to_float32() -> None:
    cfg = _plan_cfg()
    g = torch.Generator().manual_seed(0)
    nl, nd, nm, p = 1, 6, 4, cfg.map_points
    gm, t = len(cfg.plan_groups) * cfg.num_plan_modes, cfg.plan_steps
    shapes = {"det_anchor": (1, nd, 11), "det_cls": (1, nd, 9), "det_quality": (1, nd, 2), "map_anchor": (1, nm, 2 * p),
              "map_cls": (1, nm, 4), "motion_cls": (1, nd, 6), "motion_reg": (1, nd, 6, 6, 2), "ego_status": (1, 1, 6),
              "plan_anchor": (1, gm, 2 * t), "plan_score": (1, gm)}
    out16 = {k: [(torch.randn(*s, generator=g) * 3).bfloat16() for _ in range(nl)] for k, s in shapes.items()}
    out32 = {k: [x.float() for x in v] for k, v in out16.items()}
    batch = _loader_like_batch(cfg, batch=1, depth=False)
    a, b = HipadLoss(cfg)(out16, batch), HipadLoss(cfg)(out32, batch)
    assert a["loss"].dtype == torch.float32 and a["loss"].item() == b["loss"].item()


@pytest.mark.parametrize("detach", [False, True], ids=["official-quirk", "corrected"])
def test_centerness_target_gradient_reaches_the_box_unless_detached(detach: bool) -> None:
    cls, anchor, quality, gt, labels = _det_case()
    anchor.requires_grad_()
    terms, _, _ = HipadLoss(TINY, detach_centerness_target=detach).det_layer(cls, anchor, quality, [gt], [labels])
    cns = terms["det_centerness"]
    grad = torch.autograd.grad(cns, anchor)[0] if cns.requires_grad else torch.zeros_like(anchor)
    # d/dx of BCE(q, exp(-|dx|)) through the target: -q * d target / dx = -0.3 * exp(-0.5) * (-1) at dx = 0.5
    want = 0.0 if detach else 0.3 * math.exp(-0.5) / (2 + EPS32)
    assert grad[0, 0, 0].item() == pytest.approx(want, rel=1e-9, abs=1e-15)
