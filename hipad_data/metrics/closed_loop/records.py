"""Reading Bench2Drive / CARLA leaderboard result files and route files, with clear errors."""

from __future__ import annotations

import json
import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hipad_data.categories import SCENARIO_ALIASES
from hipad_data.errors import HipadInputError
from hipad_data.metrics.closed_loop.modes import Dedupe

INFRACTION_KEYS = ("collisions_layout", "collisions_pedestrian", "collisions_vehicle", "red_light", "stop_infraction",
                   "outside_route_lanes", "min_speed_infractions", "yield_emergency_vehicle_infractions",
                   "scenario_timeouts", "route_dev", "vehicle_blocked", "route_timeout")
RECORD_KEYS = ("route_id", "status", "infractions", "scores")
STATUSES = ("Perfect", "Completed", "Failed")
#: The leaderboard's score ranges: route completion and the composed score in percent, the penalty a factor.
SCORE_RANGES = {"score_route": 100.0, "score_penalty": 1.0, "score_composed": 100.0}
_ROUTE_NUMBER = re.compile(r"RouteScenario_(\d+)")


@dataclass(frozen=True)
class RouteInfo:
    """One ``<route>`` of a routes XML: its id, town, scenario type (the XML's names), number of waypoints, and
    the index of its first junction waypoint when the file says so (for the Traffic_Signs credit)."""

    route_id: str  # the XML id, e.g. "1711"
    town: str
    scenario_type: str
    n_waypoints: int
    junction_waypoint: int | None  # index of the first waypoint in a junction, when the file says so


def route_number(route_id: str) -> str:
    """'RouteScenario_1711_rep0' -> '1711' (the routes file's id)."""
    m = _ROUTE_NUMBER.search(route_id)
    return m.group(1) if m else route_id


def scenario_type_from_name(name: str) -> str:
    """'SignalizedJunctionRightTurn_1' -> 'SignalizedJunctionRightTurn', normalised to the route XML's names."""
    base = re.sub(r"_\d+$", "", name)
    return SCENARIO_ALIASES.get(base, base)


def _load_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except OSError as e:
        raise HipadInputError(f"cannot read ({e.strerror})", file=str(path)) from e
    except json.JSONDecodeError as e:
        raise HipadInputError(f"invalid JSON ({e.msg} at line {e.lineno}); the file may be truncated",
                              file=str(path)) from e


def _records_of(path: Path) -> list[dict[str, Any]]:
    doc = _load_json(path)
    try:
        records = doc["_checkpoint"]["records"]
    except (KeyError, TypeError):
        raise HipadInputError("not a leaderboard results file (no _checkpoint.records)", file=str(path),
                              field="_checkpoint.records") from None
    if not isinstance(records, list):
        raise HipadInputError("expected a list", file=str(path), field="_checkpoint.records")
    for i, r in enumerate(records):
        rid = r.get("route_id", f"#{i}") if isinstance(r, dict) else f"#{i}"
        if not isinstance(r, dict):
            raise HipadInputError("expected an object", file=str(path), record=str(rid), field="record")
        check_record(r, str(rid), str(path))
        r["_file"] = str(path)
    return records


def check_record(r: Mapping[str, Any], rid: str, file: str) -> None:
    """Every key of one leaderboard record that the scores read, with its type and range (a wrong type must not
    turn into a wrong score); raises :class:`HipadInputError` naming ``file``, the record ``rid`` and the field."""
    for key in RECORD_KEYS:
        if key not in r:
            raise HipadInputError("missing key", file=file, record=rid, field=key)
    if not isinstance(r["route_id"], str) or not r["route_id"]:
        raise HipadInputError(f"expected a route name such as 'RouteScenario_1711_rep0', got {r['route_id']!r}",
                              file=file, record=rid, field="route_id")
    for key in ("scenario_name", "save_name"):
        if r.get(key) is not None and not isinstance(r[key], str):
            raise HipadInputError(f"expected a string, got {r[key]!r}", file=file, record=rid, field=key)
    if not isinstance(r["status"], str) or not r["status"].startswith(STATUSES):
        raise HipadInputError(f"unknown status {r['status']!r} (expected Perfect, Completed or Failed - ...)",
                              file=file, record=rid, field="status")
    inf = r["infractions"]
    if not isinstance(inf, dict):
        raise HipadInputError("expected an object of lists", file=file, record=rid, field="infractions")
    for key, value in inf.items():
        if not isinstance(value, list) or not all(isinstance(m, str) for m in value):
            raise HipadInputError("expected a list of messages (strings)", file=file, record=rid,
                                  field=f"infractions.{key}")
    scores = r["scores"]
    if not isinstance(scores, dict):
        raise HipadInputError(f"expected an object with score_route, score_penalty and score_composed, got "
                              f"{scores!r}", file=file, record=rid, field="scores")
    for key, hi in SCORE_RANGES.items():
        v = scores.get(key)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise HipadInputError(f"missing or not a number ({v!r})", file=file, record=rid, field=f"scores.{key}")
        if not math.isfinite(v) or not 0.0 <= v <= hi:
            raise HipadInputError(f"{v!r} is outside [0, {hi:g}]", file=file, record=rid, field=f"scores.{key}")


def load_records(results: str | Path, dedupe: Dedupe | str = Dedupe.ERROR) -> tuple[list[dict[str, Any]], list[str]]:
    """Records of a merged results JSON, or of every JSON in a directory (merged like the official merge tool:
    the records of all files, in file-name order). Duplicated route ids are an error unless ``dedupe`` is
    ``last`` (the last record wins). Returns the records and notes."""
    try:
        dedupe = Dedupe(dedupe)
    except ValueError:
        raise HipadInputError(f"unknown dedupe mode {dedupe!r} (choose error or last)", field="dedupe") from None
    path = Path(results)
    notes: list[str] = []
    if not path.exists():
        raise HipadInputError("no such file or folder", file=str(path), field="--closed-loop")
    if path.is_dir():
        files = sorted(p for p in path.glob("*.json"))
        if not files:
            raise HipadInputError("no *.json result files in this directory", file=str(path))
        records = [r for f in files for r in _records_of(f)]
        notes.append(f"merged {len(records)} records from {len(files)} files in {path}")
    else:
        records = _records_of(path)
    seen: dict[str, int] = {}
    out: list[dict[str, Any]] = []
    for r in records:
        rid = str(r["route_id"])
        if rid in seen:
            if dedupe is Dedupe.ERROR:
                raise HipadInputError("duplicated route_id (use --dedupe last to keep the last record)",
                                      file=r["_file"], record=rid, field="route_id")
            out[seen[rid]] = r
            notes.append(f"duplicate {rid}: kept the last record")
        else:
            seen[rid] = len(out)
            out.append(r)
    return out, notes


def load_routes(path: str | Path) -> dict[str, RouteInfo]:
    """Routes of a leaderboard routes XML: id, town, scenario type, waypoint count, first junction waypoint."""
    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except (OSError, ET.ParseError) as e:
        raise HipadInputError(f"unreadable routes XML ({e})", file=str(p)) from e
    routes = {}
    for r in root.iter("route"):
        rid = r.get("id")
        if rid is None:
            raise HipadInputError("a route without an id", file=str(p), field="route.id")
        scen = r.find("scenarios/scenario")
        stype = scen.get("type") if scen is not None else None
        if stype is None and scen is not None and scen.get("name"):
            stype = scenario_type_from_name(str(scen.get("name")))
        positions = r.findall("waypoints/position")
        junction = None
        for i, pos in enumerate(positions):
            flag = pos.get("in_junction", pos.get("junction", pos.get("is_junction")))
            if flag is not None and flag.lower() in ("1", "true", "yes"):
                junction = i
                break
        routes[rid] = RouteInfo(rid, r.get("town", ""), SCENARIO_ALIASES.get(stype or "", stype or ""),
                                len(positions), junction)
    if not routes:
        raise HipadInputError("no <route> elements", file=str(p))
    return routes
