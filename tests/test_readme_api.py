"""The README's "Python API" example runs as written (on a cache built here in place of ``demo-out/cache``), and
the lazy top-level API resolves every name it lists."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

import hipad_data
from hipad_data.cache.store import ClipStore

README = Path(__file__).resolve().parents[1] / "README.md"


def _api_example() -> str:
    text = README.read_text(encoding="utf-8")
    section = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 1
    return blocks[0]


def test_the_readme_example_runs(nuscenes_cache: ClipStore, capsys: pytest.CaptureFixture[str]) -> None:
    code = _api_example()
    assert '"demo-out/cache"' in code and "assert" in code
    exec(compile(code.replace('"demo-out/cache"', repr(str(nuscenes_cache.root))), "README.md", "exec"), {})
    printed = capsys.readouterr().out.split()
    assert printed[1] == "6)" and printed[0] == printed[2] and printed[3] == "6)"  # (S, 6) (S, 6)


@pytest.mark.parametrize("package", ["hipad_data", "hipad_data.metrics", "hipad_data.converters"])
def test_every_exported_name_resolves(package: str) -> None:
    mod = __import__(package, fromlist=["_"])
    for name in mod.__all__:
        value = getattr(mod, name)
        assert value is not None, name
        assert name in dir(mod)
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        mod.no_such_name  # noqa: B018


def test_top_level_names_are_the_subpackages_objects() -> None:
    from hipad_data.metrics.detection import evaluate_detection
    from hipad_data.metrics.planning import PlanningMetric

    assert hipad_data.PlanningMetric is PlanningMetric and hipad_data.evaluate_detection is evaluate_detection


def test_import_is_lazy() -> None:
    code = ("import sys, hipad_data; "
            "print(sorted(m for m in sys.modules if m.startswith(('hipad_data.', 'numpy', 'pyarrow', 'pandas'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "['hipad_data._lazy', 'hipad_data.version']"
