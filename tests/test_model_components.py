"""Exact components: the temporal det bank's projection and cache rules, the sine embedding, key points."""

from __future__ import annotations

import math

import pytest

torch = pytest.importorskip("torch")

from hipad_data.model.banks import DetInstanceBank, DetMemory, project_anchor  # noqa: E402
from hipad_data.model.keypoints import BoxKeyPoints, PolylineKeyPoints  # noqa: E402
from hipad_data.model.layers import sine_embedding  # noqa: E402


def se2(x: float, y: float, yaw: float) -> torch.Tensor:
    m = torch.eye(4, dtype=torch.float64)
    m[:2, :2] = torch.tensor([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]], dtype=torch.float64)
    m[0, 3], m[1, 3] = x, y
    return m


def box(x: float, y: float, z: float, yaw: float, vx: float = 0.0, vy: float = 0.0) -> torch.Tensor:
    return torch.tensor([x, y, z, math.log(4.0), math.log(2.0), math.log(1.5), math.sin(yaw), math.cos(yaw), vx, vy,
                         0.0], dtype=torch.float64)


def test_a_static_cached_box_lands_where_the_object_is_in_the_new_ego_frame() -> None:
    # world: the object at (20, 5) heading 0.3 rad; the ego drives from (0, 0, yaw 0) to (4, 1, yaw 0.2)
    world_from_prev, world_from_cur = se2(0, 0, 0), se2(4, 1, 0.2)
    cur_from_prev = torch.linalg.inv(world_from_cur) @ world_from_prev
    anchor = box(20, 5, 0.7, 0.3)[None, None]
    got = project_anchor(anchor, cur_from_prev[None], torch.tensor([0.5], dtype=torch.float64))[0, 0]
    c, s = math.cos(0.2), math.sin(0.2)
    ex, ey = c * (20 - 4) + s * (5 - 1), -s * (20 - 4) + c * (5 - 1)  # R^T (p - t), worked by hand
    assert torch.allclose(got[:3], torch.tensor([ex, ey, 0.7], dtype=torch.float64), atol=1e-12)
    assert math.isclose(math.atan2(float(got[6]), float(got[7])), 0.3 - 0.2, abs_tol=1e-12)
    assert torch.equal(got[3:6], anchor[0, 0, 3:6])


def test_a_moving_box_advances_by_v_dt_and_its_velocity_rotates() -> None:
    cur_from_prev = torch.linalg.inv(se2(0, 0, math.pi / 2))  # the ego turned left by 90 degrees in place
    anchor = box(10, 0, 0, 0, vx=2.0, vy=0.0)[None, None]
    got = project_anchor(anchor, cur_from_prev[None], torch.tensor([0.5], dtype=torch.float64))[0, 0]
    # 1 m further along x (prev frame) = (11, 0) prev -> (0, -11) in the turned frame; v (2, 0) -> (0, -2)
    assert torch.allclose(got[:2], torch.tensor([0.0, -11.0], dtype=torch.float64), atol=1e-12)
    assert torch.allclose(got[8:10], torch.tensor([0.0, -2.0], dtype=torch.float64), atol=1e-12)
    assert math.isclose(math.atan2(float(got[6]), float(got[7])), -math.pi / 2, abs_tol=1e-12)


def _bank() -> DetInstanceBank:
    return DetInstanceBank(num_anchor=5, embed_dims=4, num_temp=3, confidence_decay=0.6, max_time_interval_s=2.0,
                           default_time_interval_s=0.5)


def test_cache_decays_confidence_keeps_the_top_rows_and_zeroes_static_velocity() -> None:
    bank = _bank()
    feature = torch.arange(20.0).reshape(1, 5, 4)
    anchor = torch.zeros(1, 5, 11)
    anchor[..., 8] = 3.0
    # logits: row k's max logit; class 1 is static
    logit = torch.tensor([[[-3.0, 0.0], [0.0, -9.0], [2.0, -9.0], [-9.0, 1.0], [-9.0, -1.0]]])
    prev = DetMemory(torch.zeros(1, 3, 11), torch.zeros(1, 3, 4), torch.tensor([[0.99, 0.1, 0.1]]),
                     torch.tensor([[7, 8, 9]]), torch.tensor([0.0], dtype=torch.float64), torch.tensor(10))
    ids = torch.tensor([[7, 8, 9, -1, -1]])
    mem, all_ids = bank.cache(feature, anchor, logit, ids, prev, torch.tensor([0.5], dtype=torch.float64), [1],
                              prev.next_id)
    sig = torch.sigmoid(logit.max(-1).values[0])
    conf = torch.stack([torch.maximum(0.99 * 0.6 * torch.ones(()), sig[0]), torch.maximum(torch.tensor(0.06), sig[1]),
                        torch.maximum(torch.tensor(0.06), sig[2]), sig[3], sig[4]])
    order = conf.argsort(descending=True)[:3]
    assert torch.allclose(mem.confidence[0], conf[order])
    assert all_ids.tolist() == [[7, 8, 9, 10, 11]] and int(mem.next_id) == 12
    assert mem.instance_id[0].tolist() == [[7, 8, 9, 10, 11][i] for i in order.tolist()]
    static = logit[0].argmax(-1)[order] == 1
    assert torch.equal(mem.anchor[0, :, 8], torch.where(static, 0.0, 3.0))


def test_update_keeps_cached_rows_then_the_top_fresh_rows_where_the_time_mask_holds() -> None:
    bank = _bank()
    feature = torch.arange(20.0).reshape(1, 5, 4).repeat(2, 1, 1)
    anchor = torch.arange(55.0).reshape(1, 5, 11).repeat(2, 1, 1)
    cls = torch.tensor([[[0.0], [5.0], [1.0], [4.0], [2.0]]]).repeat(2, 1, 1)
    mem = DetMemory(torch.full((2, 3, 11), -1.0), torch.full((2, 3, 4), -2.0), torch.ones(2, 3),
                    torch.tensor([[1, 2, 3], [4, 5, 6]]), torch.zeros(2, dtype=torch.float64), torch.tensor(7))
    f, a, ids = bank.update(feature, anchor, cls, mem, mem.anchor, torch.tensor([True, False]))
    assert torch.equal(f[0, :3], mem.feature[0]) and torch.equal(f[0, 3:], feature[0, [1, 3]])
    assert torch.equal(a[0, 3:], anchor[0, [1, 3]]) and torch.equal(f[1], feature[1]) and torch.equal(a[1], anchor[1])
    assert ids.tolist() == [[1, 2, 3, -1, -1], [-1] * 5]


def test_stale_cache_is_masked_and_the_interval_defaults_to_half_a_second() -> None:
    bank = _bank()
    mem = DetMemory(torch.zeros(2, 3, 11), torch.zeros(2, 3, 4), torch.ones(2, 3), torch.zeros(2, 3, dtype=torch.long),
                    torch.tensor([0.0, 0.0], dtype=torch.float64), torch.tensor(0))
    now = torch.tensor([0.3, 2.5], dtype=torch.float64)
    _, _, mask, dt = bank.temporal(mem, now, torch.eye(4)[None].repeat(2, 1, 1))
    assert mask.tolist() == [True, False]
    assert dt.tolist() == pytest.approx([0.3, 0.5])


def test_sine_embedding_equals_its_formula() -> None:
    pos = torch.tensor([[3.25, -7.5], [0.0, 41.0]], dtype=torch.float64)
    got = sine_embedding(pos, 128)
    for r in range(2):
        for block, axis in enumerate((1, 0)):  # y part first, then x
            for i in range(128):
                arg = float(pos[r, axis]) * 2 * math.pi / 10000 ** (2 * (i // 2) / 128)
                expected = math.sin(arg) if i % 2 == 0 else math.cos(arg)
                assert math.isclose(float(got[r, block * 128 + i]), expected, abs_tol=1e-12)


def test_box_key_points_scale_rotate_and_translate() -> None:
    gen = BoxKeyPoints(4, ((0.45, 0.0, 0.0), (0.0, 0.0, 0.0)), 0)
    anchor = box(10, 5, 1, math.pi / 2)[None, None].float()
    pts = gen(anchor, torch.zeros(1, 1, 4))[0, 0]
    # 0.45 * 4 m along the heading (+y after the 90 degree turn)
    assert torch.allclose(pts, torch.tensor([[10.0, 5 + 1.8, 1.0], [10.0, 5.0, 1.0]]), atol=1e-5)


def test_polyline_key_points_offset_each_point_at_each_height() -> None:
    gen = PolylineKeyPoints(4, 2, (0.0, 0.5), 1, ground_z_m=-0.1)
    torch.nn.init.zeros_(gen.learnable_fc.weight)
    with torch.no_grad():
        gen.learnable_fc.bias.copy_(torch.tensor([1.0, 0, 0, 1, 0, 0, 0, 0]))
    pts = gen(torch.tensor([[[0.0, 0.0, 10.0, 0.0]]]), torch.zeros(1, 1, 4))[0, 0]
    assert torch.allclose(pts, torch.tensor([[1.0, 0, -0.1], [0, 1, 0.4], [10, 0, -0.1], [10, 0, 0.4]]))
