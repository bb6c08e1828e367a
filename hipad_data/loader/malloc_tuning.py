"""Keep glibc's malloc from handing each image's buffers back to the kernel (``DataLoader`` workers).

Decoding, resizing and flipping allocate about 2.5 MiB per camera image and free it right after. With glibc's
defaults (a dynamic mmap threshold that starts at 128 KiB, a trim threshold of twice it) a fresh process returns
that memory to the kernel after every image and faults it back in for the next one: about 270 minor page faults and
0.6 ms of system time per image on the development machine, a quarter of the loader's work. A worker process forked
from a main process that never decoded an image starts with those defaults. Raising both thresholds keeps the
freed buffers in the heap for reuse (bounded: at most the trim threshold stays unreturned).
"""

from __future__ import annotations

import ctypes
import platform
import sys

#: ``mallopt`` parameters (glibc ``malloc.h``).
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD_BYTES = 32 << 20
TRIM_THRESHOLD_BYTES = 64 << 20


def keep_freed_memory() -> bool:
    """Set glibc's mmap threshold to 32 MiB and its trim threshold to 64 MiB in this process; True when set (False
    on other C libraries and platforms, where nothing is changed)."""
    if not sys.platform.startswith("linux") or platform.libc_ver()[0] != "glibc":
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
        return bool(libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and \
            bool(libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))
    except (OSError, AttributeError):
        return False
