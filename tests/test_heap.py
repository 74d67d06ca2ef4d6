"""The heap between a run's stages (bench.heap): a chunk's temporaries come from the heap again for the next
chunk, not faulted in afresh (glibc only)."""

from __future__ import annotations

import resource
import sys

import numpy as np
import pytest

from bench import heap


@pytest.mark.skipif(not sys.platform.startswith("linux") or heap._libc() is None, reason="glibc's malloc only")
def test_pooled_chunks_reuse_the_heap_not_fresh_pages() -> None:
    heap.large_blocks_pooled()
    chunk = 4 << 20  # a stimulus chunk's temporary: 4 MB, 1,024 pages

    def faults(times: int) -> int:
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        for _ in range(times):
            a = np.ones(chunk // 8)
            del a
        return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

    faults(2)  # the heap grown to hold one
    assert faults(20) < 2 * (chunk // 4096)  # twenty chunks: at most two chunks' pages faulted, not twenty's
    heap.trim()
