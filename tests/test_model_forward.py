"""The network runs: tiny forward/backward over frames with the temporal bank, checkpoints, paper-b2d on CPU."""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("safetensors")

from model_batches import synthetic_batch  # noqa: E402

from hipad_data.errors import HipadInputError  # noqa: E402
from hipad_data.model.checkpoint import config_path, load_checkpoint, save_checkpoint  # noqa: E402
from hipad_data.model.config import get_config  # noqa: E402
from hipad_data.model.hipad import HipAD  # noqa: E402


def _loss(out: dict) -> torch.Tensor:
    # every layer's outputs, as the training losses sum over the six layers
    return sum(x.float().abs().mean() for v in out.values() if isinstance(v, list) for x in v)  # type: ignore[return-value]


def test_tiny_trains_over_two_frames_and_gradients_reach_every_trainable_tensor() -> None:
    cfg = get_config("tiny")
    torch.manual_seed(0)
    model = HipAD(cfg).train()
    out, mem = model(synthetic_batch(cfg, batch=2))
    assert mem.anchor.shape == (2, cfg.num_temp_det, 11) and not mem.feature.requires_grad
    out, mem = model(synthetic_batch(cfg, batch=2, t_s=0.5, first=False, seed=1), mem)
    _loss(out).backward()
    no_grad = [n for n, p in model.named_parameters() if p.requires_grad and p.grad is None]
    # not reached: only the depth head (no focal given)
    assert all(n.startswith("depth_branch") for n in no_grad), no_grad
    assert model.head.det_instance_bank.instance_feature.grad is None


def test_a_sequence_start_drops_the_cache() -> None:
    cfg = get_config("tiny")
    model = HipAD(cfg).eval()
    with torch.no_grad():
        a, mem = model(synthetic_batch(cfg))
        b, _ = model(synthetic_batch(cfg), mem)  # is_first again: same as no memory
    assert torch.equal(a["det_anchor"][-1], b["det_anchor"][-1])


def test_checkpoint_round_trip_and_errors(tmp_path) -> None:
    cfg = get_config("tiny")
    torch.manual_seed(1)
    model = HipAD(cfg).eval()
    path = tmp_path / "m.safetensors"
    save_checkpoint(model, path)
    back = load_checkpoint(path).eval()
    for (n, p), (_, q) in zip(model.state_dict().items(), back.state_dict().items(), strict=True):
        assert torch.equal(p, q), n
    doc = json.loads(config_path(path).read_text())
    doc["num_det"] = 201
    config_path(path).write_text(json.dumps(doc))
    with pytest.raises(HipadInputError, match=r"head\.det_instance_bank\.anchor: shape \(200, 11\) != \(201, 11\)"):
        load_checkpoint(path)
    pth = tmp_path / "hipad_stage2.pth"
    pth.write_bytes(b"\x80\x04")
    with pytest.raises(HipadInputError, match=r"pickle checkpoints are not loaded.*safetensors"):
        load_checkpoint(pth)
    config_path(path).unlink()
    with pytest.raises(HipadInputError, match="no model config"):
        load_checkpoint(path)


@pytest.mark.slow
def test_paper_b2d_forward_and_backward_on_cpu_at_batch_1() -> None:
    cfg = get_config("paper-b2d")
    torch.manual_seed(0)
    model = HipAD(cfg).train()
    out, _ = model(synthetic_batch(cfg))
    assert out["plan_anchor"][-1].shape == (1, 480, 12) and out["det_cls"][-1].shape == (1, 900, 9)
    _loss(out).backward()
    assert model.img_backbone.conv1.weight.grad is not None
    assert model.head.plan_instance_bank.anchor.grad is not None


def test_layer_one_prediction_is_the_refine_output_before_the_bank_update() -> None:
    # Official ``det_prediction.append(det_anchor)`` comes before ``instance_bank.update``: layer 1's det boxes are
    # its own refined anchors (paired with its classification), whatever the cache holds. Before the fix the head
    # stored the post-update rows (600 cached + 300 fresh) next to the pre-update classes.
    cfg = get_config("tiny")
    torch.manual_seed(0)
    model = HipAD(cfg).eval()
    with torch.no_grad():
        _, mem = model(synthetic_batch(cfg))
        nxt = synthetic_batch(cfg, t_s=0.5, first=False, seed=1)  # dt = the default interval: same velocity term
        with_mem, _ = model(nxt, mem)
        without, _ = model(nxt, None)
    assert torch.equal(with_mem["det_cls"][0], without["det_cls"][0])
    assert torch.equal(with_mem["det_anchor"][0], without["det_anchor"][0])
    assert not torch.equal(with_mem["det_anchor"][-1], without["det_anchor"][-1])  # the cache does act later
