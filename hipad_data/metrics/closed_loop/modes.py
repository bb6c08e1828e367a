"""The closed-loop modes (kept apart from the scoring so that the CLI can declare its options without scipy)."""

from __future__ import annotations

from hipad_data._enums import ModeEnum


class ComfortMode(ModeEnum):
    """``official`` reproduces Bench2Drive's smoothness script with its defects; ``corrected`` fixes them."""

    OFFICIAL = "official"
    CORRECTED = "corrected"


class Dedupe(ModeEnum):
    """What a route_id recorded twice does: ``error`` (default), or ``last`` (the last record wins, as a resumed
    leaderboard run overwrites)."""

    ERROR = "error"
    LAST = "last"
