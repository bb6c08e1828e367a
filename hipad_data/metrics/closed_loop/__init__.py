"""Bench2Drive closed-loop scores: driving score, success rate, efficiency, comfortness, multi-ability."""

from hipad_data.metrics.closed_loop.modes import ComfortMode, Dedupe
from hipad_data.metrics.closed_loop.records import RouteInfo, load_records, load_routes
from hipad_data.metrics.closed_loop.scores import ClosedLoopConfig, score_closed_loop

__all__ = ["ClosedLoopConfig", "ComfortMode", "Dedupe", "RouteInfo", "load_records", "load_routes",
           "score_closed_loop"]
