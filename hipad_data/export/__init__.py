"""Exporters of a clip cache: flat parquet tables (``hipad-data export``) and Foxglove MCAP logs
(``hipad-data export-mcap``; needs the ``[mcap]`` extra at call time only)."""

from hipad_data.export.mcap import export_mcap, write_clip_mcap
from hipad_data.export.tables import SCHEMAS, TABLES, clip_table, export_table

__all__ = ["SCHEMAS", "TABLES", "clip_table", "export_mcap", "export_table", "write_clip_mcap"]
