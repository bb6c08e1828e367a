"""hipad-data: unified clip cache, HiP-AD planning ground truth and exact driving metrics."""

from hipad_data.version import __version__

__all__ = ["__version__"]
