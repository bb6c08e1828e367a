"""``PlanningMetric``: the planning metrics of a training or validation loop, batch by batch (torchmetrics style).

``update(inputs)`` scores one batch (:func:`~.evaluate.evaluate_planning`) and adds its
:class:`~.result.PlanningStats` (sums and counts) to the running total; ``compute()`` aggregates the total. The
batches must hold disjoint samples; their order and sizes do not matter (tests/test_planning_api.py checks that
random splits in random order equal one shot: exactly for rates and counts, to rounding for the L2 sums).
"""

from __future__ import annotations

from hipad_data._enums import parse_mode
from hipad_data.errors import HipadInputError
from hipad_data.metrics.modes import Heading, Protocol
from hipad_data.metrics.planning.evaluate import evaluate_planning
from hipad_data.metrics.planning.inputs import PlanningInputs
from hipad_data.metrics.planning.result import PlanningStats, PlanningSummary


class PlanningMetric:
    """A running planning evaluation under one protocol: a holder of the summed statistics, nothing more.

    >>> metric = PlanningMetric("sparsedrive")          # doctest: +SKIP
    >>> for batch in loader:                             # doctest: +SKIP
    ...     metric.update(planning_inputs(clips, plans_m, batch.clip, batch.frame))
    >>> metric.compute().to_report()["L2"]               # doctest: +SKIP
    """

    def __init__(self, protocol: Protocol | str = Protocol.SPARSEDRIVE, heading: Heading | str = Heading.OFFICIAL):
        self.protocol = parse_mode(Protocol, protocol, "protocol")
        self.heading = parse_mode(Heading, heading, "heading")
        self._total: PlanningStats | None = None

    def update(self, inputs: PlanningInputs) -> PlanningStats:
        """Score one batch of samples (:class:`PlanningInputs`, each array in its sample's forward-left frame) and
        add it to the total; return the batch's own statistics."""
        batch = evaluate_planning(inputs, self.protocol, self.heading).stats
        self._total = batch if self._total is None else self._total.merge(batch)
        return batch

    def compute(self) -> PlanningSummary:
        """The summary of every batch so far (a HipadInputError before the first ``update``)."""
        if self._total is None:
            raise HipadInputError("no batch yet: call update() first", field="PlanningMetric")
        return self._total.summary()

    @property
    def stats(self) -> PlanningStats | None:
        """The summed statistics (None before the first ``update``)."""
        return self._total

    def reset(self) -> None:
        """Forget every batch."""
        self._total = None
