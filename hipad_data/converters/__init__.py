"""Source converters (``list_units(...) -> units``, ``convert(unit) -> Clip``) and the driver that runs them into a
cache. Sources by name: :data:`CONVERTERS` (``nuscenes``, ``bench2drive``, ``mcap``, ``ros``)::

    from hipad_data.converters import converter, run_conversion
    src = converter("nuscenes")
    run_conversion(src.convert, src.list_units("/data/nuscenes", "v1.0-mini"), "cache/")

The names are imported lazily, so importing one source's module does not import every other source.
"""

from __future__ import annotations

from hipad_data._lazy import lazy_exports

_EXPORTS = {
    **dict.fromkeys(("CONVERTERS", "Source", "converter", "register"), "hipad_data.converters.registry"),
    **dict.fromkeys(("ConversionReport", "UnitFailure", "WorkUnit", "run_conversion"), "hipad_data.converters.driver"),
    "Converted": "hipad_data.converters.side_files",
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__all__ = sorted(_EXPORTS)
