"""Motion-forecast metric settings (minADE, minFDE, MR, EPA) and the three named protocols.

``sparsedrive`` (default; SparseDrive ec0225d = UniAD dd161b2's evaluator): per class (car, pedestrian), greedy
matching by score within 2 m (strict), errors as nuScenes TP errors through the TP-error curve, MR = max over
steps > 2 m, EPA from a second greedy pass. ``vip3d`` (ViP3D da59b55): class-agnostic Hungarian matching
(<= 2 m), plain means, MR at the last step, EPA clamped at 0 over GT with a last step. ``vad`` (VAD 1688c4b): 6
steps, predictions with score > 0.6, GT within |x| < 30 m, |y| < 15 m of the ego, Hungarian over the dynamic
classes pooled (<= 2 m). Reference: reference/perception-metrics.md section 3.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from hipad_data._enums import parse_mode
from hipad_data.errors import HipadInputError
from hipad_data.metrics.modes import MotionProtocol

__all__ = ["DYNAMIC_CLASSES", "SPARSEDRIVE_CLASSES", "VAD_CLASSES", "MotionConfig", "MotionProtocol"]

#: The reported motion classes and which detection classes each gathers, per protocol.
SPARSEDRIVE_CLASSES: dict[str, tuple[str, ...]] = {
    "car": ("car", "truck", "construction_vehicle", "bus", "trailer", "motorcycle", "bicycle"),
    "pedestrian": ("pedestrian",)}
VAD_CLASSES: dict[str, tuple[str, ...]] = {"car": ("car", "truck", "bus", "trailer"), "pedestrian": ("pedestrian",)}
#: The dynamic classes that ViP3D scores (class-agnostic) and VAD matches pooled.
DYNAMIC_CLASSES = ("car", "truck", "bus", "trailer", "motorcycle", "bicycle", "pedestrian")


@dataclass(frozen=True)
class MotionConfig:
    """The motion metric's settings; defaults are the ``sparsedrive`` protocol's (:meth:`for_protocol` gives the
    others).

    - ``steps``: forecast steps scored (2 Hz: 12 = 6 s; VAD 6 = 3 s); predictions need at least this many;
    - ``match_m``: centre-distance gate of a match (sparsedrive strict <, vip3d / vad inclusive <=);
    - ``miss_m``: the miss / EPA-hit threshold on the final displacement; ``fp_penalty``: EPA's weight of a FP;
    - ``class_range_m``: sparsedrive's per-class range from the ego (strict <, the devkit's filter);
    - ``region_m``: vip3d / vad: the GT's (x, y) half extents in the ego frame (vip3d 51.2 m inclusive; vad
      30 m forward, 15 m lateral, strict);
    - ``score_above``: vad: only predictions with a score strictly above this are scored; None: all;
    - ``min_recall``: sparsedrive's TP-curve start (mean from recall index 11 on).
    """

    protocol: MotionProtocol = MotionProtocol.SPARSEDRIVE
    steps: int = 12
    match_m: float = 2.0
    miss_m: float = 2.0
    fp_penalty: float = 0.5
    class_range_m: dict[str, float] = field(default_factory=lambda: {"car": 50.0, "pedestrian": 40.0})
    region_m: tuple[float, float] = (51.2, 51.2)
    score_above: float | None = None
    min_recall: float = 0.1

    def __post_init__(self) -> None:
        object.__setattr__(self, "protocol", parse_mode(MotionProtocol, self.protocol, "motion.protocol"))
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise HipadInputError(f"must be an integer >= 1, got {self.steps!r}", field="motion.steps")
        for name in ("match_m", "miss_m", "fp_penalty", "min_recall"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or v < 0:
                raise HipadInputError(f"must be a number >= 0, got {v!r}", field=f"motion.{name}")
        if set(self.class_range_m) != set(SPARSEDRIVE_CLASSES):
            raise HipadInputError("class_range_m must name car and pedestrian", field="motion.class_range_m")

    @staticmethod
    def for_protocol(protocol: MotionProtocol | str, **overrides: Any) -> MotionConfig:
        """The settings of a named protocol (``sparsedrive``, ``vip3d``, ``vad``), with ``overrides`` on top."""
        p = parse_mode(MotionProtocol, protocol, "motion.protocol")
        base: dict[str, Any] = {"protocol": p}
        if p is MotionProtocol.VAD:
            base.update(steps=6, region_m=(30.0, 15.0), score_above=0.6)
        return MotionConfig(**{**base, **overrides})

    @property
    def classes(self) -> dict[str, tuple[str, ...]]:
        """Reported class -> the detection classes it gathers (vip3d: one class-agnostic ``all``)."""
        if self.protocol is MotionProtocol.VIP3D:
            return {"all": DYNAMIC_CLASSES}
        return VAD_CLASSES if self.protocol is MotionProtocol.VAD else SPARSEDRIVE_CLASSES

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready echo of the settings (for the report)."""
        d = asdict(self)
        d["protocol"] = self.protocol.value
        d["region_m"] = list(self.region_m)
        return d
