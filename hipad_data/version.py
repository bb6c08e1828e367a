"""Versions recorded in every file the toolkit writes."""

__version__ = "0.1.0"

#: Version of the per-clip Arrow file layout and of the cache index. Bump on any incompatible change.
#: 2: the map gains the drivable_area, lane and intersection polygon layers (re-convert older caches).
CACHE_SCHEMA_VERSION = 2
