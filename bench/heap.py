"""Giving freed memory back to the system between the stages of a long run (glibc only; a no-op elsewhere).

glibc raises its mmap threshold to the size of each large block freed (up to 32 MB); after that a long
run's many-megabyte temporaries (the stimulus's chunks, the summary's series) come from the heap and stay
in the process when freed. ``trim()`` hands them back (``malloc_trim``): a 3-hour run peaks under 300 MB
instead of 340. Fixing the threshold instead (``mallopt``) costs a third of the lockstep speed in the VM.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import sys
from functools import cache


@cache
def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c") if sys.platform.startswith("linux") else None
    if name is None:
        return None
    try:
        lib = ctypes.CDLL(name)
        lib.malloc_trim.argtypes = [ctypes.c_size_t]
        return lib
    except (OSError, AttributeError):  # not glibc
        return None


def trim() -> None:
    lib = _libc()
    if lib is not None:
        with contextlib.suppress(OSError):
            lib.malloc_trim(0)
