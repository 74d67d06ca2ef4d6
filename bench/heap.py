"""Giving freed memory back to the system between the stages of a long run (glibc only; a no-op elsewhere).

From the stimulus on (:func:`large_blocks_pooled`), blocks up to 32 MB come from the heap and its free top
is kept (``M_TRIM_THRESHOLD``), not handed back at each free: glibc's own trim threshold (twice its mmap
threshold, and 128 kB once that is fixed) gave the top of the heap back after each chunk and faulted it
in again for the next, 370,000 page faults for a 3-hour run's stimulus, 40 % of its time (550,000 with the
mmap threshold fixed alone, which once cost a third of the lockstep speed in the VM), against 7,000 kept.
``trim()`` (``malloc_trim``) hands it back at the stages' ends. Once the samples are all in
(:func:`large_blocks_mapped`), for the summary and the files, each large temporary is a mapping of its
own, handed back as it is freed: the summary's peak is then what it holds at once, not the sum of what it
held (a 3-hour run's peak 17 MB lower).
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
        lib.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
        return lib
    except (OSError, AttributeError):  # not glibc
        return None


def trim() -> None:
    lib = _libc()
    if lib is not None:
        with contextlib.suppress(OSError):
            lib.malloc_trim(0)


M_TRIM_THRESHOLD = -1  # glibc's mallopt parameters
M_MMAP_THRESHOLD = -3
KEPT_FREE_BYTES = 256 << 20  # the heap's free top kept this large (trim() hands it back)
MAPPED_FROM_BYTES = 1 << 20  # blocks this large and larger each mapped of their own ...
POOLED_UP_TO_BYTES = 32 << 20  # ... until the next run, whose blocks up to glibc's own ceiling come from the heap


def _mallopt(param: int, size: int) -> None:
    lib = _libc()
    if lib is not None:
        with contextlib.suppress(OSError):
            lib.mallopt(param, size)


def _mmap_threshold(size: int) -> None:
    _mallopt(M_MMAP_THRESHOLD, size)


def large_blocks_mapped() -> None:
    """From now on every block of MAPPED_FROM_BYTES or more is mapped of its own, and unmapped when freed."""
    _mmap_threshold(MAPPED_FROM_BYTES)


def large_blocks_pooled() -> None:
    """Blocks up to POOLED_UP_TO_BYTES from the heap again (where glibc's threshold rises to in a long run:
    the next run in this process, a campaign's, loops as fast as the first), the heap's free top kept."""
    _mmap_threshold(POOLED_UP_TO_BYTES)
    _mallopt(M_TRIM_THRESHOLD, KEPT_FREE_BYTES)
