"""``hipad-data info | validate | export``: look into a cache."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from hipad_data.cache.store import ClipStore
from hipad_data.cache.validate import validate_cache
from hipad_data.cli.common import EXIT_CHECK_FAILED, check_output_file, err, handle_errors, out, writing
from hipad_data.export.tables import TABLES, export_table

CacheArg = Annotated[Path, typer.Argument(help="Cache directory (holds index.parquet).", show_default=False)]


def info_tables(store: ClipStore) -> tuple[Table, Table]:
    """A per-source summary table and an agents-per-class table."""
    rows = list(store.rows().values())
    by_source: dict[str, dict[str, float]] = {}
    classes: Counter[str] = Counter()
    for r in rows:
        s = by_source.setdefault(r.source, {"clips": 0, "frames": 0, "poses": 0, "agents": 0, "seconds": 0.0,
                                            "map": 0})
        s["clips"] += 1
        s["frames"] += r.n_frames
        s["poses"] += r.n_ego_poses
        s["agents"] += r.n_agents
        s["map"] += r.n_map_elements
        s["seconds"] += (r.t1_ns - r.t0_ns) * 1e-9
        classes.update(json.loads(r.category_counts))
    summary = Table(title=f"cache {store.root}")
    for col in ("source", "clips", "keyframes", "ego poses", "agents", "map elements", "duration"):
        summary.add_column(col, justify="left" if col == "source" else "right")
    total = {"clips": 0.0, "frames": 0.0, "poses": 0.0, "agents": 0.0, "map": 0.0, "seconds": 0.0}
    for source, s in sorted(by_source.items()):
        summary.add_row(source, f"{s['clips']:.0f}", f"{s['frames']:.0f}", f"{s['poses']:.0f}",
                        f"{s['agents']:.0f}", f"{s['map']:.0f}", f"{s['seconds'] / 60:.1f} min")
        for k in total:
            total[k] += s[k]
    if len(by_source) > 1:
        summary.add_row("[bold]all", *(f"{total[k]:.0f}" for k in ("clips", "frames", "poses", "agents", "map")),
                        f"{total['seconds'] / 60:.1f} min")
    per_class = Table(title="agents per class")
    per_class.add_column("class")
    per_class.add_column("boxes", justify="right")
    for cls, n in sorted(classes.items(), key=lambda kv: (-kv[1], kv[0])):
        per_class.add_row(cls, str(n))
    return summary, per_class


@handle_errors
def info(cache: CacheArg) -> None:
    """Summarise a cache: clips, keyframes, agents per class, duration, per source."""
    store = ClipStore(cache)
    for table in info_tables(store):
        out.print(table)


@handle_errors
def validate(cache: CacheArg) -> None:
    """Check a cache: orphan/missing files, checksums, schema versions, and every clip's data-model rules.

    Prints one line per finding with its rule id; exits 1 if anything is wrong.
    """
    findings, n = validate_cache(str(cache))
    for f in findings:
        err.print(str(f), highlight=False, soft_wrap=True, markup=False)
    if findings:
        rules = Counter(f.rule for f in findings)
        err.print(f"{len(findings)} problem(s) in {cache}: " + ", ".join(f"{r} x{c}" for r, c in sorted(rules.items())),
                  markup=False)
        raise typer.Exit(EXIT_CHECK_FAILED)
    out.print(f"ok: {n} clip(s) in {cache} pass every check", markup=False)


@handle_errors
def export(
    cache: CacheArg,
    table: Annotated[str, typer.Option(help=f"Which table: {', '.join(TABLES)}.")],
    out_path: Annotated[Path, typer.Option("--out", help="Output parquet file.")],
) -> None:
    """Export one flat parquet table (world frame, metres, radians, nanoseconds); see the README for columns."""
    if table not in TABLES:
        raise typer.BadParameter(f"choose one of {', '.join(TABLES)}", param_hint="--table")
    store = ClipStore(cache)
    check_output_file(out_path, "--out")
    with writing(out_path, "--out"):
        n = export_table(store, table, out_path)
    out.print(f"wrote {n} rows to {out_path}", markup=False)
