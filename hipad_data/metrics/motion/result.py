"""``evaluate_motion(pred, gt, config) -> MotionResult``: per-class minADE / minFDE / MR / EPA and the
per-prediction table."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hipad_data.categories import DETECTION_CLASSES
from hipad_data.errors import HipadInputError
from hipad_data.metrics.motion.config import MotionConfig
from hipad_data.metrics.motion.data import MotionGT, MotionPreds
from hipad_data.metrics.motion.evaluate import ClassMotion, motion_metrics

Table = dict[str, Any]
METRICS = ("minADE", "minFDE", "MR", "EPA")


@dataclass(frozen=True)
class MotionResult:
    """One motion evaluation: ``per_class`` reported class -> :class:`ClassMotion` (values in metres for
    minADE / minFDE, fractions for MR / EPA; NaN for a class without GT), ``config``, and what was scored."""

    per_class: dict[str, ClassMotion]
    config: MotionConfig
    pred: MotionPreds
    gt: MotionGT

    @property
    def headline(self) -> str:
        """The class whose values papers quote: ``car`` (vip3d: ``all``)."""
        return "car" if "car" in self.per_class else next(iter(self.per_class))

    def to_report(self) -> dict[str, Any]:
        """``report["motion"]`` of ``hipad-eval``: the headline class's four values at the top, ``per_class``
        (values and counts), the protocol and the settings."""
        per = {c: {**m.values, "n_gt": m.n_gt, "n_pred": m.n_pred, "n_matched": m.n_matched}
               for c, m in self.per_class.items()}
        head = self.per_class[self.headline].values
        return {**{k: head[k] for k in METRICS}, "headline_class": self.headline,
                "protocol": self.config.protocol.value, "per_class": per, "config": self.config.to_dict()}

    def tables(self) -> dict[str, Table]:
        """``motion_agents``: one row per prediction scored by a reported class: token, ``box`` (index among its
        sample's boxes), detection class, motion class, score, ``matched`` and the matched pair's ``minADE``,
        ``minFDE``, ``miss`` (NaN where not scored) and ``epa_pair``."""
        from hipad_data.metrics.detection.tables import index_in_sample

        tok = np.asarray(self.gt.tokens, dtype=object)
        names = np.asarray(DETECTION_CLASSES, dtype=object)
        box = index_in_sample(self.pred.sample)
        cols: dict[str, list[Any]] = {k: [] for k in ("token", "box", "class", "motion_class", "score", "matched",
                                                      "minADE", "minFDE", "miss", "epa_pair")}
        for c, m in self.per_class.items():
            r = m.pred_rows
            for k, v in (("token", tok[self.pred.sample[r]]), ("box", box[r]), ("class", names[self.pred.cls[r]]),
                         ("motion_class", np.full(len(r), c, dtype=object)), ("score", self.pred.score[r]),
                         ("matched", m.matched_gt >= 0), ("minADE", m.ade), ("minFDE", m.fde), ("miss", m.miss),
                         ("epa_pair", m.epa_pair)):
                cols[k].append(v)
        return {"motion_agents": {k: np.concatenate(v) if v else np.zeros(0) for k, v in cols.items()}}


def evaluate_motion(pred: MotionPreds, gt: MotionGT, config: MotionConfig) -> MotionResult:
    """Score predicted forecasts against the GT agent futures as ``config.protocol``'s reference does.

    ``pred``: every predicted agent (world frame, ``sample`` indexing ``gt.tokens``), unfiltered (each protocol
    applies its own range / score cuts); ``gt``: from :func:`~hipad_data.metrics.motion.data.motion_gt` with at
    least ``config.steps`` steps. Raises :class:`HipadInputError` for forecasts shorter than ``config.steps`` or
    a sample index outside the GT."""
    if len(pred) and pred.trajs_m.shape[2] < config.steps:
        raise HipadInputError(f"forecasts have {pred.trajs_m.shape[2]} steps; the {config.protocol.value} protocol "
                              f"scores {config.steps}", field="trajs")
    if gt.future_m.shape[1] < config.steps:
        raise HipadInputError(f"the GT futures have {gt.future_m.shape[1]} steps, fewer than {config.steps}",
                              field="future_m")
    if len(pred) and int(pred.sample.max()) >= len(gt.tokens):
        raise HipadInputError("a prediction of a sample outside the GT", field="MotionPreds.sample")
    return MotionResult(motion_metrics(pred, gt, config), config, pred, gt)
