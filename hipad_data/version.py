"""Versions recorded in every file the toolkit writes."""

__version__ = "0.1.0"

#: Version of the per-clip Arrow file layout and of the cache index. Bump on any incompatible change.
CACHE_SCHEMA_VERSION = 1
