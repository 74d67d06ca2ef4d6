"""Progress of long jobs on stderr: a line that updates in place on a terminal, and a line every few
seconds otherwise (CI logs)."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

EVERY_S = 5.0  # off a terminal: at most one line this often


def progress(total: int, label: str) -> Callable[[int], None]:
    tty = sys.stderr.isatty()
    t0 = time.perf_counter()
    last = [t0]

    def show(k: int) -> None:
        now = time.perf_counter()
        rate = k / max(now - t0, 1e-9)
        line = f"{label}: sample {k}/{total} ({100 * k / max(total, 1):.0f} %, {rate:.0f}/s)"
        if tty:
            sys.stderr.write(f"\r{line}   ")
            sys.stderr.flush()
        elif now - last[0] >= EVERY_S:
            last[0] = now
            print(line, file=sys.stderr, flush=True)

    return show


def note(text: str) -> None:
    """One line of what the command is doing (preparation, a phase), flushed at once."""
    print(text, file=sys.stderr, flush=True)
