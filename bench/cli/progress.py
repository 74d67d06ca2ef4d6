"""Progress of long jobs on stderr, the one way the bench shows it: a tqdm bar, in place on a terminal and
a line every :data:`EVERY_S` otherwise (CI logs). The apps report progress through a callback (how many
done so far) and never write to stderr themselves."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Protocol

from tqdm import tqdm

EVERY_S = 5.0  # off a terminal: at most one line this often
tqdm.monitor_interval = 0  # no monitor thread: the bars are updated from the job's own thread


class Show(Protocol):
    def __call__(self, done: int, of: int | None = None) -> None: ...


class _Lines:
    """stderr for a bar off a terminal: each refresh a line of its own (a log has no carriage return)."""

    def write(self, text: str) -> int:
        line = text.replace("\r", "").strip("\n")
        if line.strip():
            sys.stderr.write(line + "\n")
        return len(text)

    def flush(self) -> None:
        sys.stderr.flush()


@contextmanager
def progress(total: int, label: str, unit: str = "sample", *, quiet: bool = False) -> Iterator[Show]:
    """A bar of ``total`` ``unit``s; yields what to call with the number done so far (and the total, where
    the job learns it only once begun)."""
    tty = sys.stderr.isatty()
    bar = tqdm(
        total=total,
        desc=label,
        unit=unit,
        file=sys.stderr if tty else _Lines(),
        disable=quiet,
        mininterval=0.5 if tty else EVERY_S,
        dynamic_ncols=tty,
        ncols=None if tty else 100,
        ascii=not tty,
    )

    def show(done: int, of: int | None = None) -> None:
        if of is not None and of != bar.total:
            bar.total = of
        if done > bar.n:
            bar.update(done - bar.n)

    try:
        yield show
    finally:
        bar.close()


def note(text: str) -> None:
    """One line of what the command is doing (preparation, a phase), flushed at once."""
    print(text, file=sys.stderr, flush=True)
