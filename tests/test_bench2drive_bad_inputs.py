"""Bench2Drive frames with a field of the wrong type (``theta: "north"``, a string speed, a 2x2 ``world2ego``,
...): one line naming the frame file, the frame and the field, exit 2, no clip written."""

from __future__ import annotations

import gzip
import json
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from cli_checks import assert_one_error_line
from typer.testing import CliRunner

from hipad_data.cli.data_app import app

runner = CliRunner()


@pytest.fixture(scope="module")
def b2d_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from hipad_data.testing.bench2drive import generate

    root = tmp_path_factory.mktemp("b2d")
    generate(root, root / "maps", n_frames=12, n_clips=1, images=False)
    return root


def _set(key: str, value: object) -> Callable[[dict[str, object]], None]:
    return lambda frame: frame.__setitem__(key, value)


def _drop(key: str) -> Callable[[dict[str, object]], None]:
    return lambda frame: frame.__delitem__(key)


def _set_box(i: int, key: str, value: object) -> Callable[[dict[str, object]], None]:
    return lambda frame: frame["bounding_boxes"][i].__setitem__(key, value)  # type: ignore[index]


# (change to frame 00004, field named, words). Neighbouring fields of theta are read the same way.
B2D_CASES: dict[str, tuple[Callable[[dict[str, object]], None], str, str]] = {
    "theta-north": (_set("theta", "north"), "theta", "expected a number or null, got 'north'"),
    "theta-true": (_set("theta", True), "theta", "expected a number or null, got True"),
    "speed-string": (_set("speed", "fast"), "speed", "expected a number or null"),
    "acceleration-string": (_set("acceleration", "high"), "acceleration", "expected 3 numbers"),
    "angular-velocity-short": (_set("angular_velocity", [0.0]), "angular_velocity", "expected 3 numbers"),
    "command-word": (_set("command_near", "left"), "command_near", "expected an integer"),
    "command-fraction": (_set("command_far", 1.5), "command_far", "expected an integer"),
    "target-string": (_set("x_command_near", "east"), "x_command_near", "expected a number or null"),
    "throttle-string": (_set("throttle", "full"), "throttle", "expected a number or null"),
    "boxes-not-a-list": (_set("bounding_boxes", {"0": {}}), "bounding_boxes", "expected a list"),
    "ego-matrix-2x2": (_set_box(0, "world2ego", [[1, 0], [0, 1]]), "bounding_boxes[0].world2ego",
                       "expected a 4x4 matrix"),
    "box-speed-string": (_set_box(1, "speed", "slow"), "bounding_boxes[1].speed", "expected a number or null"),
    "box-points-string": (_set_box(1, "num_points", "many"), "bounding_boxes[1].num_points", "expected an integer"),
    "box-centre-infinite": (_set_box(1, "center", [1e400, 0.0, 0.0]), "bounding_boxes[1].center", "non-finite"),
    # Frames are read in bulk when every value is of its plain type: a bool (Python's bool is an int), a NaN in
    # a matrix or a missing field must still reach the field-by-field reader and its message.
    "theta-missing": (_drop("theta"), "theta", "missing field"),
    "command-bool": (_set("command_near", True), "command_near", "expected an integer, got True"),
    "brake-bool": (_set("brake", False), "brake", "expected a number or null, got False"),
    "ego-matrix-bool": (_set_box(0, "world2ego", [[True, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
                        "bounding_boxes[0].world2ego", "expected a 4x4 matrix of numbers"),
    "ego-matrix-nan": (_set_box(0, "world2ego", [[float("nan")] * 4] * 4), "bounding_boxes[0].world2ego",
                       "non-finite value"),
}


@pytest.mark.parametrize("case", list(B2D_CASES))
def test_bench2drive_bad_field(b2d_data: Path, tmp_path: Path, case: str) -> None:
    data = tmp_path / "data"
    shutil.copytree(b2d_data, data)
    clip = next(p for p in data.iterdir() if "_Town" in p.name)
    frame_file = clip / "anno" / "00004.json.gz"
    frame = json.loads(gzip.decompress(frame_file.read_bytes()))
    change, field, words = B2D_CASES[case]
    change(frame)
    frame_file.write_bytes(gzip.compress(json.dumps(frame).encode()))
    out = tmp_path / "cache"
    r = runner.invoke(app, ["convert", "bench2drive", "--root", str(data), "--maps", str(data / "maps"),
                                 "--out", str(out), "--executor", "serial"])
    assert_one_error_line(r, words, file=frame_file, record=f"{clip.name}/00004", field=field)
    assert not list(out.rglob("*.arrow")) and not [p for p in out.rglob("*") if ".tmp" in p.name]


@pytest.mark.parametrize("case", ["maps-folder-missing", "town-map-missing", "no-clip-matches"])
def test_bench2drive_selection_and_maps(b2d_data: Path, tmp_path: Path, case: str) -> None:
    """A wrong --maps used to convert silently without any map; a --clips glob matching nothing printed a line
    without the error: prefix."""
    clip = next(p for p in b2d_data.iterdir() if "_Town" in p.name)
    town = clip.name.split("_Town")[1].split("_")[0]
    args, file, field, words = {
        "maps-folder-missing": (["--maps", str(tmp_path / "maps")], tmp_path / "maps", "--maps", "no such folder"),
        "town-map-missing": (["--maps", str(tmp_path)], tmp_path / f"Town{town}_HD_map.npz", "--maps",
                             "leave out --maps"),
        "no-clip-matches": (["--clips", "Nothing*"], b2d_data, "--clips", "no clip folder"),
    }[case]
    out = tmp_path / "cache"
    r = runner.invoke(app, ["convert", "bench2drive", "--root", str(b2d_data), "--out", str(out), *args])
    assert_one_error_line(r, words, file=file, field=field)
    assert not out.exists()
