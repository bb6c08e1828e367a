"""``hipad-sim run``: one log-replay route per clip of a cache, written as Bench2Drive per-route result JSON
files, a merged ``results.json`` and ``<save_name>/metric_info.json`` - what ``hipad-eval --closed-loop`` reads.

Nothing partial is written: every file of a run goes to a temporary folder that is renamed into place at the end.
"""

from __future__ import annotations

import fnmatch
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hipad_data.cache.store import ClipStore
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.parallel import make_executor
from hipad_data.sim.cameras import load_renderer
from hipad_data.sim.log_replay import SimConfig, run_route
from hipad_data.sim.planners import load_planner
from hipad_data.sim.records import make_record, results_file


@dataclass(frozen=True)
class RunConfig:
    """planner: 'constant-velocity', 'expert' or 'module:Class'; planner_options: (name, value) keyword arguments
    of a 'module:Class' planner (``hipad-sim run --planner hipad`` passes the checkpoint this way); clips: fnmatch
    pattern on clip ids; sim.
    renderer: None (camera-based planners read the log's images, under the pose gate) or 'module:callable', a
    :data:`~hipad_data.sim.cameras.RendererFactory` that draws each clip's cameras at the simulated pose
    (``hipad-sim run --cameras render`` names the synthetic one); only planners with ``uses_cameras = True`` get
    one (a BEV planner runs as without it)."""

    planner: str = "expert"
    planner_options: tuple[tuple[str, str], ...] = ()
    clips: str = "*"
    sim: SimConfig = field(default_factory=SimConfig)
    renderer: str | None = None


def route_names(clip: Clip, index: int) -> tuple[str, str, str, str]:
    """(route_id, scenario_name, town, weather_id) of a clip (B2D folder 'Scenario_TownNN_RouteID_WeatherW')."""
    name = clip.provenance.scene_name or clip.clip_id
    parts = name.split("_")
    route = next((p[5:] for p in parts if p.startswith("Route") and p[5:].isdigit()), str(index))
    weather = next((p[7:] for p in parts if p.startswith("Weather")), "0")
    town = next((p for p in parts if p.startswith("Town")), clip.provenance.location or "Town00")
    scenario = clip.provenance.attributes.get("scenario", parts[0] if len(parts) > 1 else "LogReplay")
    return f"RouteScenario_{route}_rep0", f"{scenario}_1", town, weather


def run_one(clip: Clip, index: int, cfg: RunConfig) -> tuple[dict[str, Any], dict[str, Any]]:
    """(record, metric_info) of one clip."""
    planner = load_planner(cfg.planner, cfg.planner_options)
    uses_cameras = bool(getattr(planner, "uses_cameras", False))
    renderer = load_renderer(cfg.renderer, clip) if cfg.renderer and uses_cameras else None
    r = run_route(clip, planner, cfg.sim, renderer)
    rid, scen, town, weather = route_names(clip, index)
    return make_record(r.outcome, rid, scen, town, weather, index), r.metric_info


def _write_json(path: Path, doc: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1))


def run_cache(cache: str | Path, out: str | Path, cfg: RunConfig,
              progress: Callable[[int, int], None] | None = None, workers: int = 1) -> list[dict[str, Any]]:
    """Run every clip of ``cache`` matching ``cfg.clips`` (``workers`` processes); write ``out/results.json``,
    ``out/routes/<route>.json`` and ``out/metric/<save_name>/metric_info.json``. Returns the records in clip-id
    order."""
    store = ClipStore(cache)
    ids = [c for c in store.clip_ids() if fnmatch.fnmatch(c, cfg.clips)]
    if not ids:
        raise HipadInputError(f"no clip matches {cfg.clips!r}", file=str(cache), field="--clips")
    load_planner(cfg.planner, cfg.planner_options)  # fail early on a bad planner spec (or checkpoint)
    results: list[tuple[dict[str, Any], dict[str, Any]] | None] = [None] * len(ids)
    executor = make_executor("process", workers)
    try:
        items = [(str(cache), cid, i, cfg) for i, cid in enumerate(ids)]
        for done, (pos, res) in enumerate(executor.map_unordered(_run_item, items), start=1):
            results[pos] = res
            if progress:
                progress(done, len(ids))
    finally:
        executor.close()
    records = [r[0] for r in results if r is not None]
    write_results(out, records, [r[1] for r in results if r is not None])
    return records


def _run_item(item: tuple[str, str, int, RunConfig]) -> tuple[dict[str, Any], dict[str, Any]]:
    """One route in a worker process: (cache, clip id, index, config) -> (record, metric_info)."""
    cache, cid, i, cfg = item
    return run_one(ClipStore(cache).read(cid), i, cfg)


def write_results(out: str | Path, records: Sequence[dict[str, Any]], infos: Sequence[dict[str, Any]]) -> None:
    """Write the results folder atomically (a sibling temp folder renamed into place)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        for rec, info in zip(records, infos, strict=True):
            _write_json(tmp / "routes" / f"{rec['route_id']}.json", results_file([rec]))
            _write_json(tmp / "metric" / rec["save_name"] / "metric_info.json", info)
        _write_json(tmp / "results.json", results_file(records))
        if out.exists():
            old = out.with_name(f".{out.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
