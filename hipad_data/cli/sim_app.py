"""``hipad-sim``: CARLA-free closed loop - ``run`` (log replay writing leaderboard records) and ``fit-vehicle``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import typer

from hipad_data.cli.common import handle_errors

app = typer.Typer(help="CARLA-free closed loop: log-replay routes on converted clips (Bench2Drive-style records "
                       "that `hipad-eval --closed-loop` scores) and the vehicle-model fit.", no_args_is_help=True)


#: ``--cameras``: None (the logged images) or the renderer factory (``module:callable``) that draws them.
RENDERERS: dict[str, str | None] = {"log": None,
                                    "render": "hipad_data.testing.synthetic_cameras:renderer_for_clip"}


#: ``--planner hipad``: the reference model's planner class (``hipad_data.model_planner``).
HIPAD_PLANNER = "hipad_data.model_planner:HipadModelPlanner"


def planner_spec(planner: str, checkpoint: Path | None, image_root: str) -> tuple[str, tuple[tuple[str, str], ...]]:
    """(RunConfig.planner, RunConfig.planner_options) of the ``--planner`` / ``--checkpoint`` / ``--image-root``
    options; ``--planner hipad`` needs a checkpoint, which no other planner takes."""
    from hipad_data.errors import HipadInputError

    if planner != "hipad":
        if checkpoint is not None:
            raise HipadInputError(f"only --planner hipad reads a checkpoint (got --planner {planner})",
                                  field="--checkpoint")
        return planner, ()
    if checkpoint is None:
        raise HipadInputError("--planner hipad needs --checkpoint model.safetensors", field="--checkpoint")
    options = (("checkpoint", str(checkpoint)),) + ((("image_root", image_root),) if image_root else ())
    return HIPAD_PLANNER, options


@app.command("run")
@handle_errors
def run_cmd(cache: Path = typer.Option(..., "--cache", help="clip cache folder"),
            out: Path = typer.Option(..., "--out", help="results folder (results.json, routes/, metric/)"),
            planner: str = typer.Option(
                "expert", "--planner", help="constant-velocity | expert | hipad (the reference HiP-AD model of "
                "--checkpoint; camera-based) | module:Class"),
            checkpoint: Path | None = typer.Option(
                None, "--checkpoint", help="with --planner hipad: the model.safetensors (its model.json beside it) "
                "that hipad-model train writes"),
            image_root: str = typer.Option(
                "", "--image-root", help="with --planner hipad --cameras log: the folder the cache's relative image "
                "paths start from (the source data root)"),
            agents: str = typer.Option("log", "--agents", help="log (non-reactive replay) | idm"),
            clips: str = typer.Option("*", "--clips", help="glob on clip ids"),
            workers: int = typer.Option(1, "--workers", help="worker processes (one route each at a time)"),
            cameras: str = typer.Option(
                "log", "--cameras", help="camera-based planners (uses_cameras = True): log (the logged images; the "
                "run stops at the 2 m / 15 deg pose gate) | render (the six cameras re-drawn at the simulated pose "
                "each tick by the synthetic renderer; synthetic nuScenes and Bench2Drive clips only; no gate)"),
            camera_hz: float = typer.Option(
                0.0, "--camera-hz", help="with --cameras render: re-draw at this rate (e.g. 12, the nuScenes camera "
                "rate; the images are held in between) instead of every 20 Hz tick (0, the default)"),
            speed_limit_kmh: float | None = typer.Option(
                None, "--speed-limit-kmh", help="road speed limit (km/h) of the route timeout (300 s + metres "
                "advanced / 10 percent of it); default 30, CARLA's (the cache has no speed limits)"),
            max_ticks: int | None = typer.Option(
                None, "--max-ticks", help="stop a route with TickRuntime after this many 20 Hz ticks; "
                "default 4000 = 200 s, the leaderboard's")) -> None:
    """One 20 Hz log-replay route per clip (the logged ego path is the route). Scores are "log-replay DS / SR",
    not comparable with CARLA's."""
    from rich.progress import Progress

    from hipad_data.errors import HipadInputError
    from hipad_data.sim.log_replay import SimConfig
    from hipad_data.sim.run import RunConfig, run_cache

    if cameras not in RENDERERS:
        raise HipadInputError(f"unknown camera mode {cameras!r} ({' or '.join(RENDERERS)})", field="--cameras")
    if not camera_hz >= 0:
        raise HipadInputError(f"must be >= 0, got {camera_hz}", field="--camera-hz")
    if speed_limit_kmh is not None and not (speed_limit_kmh > 0 and math.isfinite(speed_limit_kmh)):
        raise HipadInputError(f"must be a positive speed in km/h, got {speed_limit_kmh}", field="--speed-limit-kmh")
    if max_ticks is not None and max_ticks < 1:
        raise HipadInputError(f"must be >= 1, got {max_ticks}", field="--max-ticks")
    spec, options = planner_spec(planner, checkpoint, image_root)
    limits: dict[str, float | int] = {k: v for k, v in (("speed_limit_kmh", speed_limit_kmh),
                                                         ("max_ticks", max_ticks)) if v is not None}
    cfg = RunConfig(planner=spec, planner_options=options, clips=clips, renderer=RENDERERS[cameras],
                    sim=SimConfig(agents=agents, camera_hz=camera_hz or None, **limits))  # type: ignore[arg-type]
    with Progress() as bar:
        task = bar.add_task("routes", total=None)
        records = run_cache(cache, out, cfg, progress=lambda i, n: bar.update(task, completed=i, total=n),
                            workers=workers)
    ds = sum(r["scores"]["score_composed"] for r in records) / len(records)
    typer.echo(f"{len(records)} routes, log-replay DS {ds:.2f} -> {out / 'results.json'} "
               f"(score: hipad-eval --closed-loop {out / 'results.json'} --metric-dir {out / 'metric'} "
               f"--denominator {len(records)})")


@app.command("fit-vehicle")
@handle_errors
def fit_cmd(cache: Path = typer.Option(..., "--cache", help="clip cache of Bench2Drive clips"),
            out: Path = typer.Option(..., "--out", help="JSON file of the fitted parameters"),
            clips: str = typer.Option("*", "--clips", help="glob on clip ids")) -> None:
    """Refit carla_mkz_fit from the clips' logged throttle / steer / brake and speeds (10 Hz, each control held
    for two 20 Hz ticks)."""
    import fnmatch
    from dataclasses import asdict

    import numpy as np

    from hipad_data._atomic import atomic_write_bytes
    from hipad_data.cache.store import ClipStore
    from hipad_data.errors import HipadInputError
    from hipad_data.sim.fit_vehicle import fit_vehicle

    store = ClipStore(cache)
    series: dict[str, list[np.ndarray]] = {k: [] for k in ("v", "t", "s", "b", "w")}
    for cid in store.clip_ids():
        if not fnmatch.fnmatch(cid, clips):
            continue
        c = store.read(cid)
        ex = c.keyframes.extra
        if not all(k in ex for k in ("throttle", "steer", "brake")):
            raise HipadInputError("no logged throttle / steer / brake", file=cid, field="keyframes.extra")
        t = c.ego.timestamp_ns
        idx = np.searchsorted(t, c.keyframes.timestamp_ns).clip(0, len(t) - 1)
        v = np.linalg.norm(c.ego.velocity_mps[idx, :2], axis=1)
        for k, a in (("v", v), ("t", ex["throttle"]), ("s", ex["steer"]), ("b", ex["brake"]),
                     ("w", c.ego.yaw_rate_radps[idx])):
            series[k].append(np.append(np.asarray(a, float), np.nan))  # a NaN row separates clips
    if not series["v"]:
        raise HipadInputError(f"no clip matches {clips!r}", file=str(cache), field="--clips")
    cat = {k: np.concatenate(v) for k, v in series.items()}
    r = fit_vehicle(cat["v"], cat["t"], cat["s"], cat["b"], cat["w"])
    doc = {"params": asdict(r.params), "n_throttle": r.n_throttle, "n_brake": r.n_brake, "n_steer": r.n_steer,
           "rms_speed_mps": r.rms_speed_mps}
    atomic_write_bytes(out, json.dumps(doc, indent=1).encode())
    typer.echo(f"fitted on {r.n_throttle} throttle / {r.n_brake} brake / {r.n_steer} steering samples, "
               f"RMS speed error {r.rms_speed_mps:.4f} m/s -> {out}")


def main() -> None:
    """Console entry point."""
    app()
