"""Configuration of the multi-granularity planning ground truth (defaults = HiP-AD's), and its TOML form.

TOML layout (every key optional; unknown keys are an error)::

    spatial_mode = "arc"            # arc (the paper: arc-length resampling) | nearest (the official code)
    frame = "ego"                   # ego (x forward, y left) | lidar (LIDAR_TOP origin, x right, y forward)
    as_offsets = false
    preset = ""                     # "" (none) | sparsedrive | vad | uniad (vad and uniad are sparsedrive)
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

A :class:`GTConfig` is checked completely when it is constructed (``__post_init__``: every field's type and range,
and the fields that refer to each other), so a bad configuration cannot exist; strings given for the mode fields
become their enums. :func:`load_config` names the TOML file and the field in every error.
"""

from __future__ import annotations

import itertools
import json
import math
import numbers
import sys
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from hipad_data._enums import ModeEnum, parse_mode
from hipad_data.errors import HipadInputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


class SpatialMode(ModeEnum):
    """``arc``: the paper (arc-length resampling of the future path); ``nearest``: the official HiP-AD code."""

    ARC = "arc"
    NEAREST = "nearest"


class Frame(ModeEnum):
    """``ego``: x forward, y left; ``lidar``: the LIDAR_TOP origin's trajectory, x right, y forward."""

    EGO = "ego"
    LIDAR = "lidar"


class Preset(ModeEnum):
    """The reference converters' ``gt_ego_fut_trajs``. ``vad`` and ``uniad`` build the same GT as ``sparsedrive``
    and are stored as ``sparsedrive``. No preset is ``None`` (``preset = ""`` in TOML)."""

    SPARSEDRIVE = "sparsedrive"
    VAD = "vad"
    UNIAD = "uniad"


#: GT.parquet columns that do not come from a granularity (gt/writer.py: frame_table); granularity names and
#: their ``<name>_valid`` columns must not collide with them.
FIXED_COLUMNS = ("clip_id", "frame_index", "token", "timestamp_ns", "style_label", "style_speed_mps", "command",
                 "source_command", "ego_speed_mps", "ego_accel_mps2", "ego_yaw_rate_radps", "style_active")


def _bad(field: str, what: str, value: Any) -> HipadInputError:
    return HipadInputError(f"must be {what}, got {value!r}", field=field)


def _number(value: Any, field: str, *, positive: bool, unit: str) -> float:
    """A finite real number (not a bool), > 0 or >= 0."""
    what = f"a finite number {'>' if positive else '>='} 0 ({unit})"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise _bad(field, what, value)
    v = float(value)
    if not math.isfinite(v) or v < 0 or (positive and v == 0):
        raise _bad(field, what, value)
    return v


def _count(value: Any, field: str) -> int:
    """An integer >= 1 (not a bool, not a float such as 6.0)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < 1:
        raise _bad(field, "an integer >= 1", value)
    return int(value)


def _name(value: Any, field: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise _bad(field, "a non-empty string", value)
    return value


def _flag(value: Any, field: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise _bad(field, "true or false", value)
    return bool(value)


def _sequence(value: Any, field: str, what: str) -> tuple[Any, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
        raise _bad(field, what, value)
    return tuple(value)


@dataclass(frozen=True)
class TemporalSpec:
    """``n`` points at ``hz``: 1/hz, 2/hz, ... seconds ahead."""

    name: str
    hz: float
    n: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "name", _name(self.name, "name"))
        object.__setattr__(self, "hz", _number(self.hz, "hz", positive=True, unit="Hz"))
        object.__setattr__(self, "n", _count(self.n, "n"))

    @property
    def offsets_s(self) -> tuple[float, ...]:
        """Times of the ``n`` waypoints after the keyframe, seconds: (1/hz, 2/hz, ..., n/hz)."""
        return tuple((k + 1) / self.hz for k in range(self.n))


@dataclass(frozen=True)
class SpatialSpec:
    """``n`` points every ``spacing_m`` metres along the future path."""

    name: str
    spacing_m: float
    n: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "name", _name(self.name, "name"))
        object.__setattr__(self, "spacing_m", _number(self.spacing_m, "spacing_m", positive=True, unit="m"))
        object.__setattr__(self, "n", _count(self.n, "n"))


#: Positive (> 0) and non-negative (>= 0) float fields of GTConfig, with their units.
_POSITIVE = {"max_gap_s": "s", "command_lateral_m": "m", "nearest_tolerance": "fraction of the spacing",
             "agent_future_hz": "Hz", "agent_max_gap_s": "s"}
_NON_NEGATIVE = {"style_epsilon_s": "s", "nearest_min_offset_m": "m"}


@dataclass(frozen=True)
class GTConfig:
    """Everything ``gen-gt`` computes and how (reference/hipad-gt.md): the temporal and spatial granularities,
    the spatial mode, the output frame, the style bins, command and agent-future settings. Every field is checked on
    construction (a bad one raises :class:`HipadInputError` naming it); ``preset`` selects a published convention."""
    temporal: tuple[TemporalSpec, ...] = (TemporalSpec("temporal_2hz", 2.0, 6), TemporalSpec("temporal_5hz", 5.0, 6))
    spatial: tuple[SpatialSpec, ...] = (SpatialSpec("spatial_2m", 2.0, 6), SpatialSpec("spatial_5m", 5.0, 6))
    spatial_mode: SpatialMode = SpatialMode.ARC
    frame: Frame = Frame.EGO
    as_offsets: bool = False
    preset: Preset | None = None  # vad, uniad -> sparsedrive
    #: A temporal point is invalid once the track has a gap longer than this between the keyframe and the point.
    max_gap_s: float = 1.0
    #: Lower edges of the driving-style speed bins (m/s); HiP-AD: parking [0, 0.4), low [0.4, 3), normal [3, inf).
    style_bins_mps: tuple[float, ...] = (0.0, 0.4, 3.0)
    style_names: tuple[str, ...] = ("parking", "low_speed", "normal")
    #: The temporal granularity the style speed is measured on. A name, not an enum: granularities are defined by
    #: the user (``[[temporal]]``), so the valid values are the configured ``temporal`` names, checked here.
    style_source: str = "temporal_5hz"
    #: The official style speed is sum|offset| / (n_valid * dt + 1e-4): the epsilon is its fallback for n_valid = 0.
    style_epsilon_s: float = 1e-4
    #: Driving command from the last valid point of this temporal granularity (a configured ``temporal`` name, as
    #: ``style_source``): |lateral| >= command_lateral_m turns.
    command_source: str = "temporal_2hz"
    command_lateral_m: float = 2.0
    #: ``nearest`` mode (official HiP-AD): accept a pose when | |p| - d | < tolerance * spacing; mask offsets < 0.1 m.
    nearest_tolerance: float = 0.25
    nearest_min_offset_m: float = 0.1
    agent_future_hz: float = 2.0
    agent_future_steps: int = 12
    agent_max_gap_s: float = 1.0

    def __post_init__(self) -> None:
        """Check and normalise every field; raise :class:`HipadInputError` naming the first bad one."""
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        temporal = _sequence(self.temporal, "temporal", "a list of TemporalSpec")
        if not temporal:
            raise HipadInputError("at least one temporal granularity is needed (style and command use one)",
                                  field="temporal")
        for i, t in enumerate(temporal):
            if not isinstance(t, TemporalSpec):
                raise _bad(f"temporal[{i}]", "a TemporalSpec", t)
        spatial = _sequence(self.spatial, "spatial", "a list of SpatialSpec")
        for i, s in enumerate(spatial):
            if not isinstance(s, SpatialSpec):
                raise _bad(f"spatial[{i}]", "a SpatialSpec", s)
        put("temporal", temporal)
        put("spatial", spatial)
        names = [t.name for t in temporal] + [s.name for s in spatial]
        columns = [*FIXED_COLUMNS, *(c for n in names for c in (n, f"{n}_valid"))]
        clash = next((c for i, c in enumerate(columns) if c in columns[:i]), None)
        if clash is not None:
            why = "is a GT column" if clash in FIXED_COLUMNS else "appears twice"
            raise HipadInputError(f"granularity names (and <name>_valid) must be unique GT columns: {clash!r} {why}",
                                  field="temporal/spatial")
        put("spatial_mode", parse_mode(SpatialMode, self.spatial_mode, "spatial_mode"))
        put("frame", parse_mode(Frame, self.frame, "frame"))
        put("as_offsets", _flag(self.as_offsets, "as_offsets"))
        if self.preset is None or self.preset == "":
            put("preset", None)
        else:
            preset = parse_mode(Preset, self.preset, "preset")
            put("preset", Preset.SPARSEDRIVE if preset in (Preset.VAD, Preset.UNIAD) else preset)
        for name, unit in _POSITIVE.items():
            put(name, _number(getattr(self, name), name, positive=True, unit=unit))
        for name, unit in _NON_NEGATIVE.items():
            put(name, _number(getattr(self, name), name, positive=False, unit=unit))
        put("agent_future_steps", _count(self.agent_future_steps, "agent_future_steps"))
        what = "a non-empty list of finite speeds >= 0 (m/s)"
        bins = _sequence(self.style_bins_mps, "style_bins_mps", what)
        if not bins:
            raise _bad("style_bins_mps", what, list(bins))
        bins = tuple(_number(b, f"style_bins_mps[{i}]", positive=False, unit="m/s") for i, b in enumerate(bins))
        if any(b <= a for a, b in itertools.pairwise(bins)):
            raise _bad("style_bins_mps", "strictly increasing", list(bins))
        put("style_bins_mps", bins)
        style_names = _sequence(self.style_names, "style_names", "a list of names")
        style_names = tuple(_name(n, f"style_names[{i}]") for i, n in enumerate(style_names))
        if len(style_names) != len(bins):
            raise HipadInputError(f"{len(style_names)} names for {len(bins)} bins: style_names must name each bin "
                                  "of style_bins_mps", field="style_names")
        if len(set(style_names)) != len(style_names):
            raise _bad("style_names", "unique", list(style_names))
        put("style_names", style_names)
        temporal_names = [t.name for t in temporal]
        for name in ("style_source", "command_source"):
            value = getattr(self, name)
            if not isinstance(value, str) or value not in temporal_names:
                raise _bad(name, "the name of a temporal granularity (" + ", ".join(temporal_names) + ")", value)

    def validate(self) -> GTConfig:
        """Kept for callers of the earlier API: a GTConfig is checked completely when it is constructed."""
        return self

    @property
    def effective_frame(self) -> Frame:
        """The reference converters' preset works in the LIDAR_TOP frame."""
        return Frame.LIDAR if self.preset else self.frame

    def style_bin_edges(self) -> tuple[float, ...]:
        """Upper edges of the style bins in m/s (the last one infinite)."""
        return (*self.style_bins_mps[1:], math.inf)

    def to_json(self) -> str:
        """This config as canonical JSON (sorted keys; enums as their values), as written into GT.parquet's metadata."""
        return json.dumps(asdict(self), sort_keys=True)  # str enums serialise as their values


def _in_file(e: HipadInputError, path: Path, prefix: str = "") -> HipadInputError:
    return HipadInputError(e.reason, file=str(path), field=prefix + e.field if e.field else prefix.rstrip("."))


def _specs(key: str, value: Any, path: Path) -> tuple[TemporalSpec | SpatialSpec, ...]:
    """``[[temporal]]`` / ``[[spatial]]`` entries, each checked with its position in the error's field."""
    cls: type[TemporalSpec] | type[SpatialSpec] = TemporalSpec if key == "temporal" else SpatialSpec
    keys = [f.name for f in fields(cls)]
    if not isinstance(value, list):
        raise HipadInputError(f"must be an array of tables ([[{key}]]), got {value!r}", file=str(path), field=key)
    out = []
    for i, entry in enumerate(value):
        where = f"{key}[{i}]"
        if not isinstance(entry, dict):
            raise HipadInputError(f"must be a table with {', '.join(keys)}, got {entry!r}", file=str(path),
                                  field=where)
        extra = sorted(set(entry) - set(keys))
        if extra:
            raise HipadInputError(f"unknown key(s) {', '.join(extra)} in a [[{key}]] entry", file=str(path),
                                  field=f"{where}.{extra[0]}")
        missing = [k for k in keys if k not in entry]
        if missing:
            raise HipadInputError(f"missing key(s) {', '.join(missing)} in a [[{key}]] entry", file=str(path),
                                  field=f"{where}.{missing[0]}")
        try:
            out.append(cls(**entry))
        except HipadInputError as e:
            raise _in_file(e, path, f"{where}.") from None
    return tuple(out)


def load_config(path: str | Path | None, **overrides: Any) -> GTConfig:
    """Defaults, then the TOML file, then explicit overrides (CLI flags, ``None`` = not given); validated."""
    cfg = GTConfig()
    if path is not None:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text())
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
            raise HipadInputError(f"unreadable TOML ({e})", file=str(p)) from e
        known = set(GTConfig.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise HipadInputError(f"unknown key(s) {', '.join(unknown)}", file=str(p), field=unknown[0])
        kw: dict[str, Any] = {k: _specs(k, v, p) if k in ("temporal", "spatial") else v for k, v in data.items()}
        try:
            cfg = replace(cfg, **kw)
        except HipadInputError as e:
            raise _in_file(e, p) from None
    return replace(cfg, **{k: v for k, v in overrides.items() if v is not None})
