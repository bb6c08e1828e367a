"""The Bench2Drive closed-loop evaluation: :func:`evaluate_closed_loop` -> :class:`ClosedLoopResult`
(reference/bench2drive.md), from :func:`~.rows.route_rows` and the named aggregations of :mod:`.aggregate`;
:func:`score_closed_loop` is the report-and-table wrapper that ``hipad-eval --closed-loop`` calls."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from hipad_data._values import is_number
from hipad_data.errors import HipadInputError
from hipad_data.metrics.closed_loop.aggregate import (
    OFFICIAL_ROUTE_COUNT,
    comfortness,
    driving_score,
    efficiency,
    efficiency_skipped,
    expected_routes,
    infraction_counts,
    junction_credit_known,
    multi_ability,
    success_rate,
)
from hipad_data.metrics.closed_loop.comfort import LOGGED_DT_S
from hipad_data.metrics.closed_loop.modes import ComfortMode
from hipad_data.metrics.closed_loop.records import RouteInfo
from hipad_data.metrics.closed_loop.rows import RouteRow, add_comfort, route_rows


@dataclass(frozen=True)
class ClosedLoopConfig:
    """How the closed-loop scores are computed; every field is checked on construction.

    denominator: DS / SR denominator (default: the routes file's route count, else 220); at least the number of
    scored routes. comfort_mode: a :class:`ComfortMode` (or its value). comfort_dt_s: the logged step of
    ``metric_info.json`` for the corrected comfortness (> 0). metric_dir: folder of ``<save_name>/metric_info.json``.
    """

    denominator: int | None = None
    comfort_mode: ComfortMode = ComfortMode.OFFICIAL
    comfort_dt_s: float = LOGGED_DT_S
    metric_dir: str | None = None

    def __post_init__(self) -> None:
        def bad(name: str, want: str) -> HipadInputError:
            return HipadInputError(f"expected {want}, got {getattr(self, name)!r}", field=f"ClosedLoopConfig.{name}")

        d = self.denominator
        if d is not None and (isinstance(d, bool) or not isinstance(d, int) or d < 1):
            raise bad("denominator", "None or an integer >= 1")
        try:
            object.__setattr__(self, "comfort_mode", ComfortMode(self.comfort_mode))
        except ValueError:
            raise bad("comfort_mode", "official or corrected") from None
        dt = self.comfort_dt_s
        if not is_number(dt) or not math.isfinite(dt) or dt <= 0:
            raise bad("comfort_dt_s", "a finite number of seconds > 0")
        if self.metric_dir is not None:
            if not isinstance(self.metric_dir, str | os.PathLike):
                raise bad("metric_dir", "None or a folder path")
            object.__setattr__(self, "metric_dir", os.fspath(self.metric_dir))


def _files(records: Sequence[Mapping[str, Any]]) -> str:
    files = sorted({str(r.get("_file", "")) for r in records} - {""})
    return files[0] if len(files) == 1 else f"{len(files)} result files" if files else ""


@dataclass(frozen=True)
class ClosedLoopResult:
    """A closed-loop evaluation. ``driving_score`` in [0, 100]; ``success_rate``, ``efficiency`` (None: no route
    has one), ``comfortness`` (None: not computed) and each of ``abilities`` (NaN: no route of that ability;
    ``mean``: their mean) in percent; ``n_routes`` scored of ``n_expected`` (the DS / SR denominator);
    ``infractions``: counts per kind; ``traffic_signs``: whether Traffic_Signs has the junction credit;
    ``notes``: what the numbers rest on; ``rows``: one :class:`~.rows.RouteRow` per record, in record order."""

    driving_score: float
    success_rate: float
    efficiency: float | None
    comfortness: float | None
    abilities: dict[str, float]
    n_routes: int
    n_expected: int
    infractions: dict[str, int]
    comfort_mode: ComfortMode
    traffic_signs: str
    notes: list[str]
    rows: list[RouteRow]

    def to_report(self) -> dict[str, Any]:
        """``report.json`` of ``hipad-eval --closed-loop``: ``{"closed_loop": {...}}``."""
        return {"closed_loop": {
            "driving_score": self.driving_score, "success_rate": self.success_rate, "efficiency": self.efficiency,
            "comfortness": self.comfortness, "abilities": dict(self.abilities), "n_routes": self.n_routes,
            "n_expected": self.n_expected, "infractions": dict(self.infractions),
            "comfort_mode": self.comfort_mode.value, "traffic_signs": self.traffic_signs, "notes": list(self.notes)}}

    def per_route(self) -> list[dict[str, Any]]:
        """The ``closed_loop_per_route`` table (``--csv``): one dict per route (:meth:`RouteRow.to_table_row`)."""
        return [x.to_table_row() for x in self.rows]


def evaluate_closed_loop(records: Sequence[Mapping[str, Any]], routes: Mapping[str, RouteInfo] | None,
                         cfg: ClosedLoopConfig) -> ClosedLoopResult:
    """Score leaderboard records (:func:`~.records.load_records`) against the routes file (or None: scenario
    types from the records' names, denominator 220) with ``cfg``. Raises :class:`HipadInputError` when the
    denominator is below the number of records, a route is unknown, or comfortness lacks its files."""
    notes: list[str] = []
    n_expected = expected_routes(cfg.denominator, routes)
    if len(records) > n_expected:
        # A denominator below the number of scored routes gives a DS over 100 and an SR over 100 %.
        source = ("--denominator" if cfg.denominator else "the routes file" if routes else
                  f"Bench2Drive's {OFFICIAL_ROUTE_COUNT} routes")
        raise HipadInputError(f"{len(records)} scored routes but the denominator is {n_expected} (from {source}): "
                              "it must be at least the number of routes", file=_files(records),
                              field="--denominator" if cfg.denominator else "records")
    if cfg.denominator:
        notes.append(f"driving score and success rate divided by {cfg.denominator} (--denominator)")
    rows = route_rows(records, routes)
    bad = [x.route_id for x in rows if not x.penalty_consistent]
    if bad:
        notes.append(f"{len(bad)} record(s) whose score_penalty / score_composed disagree with their infraction "
                     f"lists (hand-edited or truncated?): {', '.join(bad[:10])}")
    if len(rows) < n_expected:
        notes.append(f"{n_expected - len(rows)} of {n_expected} routes have no record: they count 0 in DS and SR")
    dropped = efficiency_skipped(rows)
    if dropped:
        notes.append(f"{len(dropped)} route(s) have only min-speed values over 1000 %: skipped (the official "
                     f"script divides by zero there)")
    if cfg.metric_dir:
        rows = add_comfort(rows, cfg.metric_dir, cfg.comfort_mode, cfg.comfort_dt_s)
    else:
        notes.append("comfortness needs --metric-dir (the folders holding metric_info.json)")
    junction_known = junction_credit_known(routes)
    credit = "with junction credit from the routes file" if junction_known else \
        "without junction credit (lower bound)"
    if not junction_known:
        notes.append("Traffic_Signs is without junction credit (lower bound): the official partial credit needs "
                     "each route's first junction waypoint, which only CARLA's map gives")
    notes.append("scenario types from " + ("the routes file" if routes is not None else "the records' scenario_name"))
    return ClosedLoopResult(
        driving_score(rows, n_expected), success_rate(rows, n_expected), efficiency(rows), comfortness(rows),
        multi_ability(rows, routes), len(rows), n_expected, infraction_counts(rows), cfg.comfort_mode, credit, notes,
        rows)


def score_closed_loop(records: Sequence[Mapping[str, Any]], routes: Mapping[str, RouteInfo] | None,
                      cfg: ClosedLoopConfig) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """:func:`evaluate_closed_loop` as ``hipad-eval --closed-loop`` writes it: the report and the per-route
    table (one dict per route)."""
    result = evaluate_closed_loop(records, routes, cfg)
    return result.to_report(), result.per_route()
