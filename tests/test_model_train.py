"""Training (issue 15): the schedule against mmcv's formulas, exact resume after a crash, stage 2 from stage 1,
the bad-input errors of ``hipad-model train``."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("safetensors")

from safetensors.torch import load_file  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from hipad_data.errors import HipadInputError  # noqa: E402
from hipad_data.model.config import get_config  # noqa: E402
from hipad_data.model.inputs import model_loader_config  # noqa: E402
from hipad_data.model.schedule import scheduled_lr  # noqa: E402
from hipad_data.model.train_config import TrainConfig, train_preset  # noqa: E402

runner = CliRunner()


def test_schedule_follows_mmcv_cosine_with_linear_warmup() -> None:
    base, total, warm, ratio, floor = 2e-4, 1000, 500, 1 / 3, 1e-3

    def lr(i: int) -> float:
        return scheduled_lr(base, i, total, warmup_iters=warm, warmup_ratio=ratio, min_lr_ratio=floor)

    assert lr(0) == pytest.approx(base / 3)  # warm-up starts at lr / 3 (cos(0) = 1)
    cos_250 = base * floor + 0.5 * base * (1 - floor) * (1 + math.cos(math.pi * 0.25))
    assert lr(250) == pytest.approx(cos_250 * (1 - 0.5 * (1 - ratio)))  # half-way through the warm-up
    assert lr(500) == pytest.approx(base * floor + 0.5 * base * (1 - floor))  # joins the cosine at half time
    assert lr(1000) == pytest.approx(base * floor)  # the floor, 1e-3 x lr
    no_warm = scheduled_lr(base, 0, total, warmup_iters=0, warmup_ratio=ratio, min_lr_ratio=floor)
    assert no_warm == pytest.approx(base)


def test_train_config_rejects_bad_fields() -> None:
    with pytest.raises(HipadInputError, match="stage"):
        TrainConfig(stage=3)
    with pytest.raises(HipadInputError, match="steps"):
        TrainConfig(steps=0)
    assert train_preset("tiny", steps=7, lr=None).steps == 7 and train_preset("paper-b2d").lr == 2e-4


@pytest.fixture(scope="module")
def image_cache(tmp_path_factory):  # type: ignore[no-untyped-def]
    from tests.loader_fixtures import nuscenes_with_images

    data, store = nuscenes_with_images(tmp_path_factory.mktemp("train"), n_scenes=1, samples=16, seed=3)
    return data, store.root


class Crash(Exception):
    pass


def test_resume_after_a_crash_equals_the_straight_run_tensor_for_tensor(image_cache, tmp_path) -> None:
    from hipad_data.model.trainer import train

    data, cache = image_cache
    tcfg = train_preset("tiny", steps=4, ckpt_every=2, log_every=1, batch_size=2)
    straight = train(get_config("tiny"), tcfg, cache, tmp_path / "a", image_root=str(data))

    def crash(step: int, _losses: dict[str, float]) -> None:
        if step == 2:
            raise Crash

    with pytest.raises(Crash):
        train(get_config("tiny"), tcfg, cache, tmp_path / "b", image_root=str(data), on_step=crash)
    resumed = train(get_config("tiny"), tcfg, cache, tmp_path / "b", image_root=str(data), resume=True)
    assert [c["loss"] for c in resumed.curve] == [c["loss"] for c in straight.curve[2:]]
    a, b = load_file(str(tmp_path / "a" / "model.safetensors")), load_file(str(tmp_path / "b" / "model.safetensors"))
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    log = [json.loads(line) for line in (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log] == [1, 2, 3, 4]  # one line per step, none repeated by the resume
    assert a != {} and not all(torch.equal(a[k], load_file(str(tmp_path / "a" / "checkpoints" / "step_000002" /
                                                                "model.safetensors"))[k]) for k in a)


def test_stage_two_starts_from_stage_one_non_strictly(image_cache, tmp_path) -> None:
    from hipad_data.model.trainer import train

    data, cache = image_cache
    logs: list[str] = []
    from hipad_data.model.anchors import compute_anchors, save_anchors

    anchors = tmp_path / "anchors.safetensors"
    save_anchors(anchors, compute_anchors(cache, None, get_config("tiny")), get_config("tiny"))
    train(get_config("tiny"), train_preset("tiny", steps=1, stage=1), cache, tmp_path / "s1", image_root=str(data),
          anchors=anchors)  # the full network's anchors: stage 1 takes the temp-2 Hz rows
    s1 = json.loads((tmp_path / "s1" / "model.json").read_text())
    assert [tuple(g) for g in s1["plan_groups"]] == [("temp_2hz", "align")]
    train(get_config("tiny"), train_preset("tiny", steps=1), cache, tmp_path / "s2", image_root=str(data),
          init=tmp_path / "s1" / "model.safetensors", log=logs.append)
    line = next(m for m in logs if m.startswith("initialised from"))
    # the new plan branches, the 10-group plan anchor and the motion modules are fresh and named
    for fresh in ("plan_refine.0.plan_reg_branch_spat_2m", "plan_instance_bank", "motion_refine.0"):
        assert fresh in line, line


def test_train_cli_bad_inputs_are_one_line_errors(image_cache, tmp_path) -> None:
    from hipad_data.cli.model_app import app
    from tests.loader_fixtures import bench2drive_cache

    _, b2d = bench2drive_cache(tmp_path / "b2d", n_frames=11, n_clips=1)
    res = runner.invoke(app, ["train", "--cache", str(b2d.root), "--out", str(tmp_path / "r"), "--config", "tiny-b2d",
                              "--steps", "1"])
    assert res.exit_code == 2 and "no camera images" in res.output and len(res.output.strip().splitlines()) == 1
    res = runner.invoke(app, ["train", "--cache", str(image_cache[1]), "--out", str(tmp_path / "r2"), "--resume"])
    assert res.exit_code == 2 and "nothing to resume" in res.output
    res = runner.invoke(app, ["train", "--cache", str(image_cache[1]), "--out", str(tmp_path / "r3"), "--stage", "3"])
    assert res.exit_code == 2 and "stage" in res.output


def test_loss_weight_overrides_reach_the_criterion(image_cache, tmp_path) -> None:
    from hipad_data.cli.model_app import app
    from hipad_data.model.losses import LossWeights

    tiny = {"det_cls": 16.0, "depth": 0.4}  # tiny's recipe; the paper's: 2.0, 0.2
    assert train_preset("tiny").loss_weights == tiny
    assert train_preset("paper-b2d").loss_weights == {} and (LossWeights().det_cls, LossWeights().depth) == (2.0, 0.2)
    assert train_preset("tiny", loss_weights={"det_cls": 3.0}).loss_weights == {**tiny, "det_cls": 3.0}
    with pytest.raises(HipadInputError, match="loss_weights"):
        TrainConfig(loss_weights={"det_cls": float("nan")})
    data, cache = image_cache
    # det_cls=0 and map_cls=0: the logged (weighted) terms are exactly 0, the others are not
    res = runner.invoke(app, ["train", "--cache", str(cache), "--out", str(tmp_path / "w"), "--steps", "1",
                              "--image-root", str(data), "--loss-weight", "det_cls=0", "--loss-weight", "map_cls=0"])
    assert res.exit_code == 0, res.output
    row = json.loads((tmp_path / "w" / "metrics.jsonl").read_text().splitlines()[-1])
    assert row["det_cls"] == 0.0 and row["map_cls"] == 0.0 and row["plan_reg"] > 0 and row["ego_status"] > 0
    saved = json.loads((tmp_path / "w" / "run.json").read_text())["train_config"]["loss_weights"]
    assert saved == {**tiny, "det_cls": 0.0, "map_cls": 0.0}  # merged into the preset
    # an unknown or malformed weight: one line, exit 2, no run folder
    for bad, said in (("det_reg_weights=1", "unknown loss weight 'det_reg_weights'"), ("det_cls", "NAME=WEIGHT")):
        res = runner.invoke(app, ["train", "--cache", str(cache), "--out", str(tmp_path / "bad"), "--steps", "1",
                                  "--loss-weight", bad])
        assert res.exit_code == 2 and said in res.output and len(res.output.strip().splitlines()) == 1, res.output
        assert not (tmp_path / "bad").exists()


def test_photometric_distortion_follows_the_recipe(image_cache, tmp_path, monkeypatch) -> None:
    import hipad_data.model.trainer as trainer_module
    from hipad_data.cli.model_app import app

    assert train_preset("tiny").photometric is False and train_preset("tiny-b2d").photometric is False
    assert train_preset("paper-nuscenes").photometric is True  # HiP-AD trains with it
    data, cache = image_cache
    seen: list[bool] = []
    dataset = trainer_module.ClipDataset

    def spy(*args, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(kwargs["config"].photometric)
        return dataset(*args, **kwargs)

    monkeypatch.setattr(trainer_module, "ClipDataset", spy)
    for flag, want in ((None, False), ("--photometric", True), ("--no-photometric", False)):
        out = tmp_path / f"run{len(seen)}"
        res = runner.invoke(app, ["train", "--cache", str(cache), "--out", str(out), "--steps", "1",
                                  "--image-root", str(data), *([flag] if flag else [])])
        assert res.exit_code == 0, res.output
        assert seen[-1] is want, flag
        assert json.loads((out / "run.json").read_text())["train_config"]["photometric"] is want
    # without augmentation there is no photometric distortion, whatever the field says
    assert model_loader_config(get_config("tiny"), train=False, photometric=True).photometric is False
    assert model_loader_config(get_config("tiny"), train=True).photometric is True


def test_a_gt_without_a_needed_granularity_is_named(image_cache, tmp_path) -> None:
    from hipad_data.model.trainer import check_gt_granularities

    sample = {"plan_temporal_2hz": 0, "plan_spatial_2m": 0}
    with pytest.raises(HipadInputError, match="temporal_5hz"):
        check_gt_granularities(sample, get_config("tiny"), tmp_path / "GT.parquet")
    check_gt_granularities(sample, get_config("paper-nuscenes"), None)  # temp 2 Hz + spat 2 m: enough


def test_memory_warmup_trains_the_first_steps_without_the_det_memory(image_cache, tmp_path, monkeypatch) -> None:
    from hipad_data.model.hipad import HipAD
    from hipad_data.model.trainer import train

    data, cache = image_cache
    seen: list[bool] = []
    forward = HipAD.forward

    def spy(self, batch, memory=None):  # type: ignore[no-untyped-def]
        seen.append(memory is not None)
        return forward(self, batch, memory)

    monkeypatch.setattr(HipAD, "forward", spy)
    tcfg = train_preset("tiny", steps=4, ckpt_every=0, log_every=0, batch_size=1, augment=False)
    train(get_config("tiny"), tcfg, cache, tmp_path / "a", image_root=str(data))
    assert seen == [False, True, True, True]  # the default (0): the memory is carried from the 2nd step on
    seen.clear()
    train(get_config("tiny"), replace(tcfg, memory_warmup_steps=2), cache, tmp_path / "b", image_root=str(data))
    assert seen == [False, False, True, True]  # steps 0, 1 single-frame; step 2 gets step 1's cache
    with pytest.raises(HipadInputError, match="memory_warmup_steps"):
        TrainConfig(memory_warmup_steps=-1)


def test_the_fused_adamw_makes_the_per_tensor_update() -> None:
    from hipad_data.model.hipad import HipAD
    from hipad_data.model.trainer import make_optimizer

    torch.manual_seed(0)
    tcfg = train_preset("tiny", steps=10)
    fused_model, loop_model = HipAD(get_config("tiny")), HipAD(get_config("tiny"))
    loop_model.load_state_dict(fused_model.state_dict())
    start = [q.detach().clone() for q in fused_model.parameters()]
    fused = make_optimizer(fused_model, tcfg)
    assert all(g.get("fused") for g in fused.param_groups)
    loop = torch.optim.AdamW([{k: v for k, v in g.items() if k != "params"} | {"params": list(lg["params"])}
                              for g, lg in zip(fused.param_groups, make_optimizer(loop_model, tcfg).param_groups,
                                               strict=True)], foreach=False)
    for g in loop.param_groups:
        g["fused"] = None
    for _ in range(3):
        for a, b in zip(fused_model.parameters(), loop_model.parameters(), strict=True):
            a.grad = torch.randn_like(a)
            b.grad = a.grad.clone()
        fused.step()
        loop.step()
    for a, b in zip(fused_model.parameters(), loop_model.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7)
    moved = [bool((a != b).any()) for a, b in zip(fused_model.parameters(), start, strict=True) if a.requires_grad]
    assert moved and all(moved)  # every trainable parameter moved
