"""Bench2Drive lane polygons from each lane's left and right lane lines (``tools/gen_hdmap.py`` stores every lane's
markings as its waypoints shifted -+0.5 lane width), the +-1.75-m fallback where a side has no line, and
gen_hdmap's own archive layout (``np.array(list(dict.items()))``, trigger volumes inside each road)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon

from hipad_data.converters.bench2drive.hd_map import lane_edges, read_hd_map


def _line(y: float, x0: float = 0.0, x1: float = 20.0, kind: str = "Broken", n: int = 21) -> dict:
    """A lane line in CARLA's left-handed frame (y flipped) from x0 to x1, n points, ``kind``."""
    return {"Points": [((float(x), -y, 0.0), (0.0, 0.0, 0.0), False) for x in np.linspace(x0, x1, n)],
            "Type": kind, "Color": "White", "Topology": []}


def _lanes(path: Path, doc: object) -> dict[str, Polygon]:
    np.savez(path, arr=np.array(doc, dtype=object))
    m = read_hd_map(path)
    return {str(m.element_id[i]): Polygon(m.points(i)[:, :2]) for i in range(len(m)) if m.kind[i] == "lane"}


def test_gen_hdmap_layout_lane_between_its_lines(tmp_path: Path) -> None:
    """Right-handed: Center at y = 0, left line at y = 1.5, right line at y = -1.6 -> a 3.1-m lane, 20 m long:
    area 62 m^2 (the +-1.75-m rule: 70). The road's trigger volume is read from inside the road."""
    tv = {"Points": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]], "Type": "TrafficLight",
          "ParentActor_Location": [0.0, 0.0, 0.0]}
    road = {-1: [_line(1.5), {**_line(0.0), "Type": "Center"}, _line(-1.6, kind="Solid")], "Trigger_Volumes": [tv]}
    np.savez(tmp_path / "Town01_HD_map.npz", arr=np.array(list({10: road}.items()), dtype=object))
    m = read_hd_map(tmp_path / "Town01_HD_map.npz")
    assert "traffic_light_trigger" in m.kind.tolist()
    lane = Polygon(m.points(int(np.nonzero(m.kind == "lane")[0][0]))[:, :2])
    assert lane.area == pytest.approx(62.0)
    assert lane.bounds == pytest.approx((0.0, -1.6, 20.0, 1.5))


def test_missing_side_falls_back_to_1_75(tmp_path: Path) -> None:
    """Only a left line at y = 1.2: the right side falls back to -1.75 -> 2.95 m x 20 m = 59 m^2; a Center line
    alone gives 3.5 x 20 = 70 m^2."""
    lanes = _lanes(tmp_path / "a.npz", {"10": {"-1": [{**_line(0.0), "Type": "Center"}, _line(1.2)],
                                               "-2": [{**_line(10.0), "Type": "Center"}]}})
    assert lanes["lane:road10_lane-1_0"].area == pytest.approx(59.0)
    assert lanes["lane:road10_lane-2_0"].area == pytest.approx(70.0)


def test_split_lines_and_other_pieces() -> None:
    """A left marking split where its type changes (two pieces) is used whole; side points of another Center
    piece of the same lane (farther than 0.25 m along the line) are ignored."""
    centre = np.stack([np.linspace(0, 20, 21), np.zeros(21)], -1)
    first = np.stack([np.linspace(0, 10, 11), np.full(11, 1.4)], -1)
    second = np.stack([np.linspace(11, 20, 10), np.full(10, 1.6)], -1)
    other = np.stack([np.linspace(30, 40, 11), np.full(11, 1.0)], -1)
    left, right, got = lane_edges(centre, [first, second, other])
    assert got[0].all() and not got[1].any()
    np.testing.assert_allclose(left[:, 1], [1.4] * 11 + [1.6] * 10)
    np.testing.assert_allclose(right[:, 1], -1.75)
