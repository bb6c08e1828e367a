"""One converter interface: every source exposes ``list_units`` and ``convert`` under those names, registered in a
plain dict that refuses a second entry under a taken name."""

from __future__ import annotations

import pytest

from hipad_data.converters import bench2drive, nuscenes
from hipad_data.converters.mcap import nuscenes2mcap, ros
from hipad_data.converters.registry import CONVERTERS, Source, converter, register
from hipad_data.errors import HipadInputError


def test_every_source_is_registered_with_its_own_functions() -> None:
    assert list(CONVERTERS) == ["nuscenes", "bench2drive", "mcap", "ros"]
    for name, module in (("nuscenes", nuscenes), ("bench2drive", bench2drive), ("mcap", nuscenes2mcap),
                         ("ros", ros)):
        assert CONVERTERS[name].list_units is module.list_units, name
        assert CONVERTERS[name].convert is module.convert, name
        assert converter(name) is CONVERTERS[name]


def test_register_refuses_a_taken_name() -> None:
    before = dict(CONVERTERS)
    other = Source(ros.list_units, ros.convert)
    with pytest.raises(ValueError, match="'nuscenes' is already registered"):
        register("nuscenes", other)
    assert CONVERTERS == before and CONVERTERS["nuscenes"].convert is nuscenes.convert


def test_register_adds_a_new_name(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("hipad_data.converters.registry.CONVERTERS", dict(CONVERTERS))
    from hipad_data.converters import registry

    src = Source(ros.list_units, ros.convert)
    registry.register("my-ros", src)
    assert registry.converter("my-ros") is src
    assert "my-ros" not in CONVERTERS  # the module's dict was a copy for this test


def test_an_unknown_name_is_a_one_line_input_error() -> None:
    with pytest.raises(HipadInputError) as e:
        converter("waymo")
    assert "no converter named 'waymo' (known: nuscenes, bench2drive, mcap, ros)" in str(e.value)
    assert "\n" not in str(e.value)
