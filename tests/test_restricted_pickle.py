"""The Bench2Drive HD-map reader never executes a pickle's code."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from hipad_data.converters.bench2drive.restricted_pickle import UnsafePickleError, restricted_load_npz


class _Evil:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):  # type: ignore[no-untyped-def]
        return (os.system, (f"touch {self.marker}",))


def test_real_layout_map_loads(tmp_path: Path) -> None:
    hd = {"1": {"-1": [{"Points": [((1.0, 2.0, 0.5), (0.0, 0.0, 90.0), False)], "Type": "Broken",
                        "Color": "White", "Topology": [("1", "-2")]}]},
          "Trigger_Volumes": [{"Points": np.zeros((4, 3)), "Type": "StopSign", "ParentActor_Location": (1, 2, 3)}]}
    np.savez(tmp_path / "Town01_HD_map.npz", arr=np.array(hd, dtype=object), plain=np.arange(6).reshape(2, 3))
    loaded = restricted_load_npz(tmp_path / "Town01_HD_map.npz")
    assert loaded["arr"].item()["1"]["-1"][0]["Type"] == "Broken"
    np.testing.assert_array_equal(loaded["plain"], np.arange(6).reshape(2, 3))
    np.testing.assert_array_equal(loaded["arr"].item()["Trigger_Volumes"][0]["Points"], np.zeros((4, 3)))


@pytest.mark.parametrize("payload", ["system", "class"])
def test_malicious_pickle_is_refused_without_running(tmp_path: Path, payload: str) -> None:
    marker = tmp_path / "pwned"
    evil = _Evil(marker) if payload == "system" else _Evil  # a call, or an arbitrary class
    np.savez(tmp_path / "evil.npz", arr=np.array([evil], dtype=object))
    with pytest.raises(UnsafePickleError, match="refused to unpickle"):
        restricted_load_npz(tmp_path / "evil.npz")
    assert not marker.exists()
    # np.load would have run it: the same file through allow_pickle=True creates the marker.
    if payload == "system":
        np.load(tmp_path / "evil.npz", allow_pickle=True)["arr"]
        assert marker.exists()


def test_not_an_npz(tmp_path: Path) -> None:
    (tmp_path / "x.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"not a readable \.npz"):
        restricted_load_npz(tmp_path / "x.npz")


def test_hd_map_to_map_elements(tmp_path: Path) -> None:
    from hipad_data.converters.bench2drive.hd_map import read_hd_map

    line = {"Points": [((0.0, 5.0, 0.0), (0, 0, 0), False), ((10.0, 5.0, 0.0), (0, 0, 0), True)], "Type": "Solid"}
    hd = {"7": {"-1": [line, {**line, "Type": "Center"}]},
          "Trigger_Volumes": [{"Points": np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0.0]]), "Type": "StopSign",
                               "ParentActor_Location": (0, 0, 0)}]}
    np.savez(tmp_path / "Town05_HD_map.npz", arr=np.array(hd, dtype=object))
    m = read_hd_map(tmp_path / "Town05_HD_map.npz")
    # schema 2 adds the lane polygon of the Center line and the drivable area; one in_junction point is no
    # intersection (a run needs two points)
    assert m.kind.tolist() == ["lane_line", "lane_line", "stop_sign_trigger", "lane", "drivable_area"]
    assert m.subtype.tolist() == ["Solid", "Center", "StopSign", "", ""]
    np.testing.assert_array_equal(m.points(0)[:, 1], [-5.0, -5.0])  # left-handed y flipped
    assert m.is_polygon.tolist() == [False, False, True, True, True]
