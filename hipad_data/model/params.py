"""The per-module parameter table of §13.1 of the model reference (rows named as there)."""

from __future__ import annotations

from torch import nn


def module_row(name: str) -> str:
    """The §13.1 row of a parameter name: the top module, ``head.<module>``'s module, ``layers.<op>`` for the
    decoder op slots (``norm1``/``norm2`` -> ``layers.norm``) and ``fc_before+fc_after``."""
    parts = name.split(".")
    if parts[0] != "head":
        return parts[0]
    if parts[1] == "layers":
        if len(parts) < 4:
            return "layers"
        op = parts[3]
        return "layers." + ("norm" if op.startswith("norm") else op)
    if parts[1] in ("fc_before", "fc_after"):
        return "fc_before+fc_after"
    return parts[1]


def parameter_table(model: nn.Module) -> dict[str, dict[str, int]]:
    """Row -> ``{"all": n, "trainable": n}`` parameter counts, in the model's registration order; shared
    parameters (the det box encoder is also the ego encoder) are counted once."""
    table: dict[str, dict[str, int]] = {}
    for name, p in model.named_parameters():
        row = table.setdefault(module_row(name), {"all": 0, "trainable": 0})
        row["all"] += p.numel()
        if p.requires_grad:
            row["trainable"] += p.numel()
    return table


def trainable_parameters(model: nn.Module) -> int:
    """The paper's count: trainable parameters only (97.43 M for ``paper-b2d``)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
