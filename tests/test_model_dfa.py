"""Deformable aggregation against an independent per-point bilinear loop (float64), border rule included."""

from __future__ import annotations

import math

import pytest

torch = pytest.importorskip("torch")

from hipad_data.model.deformable import aggregate, project_points  # noqa: E402
from hipad_data.model.sampling import aggregate_packed, pack_maps  # noqa: E402


def loop_reference(maps: list, loc, weights):
    """The CUDA kernel's sum written per sample: skip loc outside (0, 1); bilinear at loc * size - 0.5 with
    neighbours outside the map as zero; times the group's weight; summed over cameras, levels, points."""
    b_n, nc, n, p, _ = loc.shape
    g = weights.shape[-1]
    e = maps[0].shape[2]
    out = torch.zeros(b_n, n, e, dtype=torch.float64)
    for b in range(b_n):
        for q in range(n):
            for c in range(nc):
                for lv, fmap in enumerate(maps):
                    h, w = fmap.shape[-2:]
                    for k in range(p):
                        x, y = float(loc[b, c, q, k, 0]), float(loc[b, c, q, k, 1])
                        if not (0 < x < 1 and 0 < y < 1):
                            continue
                        px, py = x * w - 0.5, y * h - 0.5
                        x0, y0 = math.floor(px), math.floor(py)
                        val = torch.zeros(e, dtype=torch.float64)
                        ax, ay = px - x0, py - y0
                        for xi, yi, tw in ((x0, y0, (1 - ax) * (1 - ay)), (x0 + 1, y0, ax * (1 - ay)),
                                           (x0, y0 + 1, (1 - ax) * ay), (x0 + 1, y0 + 1, ax * ay)):
                            if 0 <= xi < w and 0 <= yi < h:
                                val += tw * fmap[b, c, :, yi, xi]
                        for grp in range(g):
                            sl = slice(grp * e // g, (grp + 1) * e // g)
                            out[b, q, sl] += weights[b, q, c, lv, k, grp] * val[sl]
    return out


def _case(seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    b, nc, e, n, p, g = 2, 3, 8, 3, 6, 2
    sizes = [(5, 7), (3, 4)]
    maps = [torch.randn(b, nc, e, h, w, generator=gen, dtype=torch.float64) for h, w in sizes]
    loc = torch.rand(b, nc, n, p, 2, generator=gen, dtype=torch.float64) * 1.3 - 0.15
    # border cases on level 0 (W = 7): exactly 0 and 1 (dropped), a quarter pixel outside (dropped, although
    # grid_sample would give it weight), a quarter pixel inside (kept, partly reading the zero padding)
    loc[0, 0, 0, :4, 0] = torch.tensor([0.0, 1.0, -0.25 / 7, 0.25 / 7], dtype=torch.float64)
    loc[0, 0, 0, :4, 1] = 0.5
    loc[1, 2, 1, 0] = torch.tensor([0.5, 1.0 + 1e-9], dtype=torch.float64)
    weights = torch.rand(b, n, nc, len(sizes), p, g, generator=gen, dtype=torch.float64)
    return maps, loc, weights


@pytest.mark.parametrize("impl", ["grid_sample", "embedding_bag"])
def test_aggregation_equals_the_per_point_loop_reference(impl: str) -> None:
    maps, loc, weights = _case()
    expected = loop_reference(maps, loc, weights)
    got = aggregate(maps, loc, weights) if impl == "grid_sample" else aggregate_packed(pack_maps(maps, 2), loc, weights)
    assert torch.allclose(got, expected, atol=1e-9, rtol=0)


def test_a_sample_just_outside_the_border_contributes_nothing() -> None:
    maps, loc, weights = _case()
    only = torch.zeros_like(weights)
    only[0, 0, 0, 0, 2] = 1.0  # the sample a quarter pixel left of x = 0
    for got in (aggregate(maps, loc, only), aggregate_packed(pack_maps(maps, 2), loc, only)):
        assert float(got.abs().max()) == 0.0
    only = torch.zeros_like(weights)
    only[0, 0, 0, 0, 3] = 1.0  # a quarter pixel inside: reads 0.75 of pixel 0 (the rest is padding)
    got = aggregate(maps, loc, only)
    assert torch.allclose(got[0, 0], 0.75 * maps[0][0, 0, :, 2, 0], atol=1e-12)


def test_both_implementations_agree_with_gradients() -> None:
    maps, loc, weights = _case(3)
    maps = [m.requires_grad_() for m in maps]
    w1 = weights.clone().requires_grad_()
    aggregate(maps, loc, w1).sum().backward()
    g_maps = [m.grad.clone() for m in maps]
    for m in maps:
        m.grad = None
    w2 = weights.clone().requires_grad_()
    aggregate_packed(pack_maps(maps, 2), loc, w2).sum().backward()
    assert torch.allclose(w1.grad, w2.grad, atol=1e-9)
    for a, m in zip(g_maps, maps, strict=True):
        assert torch.allclose(a, m.grad, atol=1e-9)


def test_projection_divides_by_the_clamped_depth_and_the_image_size() -> None:
    proj = torch.eye(4, dtype=torch.float64)[None, None].clone()
    proj[0, 0, :3, :3] = torch.tensor([[100.0, 0, 50], [0, 100, 25], [0, 0, 1]], dtype=torch.float64)
    pts = torch.tensor([[[[1.0, 2.0, 4.0], [1.0, 1.0, -2.0]]]], dtype=torch.float64)
    wh = torch.tensor([[[100.0, 50.0]]], dtype=torch.float64)
    loc = project_points(pts, proj, wh)
    assert torch.allclose(loc[0, 0, 0, 0], torch.tensor([(100 * 1 + 50 * 4) / 4 / 100, (100 * 2 + 25 * 4) / 4 / 50],
                                                        dtype=torch.float64))
    assert float(loc[0, 0, 0, 1].abs().max()) >= 1e4  # behind the camera: depth clamped to 1e-5, far outside
