"""A progress line on stderr for long jobs (on a terminal)."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable


def progress(total: int, label: str) -> Callable[[int], None]:
    tty = sys.stderr.isatty()
    t0 = time.perf_counter()

    def show(k: int) -> None:
        if tty:
            rate = k / max(time.perf_counter() - t0, 1e-9)
            sys.stderr.write(f"\r{label}: sample {k}/{total} ({100 * k / total:.0f} %, {rate:.0f}/s)   ")
            sys.stderr.flush()

    return show
