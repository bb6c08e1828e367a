"""The protocol table (``PROTOCOLS``) against reference/planning-metrics.md, typed here by hand from that document.

Each row names the sentence of /work/shared/reference/planning-metrics.md it comes from. Where the document is
silent, the row says so and where the value comes from instead (the behaviour before the table existed, which the
end-to-end tests and the report snapshot pin).
"""

from __future__ import annotations

import json

import pytest

from hipad_data.errors import HipadInputError
from hipad_data.metrics.planning import PROTOCOLS, Protocol, ProtocolSpec, protocol_spec

# field -> (sparsedrive, stp3, uniad, bevplanner)
EXPECTED = {
    # SparseDrive: "polygon intersection (shapely semantics ...)"; UniAD / VAD: "0.5 m" grid; BEV-Planner "0.1 m grid"
    "raster_res_m": (None, 0.5, 0.5, 0.1),
    # every grid "[-50, 50] m" / "+-50 m"
    "raster_half_m": (50.0, 50.0, 50.0, 50.0),
    # SparseDrive: "Ego yaw along a trajectory ..."; UniAD "**not rotated**"; VAD "unrotated ego box";
    # BEV-Planner "rotated per step by the step displacement's heading (0 if |d| < 1 m)"
    "ego_yaw": ("trajectory", "none", "none", "step_displacement"),
    # "centre moved 0.5 m forward"; UniAD "shifted 0.5 m forward"; VAD "Same ... ego box"; BEV-Planner
    # "moved forward 0.5 + 0.985793 m"
    "ego_forward_shift_m": (0.5, 0.5, 0.5, 0.5 + 0.985793),
    # SparseDrive "every GT box of the same future frame"; VAD "from the current frame's agents ... moved along
    # their GT futures"; UniAD "GT occupancy ... of future frames"; BEV-Planner "future GT boxes"
    "obstacles": ("future_boxes", "current_agents", "future_boxes", "future_boxes"),
    # SparseDrive "all classes"; UniAD "vehicles only (car, bus, ...)"; BEV-Planner "car, truck, ..., bicycle"
    # (the same seven). VAD: the document is silent; the ten detection classes, as before the table existed.
    "classes": ("all", "detection", "vehicles", "vehicles"),
    # SparseDrive "only boxes with num_lidar_pts > 0"; the others name no point filter
    "lidar_points": ("nonzero", "any", "any", "any"),
    # SparseDrive "collision_pred[k] & ~collision_gt[k] (what is reported)"; UniAD "excluded as GT collisions";
    # VAD and BEV-Planner: the document is silent; VAD subtracts, BEV-Planner reports the raw rate, as before the
    # table existed (test_planning.py::test_gt_plans_on_the_cache pins both).
    "subtract_gt_collisions": (True, True, True, False),
    # UniAD "frames past the scene end are fully occupied"; the others take past-the-end steps as empty
    "past_end": ("no_obstacles", "no_obstacles", "fully_occupied", "no_obstacles"),
    # SparseDrive "A sample counts only if all 6 GT steps are valid"; VAD "samples only with 6 valid future steps";
    # UniAD "denominator = all samples"; BEV-Planner: silent, the stp3 rule as before the table existed
    "collision_samples": ("full_gt", "full_gt", "all", "full_gt"),
    # UniAD's L2 at step n counts each valid GT step; the others score the counted samples' steps
    "l2_mask": ("full_gt", "full_gt", "valid_steps", "full_gt"),
    # the aggregation table: "uniad (value at step n)", "stp3 = VAD = SparseDrive (mean of steps 1..n)",
    # "bevplanner (L2 mean of 1..n; collision = any in 1..n)"
    "l2_aggregation": ("mean_of_steps", "mean_of_steps", "at_step", "mean_of_steps"),
    "collision_aggregation": ("mean_of_steps", "mean_of_steps", "at_step", "any_of_steps"),
}
ORDER = (Protocol.SPARSEDRIVE, Protocol.STP3, Protocol.UNIAD, Protocol.BEVPLANNER)


@pytest.mark.parametrize("protocol", ORDER, ids=[p.value for p in ORDER])
def test_spec_matches_the_reference_document(protocol: Protocol) -> None:
    got = PROTOCOLS[protocol].to_report()
    want = {name: values[ORDER.index(protocol)] for name, values in EXPECTED.items()}
    assert got == want
    assert list(got) == [f for f in ProtocolSpec.__dataclass_fields__]  # report order = field order


def test_the_table_covers_every_protocol_and_every_field() -> None:
    assert set(PROTOCOLS) == set(Protocol)
    assert set(EXPECTED) == set(ProtocolSpec.__dataclass_fields__)
    json.dumps([s.to_report() for s in PROTOCOLS.values()])  # plain JSON values (the report's config)


def test_protocol_spec_lookup() -> None:
    assert protocol_spec("uniad") is PROTOCOLS[Protocol.UNIAD]
    with pytest.raises(HipadInputError) as e:
        protocol_spec("vad")
    assert e.value.field == "protocol"


def _spec(**changes: object) -> ProtocolSpec:
    fields = {f: getattr(PROTOCOLS[Protocol.UNIAD], f) for f in ProtocolSpec.__dataclass_fields__}
    return ProtocolSpec(**{**fields, **changes})  # type: ignore[arg-type]


@pytest.mark.parametrize(("changes", "field"), [
    ({"classes": "trucks"}, "protocol_spec.classes"),
    ({"raster_res_m": 0.0}, "protocol_spec.raster_res_m"),
    ({"raster_res_m": float("nan")}, "protocol_spec.raster_res_m"),
    ({"ego_forward_shift_m": "0.5"}, "protocol_spec.ego_forward_shift_m"),
    ({"subtract_gt_collisions": 1}, "protocol_spec.subtract_gt_collisions"),
    ({"raster_res_m": None}, "protocol_spec.ego_yaw"),  # the polygon test orients along the trajectory
    ({"ego_yaw": "trajectory"}, "protocol_spec.ego_yaw"),  # ... and the rasters do not
], ids=["bad-enum", "zero-res", "nan-res", "str-shift", "int-flag", "polygon-unrotated", "raster-trajectory"])
def test_bad_spec_names_the_field(changes: dict[str, object], field: str) -> None:
    with pytest.raises(HipadInputError) as e:
        _spec(**changes)
    assert e.value.field == field


def test_string_modes_become_enums() -> None:
    spec = _spec(classes="all", past_end="no_obstacles")
    assert spec.classes.value == "all" and spec.to_report()["past_end"] == "no_obstacles"
