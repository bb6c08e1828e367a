"""Bench2Drive closed-loop scores: driving score, success rate, efficiency, comfortness, multi-ability.

    records, notes = load_records("results.json")
    rows = route_rows(records, load_routes("bench2drive220.xml"))
    driving_score(rows, OFFICIAL_ROUTE_COUNT), success_rate(rows, OFFICIAL_ROUTE_COUNT), efficiency(rows)
    evaluate_closed_loop(records, routes, ClosedLoopConfig()).to_report()   # everything, as hipad-eval writes it
"""

from hipad_data.metrics.closed_loop.aggregate import (
    ABILITIES,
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
from hipad_data.metrics.closed_loop.comfort import Trace, load_trace, route_comfort, trace_from_arrays
from hipad_data.metrics.closed_loop.modes import ComfortMode, Dedupe
from hipad_data.metrics.closed_loop.records import RouteInfo, check_record, load_records, load_routes
from hipad_data.metrics.closed_loop.rows import (
    PENALTY,
    RouteRow,
    add_comfort,
    is_success,
    recomputed_penalty,
    route_efficiency,
    route_rows,
)
from hipad_data.metrics.closed_loop.scores import (
    ClosedLoopConfig,
    ClosedLoopResult,
    evaluate_closed_loop,
    score_closed_loop,
)

__all__ = ["ABILITIES", "OFFICIAL_ROUTE_COUNT", "PENALTY", "ClosedLoopConfig", "ClosedLoopResult", "ComfortMode",
           "Dedupe", "RouteInfo", "RouteRow", "Trace", "add_comfort", "check_record", "comfortness", "driving_score",
           "efficiency", "efficiency_skipped", "evaluate_closed_loop", "expected_routes", "infraction_counts",
           "is_success", "junction_credit_known", "load_records", "load_routes", "load_trace", "multi_ability",
           "recomputed_penalty", "route_comfort", "route_efficiency", "route_rows", "score_closed_loop",
           "success_rate", "trace_from_arrays"]
