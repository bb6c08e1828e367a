"""Configuration of the multi-granularity planning ground truth (defaults = HiP-AD's), and its TOML form.

TOML layout (every key optional; unknown keys are an error)::

    spatial_mode = "arc"            # arc (the paper: arc-length resampling) | nearest (the official code)
    frame = "ego"                   # ego (x forward, y left) | lidar (LIDAR_TOP origin, x right, y forward)
    as_offsets = false
    max_gap_s = 1.0
    style_bins_mps = [0.0, 0.4, 3.0]    # lower edges; the last bin is open-ended
    style_source = "temporal_5hz"
    [[temporal]]
    name = "temporal_2hz"
    hz = 2.0
    n = 6
    [[spatial]]
    name = "spatial_2m"
    spacing_m = 2.0
    n = 6
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from hipad_data.errors import HipadInputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SPATIAL_MODES = ("arc", "nearest")
FRAMES = ("ego", "lidar")
PRESETS = {"sparsedrive": "sparsedrive", "vad": "sparsedrive", "uniad": "sparsedrive"}


@dataclass(frozen=True)
class TemporalSpec:
    """``n`` points at ``hz``: 1/hz, 2/hz, ... seconds ahead."""

    name: str
    hz: float
    n: int

    @property
    def offsets_s(self) -> tuple[float, ...]:
        return tuple((k + 1) / self.hz for k in range(self.n))


@dataclass(frozen=True)
class SpatialSpec:
    """``n`` points every ``spacing_m`` metres along the future path."""

    name: str
    spacing_m: float
    n: int


@dataclass(frozen=True)
class GTConfig:
    temporal: tuple[TemporalSpec, ...] = (TemporalSpec("temporal_2hz", 2.0, 6), TemporalSpec("temporal_5hz", 5.0, 6))
    spatial: tuple[SpatialSpec, ...] = (SpatialSpec("spatial_2m", 2.0, 6), SpatialSpec("spatial_5m", 5.0, 6))
    spatial_mode: str = "arc"
    frame: str = "ego"
    as_offsets: bool = False
    preset: str = ""  # "" or "sparsedrive" (aliases vad, uniad)
    #: A temporal point is invalid once the track has a gap longer than this between the keyframe and the point.
    max_gap_s: float = 1.0
    #: Lower edges of the driving-style speed bins (m/s); HiP-AD: parking [0, 0.4), low [0.4, 3), normal [3, inf).
    style_bins_mps: tuple[float, ...] = (0.0, 0.4, 3.0)
    style_names: tuple[str, ...] = ("parking", "low_speed", "normal")
    style_source: str = "temporal_5hz"
    #: The official style speed is sum|offset| / (n_valid * dt + 1e-4): the epsilon is its fallback for n_valid = 0.
    style_epsilon_s: float = 1e-4
    #: Driving command from the 3 s point of this granularity: |lateral| >= command_lateral_m turns.
    command_source: str = "temporal_2hz"
    command_lateral_m: float = 2.0
    #: ``nearest`` mode (official HiP-AD): accept a pose when | |p| - d | < tolerance * spacing; mask offsets < 0.1 m.
    nearest_tolerance: float = 0.25
    nearest_min_offset_m: float = 0.1
    agent_future_hz: float = 2.0
    agent_future_steps: int = 12
    agent_max_gap_s: float = 1.0

    def validate(self) -> GTConfig:
        if self.spatial_mode not in SPATIAL_MODES:
            raise HipadInputError(f"spatial_mode must be one of {SPATIAL_MODES}", field="spatial_mode")
        if self.frame not in FRAMES:
            raise HipadInputError(f"frame must be one of {FRAMES}", field="frame")
        if self.preset and self.preset not in PRESETS:
            raise HipadInputError(f"preset must be one of {sorted(PRESETS)}", field="preset")
        names = [t.name for t in self.temporal] + [s.name for s in self.spatial]
        if len(set(names)) != len(names):
            raise HipadInputError("granularity names must be unique", field="temporal/spatial")
        if any(t.hz <= 0 or t.n < 1 for t in self.temporal) or any(s.spacing_m <= 0 or s.n < 1 for s in self.spatial):
            raise HipadInputError("frequencies, spacings and counts must be positive", field="temporal/spatial")
        if list(self.style_bins_mps) != sorted(self.style_bins_mps) or len(self.style_bins_mps) != len(
                self.style_names):
            raise HipadInputError("style_bins_mps must increase and match style_names", field="style_bins_mps")
        if self.style_source not in {t.name for t in self.temporal}:
            raise HipadInputError(f"style_source {self.style_source!r} is not a temporal granularity",
                                  field="style_source")
        if self.command_source not in {t.name for t in self.temporal}:
            raise HipadInputError(f"command_source {self.command_source!r} is not a temporal granularity",
                                  field="command_source")
        return self

    @property
    def effective_frame(self) -> str:
        """The reference converters' preset works in the LIDAR_TOP frame."""
        return "lidar" if self.preset else self.frame

    def style_bin_edges(self) -> tuple[float, ...]:
        return (*self.style_bins_mps[1:], math.inf)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)


def load_config(path: str | Path | None, **overrides: Any) -> GTConfig:
    """Defaults, then the TOML file, then explicit overrides (CLI flags); validated."""
    cfg = GTConfig()
    if path is not None:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text())
        except (OSError, tomllib.TOMLDecodeError) as e:
            raise HipadInputError(f"unreadable TOML ({e})", file=str(p)) from e
        known = set(GTConfig.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise HipadInputError(f"unknown key(s) {', '.join(unknown)}", file=str(p), field=unknown[0])
        kw: dict[str, Any] = {}
        try:
            for k, v in data.items():
                if k in ("temporal", "spatial"):
                    keys = {"name", "hz", "n"} if k == "temporal" else {"name", "spacing_m", "n"}
                    for entry in v:
                        extra = sorted(set(entry) - keys)
                        if extra:
                            raise HipadInputError(f"unknown key(s) {', '.join(extra)} in a [[{k}]] entry",
                                                  file=str(p), field=f"{k}.{extra[0]}")
                    kw[k] = tuple(TemporalSpec(str(t["name"]), float(t["hz"]), int(t["n"])) if k == "temporal"
                                  else SpatialSpec(str(t["name"]), float(t["spacing_m"]), int(t["n"])) for t in v)
                elif isinstance(v, list):
                    kw[k] = tuple(v)
                else:
                    kw[k] = v
        except (KeyError, TypeError, ValueError) as e:
            raise HipadInputError(f"bad granularity entry ({e!r})", file=str(p), field=k) from e
        cfg = replace(cfg, **kw)
    cfg = replace(cfg, **{k: v for k, v in overrides.items() if v is not None})
    if cfg.preset:
        cfg = replace(cfg, preset=PRESETS.get(cfg.preset, cfg.preset))
    return cfg.validate()
