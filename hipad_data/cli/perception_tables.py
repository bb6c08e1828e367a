"""Rich tables of the ``map`` and ``motion`` sections of an open-loop report (``hipad-eval --metrics map,motion``)."""

from __future__ import annotations

import math
from typing import Any

from rich.table import Table


def _f(v: Any, digits: int = 4) -> str:
    return "nan" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def perception_tables(report: dict[str, Any]) -> list[Table]:
    """A table per section present: map (AP per class and threshold, counts) and motion (per class values)."""
    out = []
    if "map" in report:
        m = report["map"]
        t = Table(title=f"map ({m['variant']}, {m['n_samples']} samples): mAP {_f(m['mAP'])}")
        ths = [k for k in next(iter(m["per_class"].values())) if k.startswith("AP@")]
        for col in ("class", "AP", *ths, "GT", "pred"):
            t.add_column(col, justify="left" if col == "class" else "right")
        for cls, row in m["per_class"].items():
            t.add_row(cls, _f(row["AP"]), *(_f(row[k]) for k in ths), str(row["n_gt"]), str(row["n_pred"]))
        out.append(t)
    if "motion" in report:
        m = report["motion"]
        t = Table(title=f"motion ({m['protocol']})")
        for col in ("class", "minADE m", "minFDE m", "MR", "EPA", "GT", "pred", "matched"):
            t.add_column(col, justify="left" if col == "class" else "right")
        for cls, row in m["per_class"].items():
            t.add_row(cls, *(_f(row[k]) for k in ("minADE", "minFDE", "MR", "EPA")), str(row["n_gt"]),
                      str(row["n_pred"]), str(row["n_matched"]))
        out.append(t)
    return out
