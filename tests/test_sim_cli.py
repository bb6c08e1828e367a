"""``hipad-sim run`` end to end: a cache of synthetic route clips -> results folder -> ``hipad-eval --closed-loop``
unchanged; a planner that raises leaves nothing in the results folder."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from hipad_data.cache.store import ClipStore
from hipad_data.cli.eval_app import app as eval_app
from hipad_data.cli.sim_app import app as sim_app
from hipad_data.testing.sim_clips import make_sim_clip


def _cache(tmp_path: Path) -> Path:
    root = tmp_path / "cache"
    store = ClipStore(root, create=True)
    store.commit([store.write_clip(make_sim_clip(k, duration_s=12.0, index=i))
                  for i, k in enumerate(("straight", "curve"))])
    return root


def test_run_then_score_with_the_existing_scorer(tmp_path: Path) -> None:
    cache = _cache(tmp_path)
    out = tmp_path / "res"
    r = CliRunner().invoke(sim_app, ["run", "--cache", str(cache), "--out", str(out), "--planner", "expert",
                                     "--workers", "2"])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (out / "routes").iterdir()) == ["RouteScenario_900_rep0.json",
                                                                 "RouteScenario_901_rep0.json"]
    report = tmp_path / "report.json"
    r = CliRunner().invoke(eval_app, ["--closed-loop", str(out / "results.json"), "--metric-dir", str(out / "metric"),
                                      "--denominator", "2", "--out", str(report)])
    assert r.exit_code == 0, r.output
    cl = json.loads(report.read_text())["closed_loop"]
    assert cl["driving_score"] == 100.0 and cl["success_rate"] == 100.0 and cl["comfortness"] is not None


def test_planner_that_raises_writes_nothing(tmp_path: Path) -> None:
    cache = _cache(tmp_path)
    out = tmp_path / "res"
    r = CliRunner().invoke(sim_app, ["run", "--cache", str(cache), "--out", str(out), "--planner",
                                     "tests.test_sim_cli:Raising"])
    assert r.exit_code == 2
    lines = [x for x in r.output.strip().splitlines() if x.startswith("error")]  # the progress bar aside
    assert len(lines) == 1 and "SimClip0_straight" in lines[0] and "tick 0" in lines[0], r.output
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".res")]


class Raising:
    """A user planner that fails on its first call."""

    def reset(self) -> None:
        """Stateless."""

    def plan(self, obs: object) -> object:
        """Always raises."""
        raise RuntimeError("model exploded")


def test_fit_vehicle_cli_on_converted_bench2drive_clips(tmp_path: Path) -> None:
    from hipad_data.converters import bench2drive
    from hipad_data.testing.bench2drive import generate

    generate(tmp_path / "data", tmp_path / "maps", n_frames=30, seed=1, images=False, n_clips=1)
    store = ClipStore(tmp_path / "cache", create=True)
    units = bench2drive.list_units(tmp_path / "data", maps=tmp_path / "maps")
    store.commit([store.write_clip(bench2drive.convert(u)) for u in units])
    out = tmp_path / "fit.json"
    r = CliRunner().invoke(sim_app, ["fit-vehicle", "--cache", str(tmp_path / "cache"), "--out", str(out)])
    assert r.exit_code == 0, r.output
    doc = json.loads(out.read_text())
    assert set(doc) == {"params", "n_throttle", "n_brake", "n_steer", "rms_speed_mps"}
    assert doc["n_throttle"] > 0 and len(doc["params"]["throttle_coeffs"]) == 8


def test_help_lists_both_commands() -> None:
    r = CliRunner().invoke(sim_app, ["--help"])
    assert r.exit_code == 0 and "run" in r.output and "fit-vehicle" in r.output
