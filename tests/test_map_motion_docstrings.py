"""Every public definition of the map / motion modules has a docstring (shapes, frames, units live there)."""

from __future__ import annotations

import importlib
import inspect

import pytest

MODULES = ["hipad_data.metrics.map.config", "hipad_data.metrics.map.evaluate", "hipad_data.metrics.map.ground_truth",
           "hipad_data.metrics.map.polylines", "hipad_data.metrics.map.resample", "hipad_data.metrics.map.result",
           "hipad_data.metrics.motion.config", "hipad_data.metrics.motion.data", "hipad_data.metrics.motion.evaluate",
           "hipad_data.metrics.motion.result", "hipad_data.metrics.prediction_extras",
           "hipad_data.metrics.open_loop_perception", "hipad_data.metrics.baseline_perception",
           "hipad_data.cli.perception_tables"]


@pytest.mark.parametrize("name", MODULES)
def test_public_definitions_have_docstrings(name: str) -> None:
    mod = importlib.import_module(name)
    assert mod.__doc__, name
    missing = []
    for attr, obj in vars(mod).items():
        if attr.startswith("_") or getattr(obj, "__module__", None) != name:
            continue
        if inspect.isfunction(obj) or inspect.isclass(obj):
            if not inspect.getdoc(obj):
                missing.append(attr)
            if inspect.isclass(obj):
                missing += [f"{attr}.{m}" for m, f in vars(obj).items() if not m.startswith("_") and
                            (inspect.isfunction(f) or isinstance(f, staticmethod | property)) and
                            not inspect.getdoc(f if not isinstance(f, staticmethod) else f.__func__)]
    assert missing == [], missing
