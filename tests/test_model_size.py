"""Size of the reference HiP-AD model: trainable parameters per §13.1 row and GMAC (§14 convention B)."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from hipad_data.model.config import get_config  # noqa: E402
from hipad_data.model.hipad import HipAD  # noqa: E402
from hipad_data.model.macs import config_macs, count_macs  # noqa: E402
from hipad_data.model.params import parameter_table, trainable_parameters  # noqa: E402

# §13.1 of shared/reference/hipad-model.md: trainable parameters per module (an independent skeleton's count).
B2D_ROWS = {
    "img_backbone": 23_508_032, "img_neck": 3_345_408, "depth_branch": 771, "det_instance_bank": 9_900,
    "map_instance_bank": 29_600, "ego_instance_bank": 1_180_672, "plan_instance_bank": 1_186_432,
    "det_anchor_encoder": 71_392, "map_anchor_encoder": 77_312, "plan_anchor_encoder": 70_144,
    "det_deformable": 1_484_844, "map_deformable": 16_544_016, "ego_deformable": 1_512_600,
    "plan_deformable": 5_534_136, "det_refine": 3_210_438, "map_refine": 2_448_888, "ego_refine": 798_756,
    "plan_refine": 11_216_748, "motion_refine": 1_605_198, "motion_anchor_encoder": 132_096,
    "command_embed_encoder": 133_888, "target_point_encoder": 197_888, "motion_anchor": 0,
    "fc_before+fc_after": 262_144, "layers.gnn": 7_882_752, "layers.temp_gnn": 7_884_800,
    "layers.inter_gnn": 1_579_008, "layers.norm": 6_144, "layers.ffn": 5_520_384,
}
# All parameters (frozen included) of the rows that hold frozen tensors.
B2D_ALL = {"det_instance_bank": 240_303, "ego_instance_bank": 1_180_683, "det_deformable": 1_484_970,
           "ego_deformable": 1_512_618, "motion_anchor": 648}


def test_paper_b2d_trainable_parameters_match_the_paper_and_every_row() -> None:
    model = HipAD(get_config("paper-b2d"))
    total = trainable_parameters(model)
    assert abs(total - 97.43e6) / 97.43e6 < 0.005
    assert abs(total - 97.4e6) / 97.4e6 < 0.005  # the paper's 97.4 M
    table = parameter_table(model)
    assert set(table) == set(B2D_ROWS)
    for row, expected in B2D_ROWS.items():
        got = table[row]["trainable"]
        assert abs(got - expected) <= 0.01 * max(expected, 1), (row, got, expected)
    for row, expected in B2D_ALL.items():
        assert table[row]["all"] == expected, row


def test_det_features_are_frozen_zeros_and_the_ego_encoder_is_the_det_encoder() -> None:
    head = HipAD(get_config("tiny")).head
    feat = head.det_instance_bank.instance_feature
    assert not feat.requires_grad and bool((feat == 0).all())
    assert not any(n.startswith("ego_anchor_encoder") for n, _ in head.named_parameters())


def test_paper_nuscenes_trainable_parameters() -> None:
    total = trainable_parameters(HipAD(get_config("paper-nuscenes")))
    assert abs(total - 90.0e6) / 90.0e6 < 0.005


def _meta_gmac(name: str) -> float:
    return sum(config_macs(get_config(name)).values()) / 1e9


@pytest.mark.parametrize(("name", "paper_gmac"), [("paper-b2d", 256.9), ("paper-nuscenes", 202.9)],
                         ids=["b2d-640x352", "nuscenes-704x256"])
def test_gmac_convention_b_matches_the_paper(name: str, paper_gmac: float) -> None:
    # Shapes only: the network runs on the meta device, so the count costs seconds, not a CPU forward.
    gmac = _meta_gmac(name)
    assert abs(gmac - paper_gmac) / paper_gmac < 0.02, gmac


def test_mac_counter_counts_a_linear_and_a_conv_exactly() -> None:
    model = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3, padding=1, bias=False), torch.nn.Flatten(),
                                torch.nn.Linear(4 * 5 * 5, 7))
    macs = count_macs(model, lambda: model(torch.zeros(2, 3, 5, 5)))
    assert sum(macs.values()) == 2 * 4 * 5 * 5 * 3 * 9 + 2 * 100 * 7
