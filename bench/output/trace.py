"""The trace of a run: every frame both ways, as a candump log (``STEM.log``) and Vector ASC (``STEM.asc``).

Timestamps are the frames' epoch seconds, to the microsecond (what the live
monitor judged with, so ``bench replay`` sees the same). Events the bench notes
(faults it injected) go to the ASC file's comments; a candump log has none.
"""

from __future__ import annotations

from pathlib import Path

import can


class Trace(can.Listener):
    """Writes every frame to a candump log and an ASC file; closed whatever happens to the run."""

    def __init__(self, stem: Path) -> None:
        stem.parent.mkdir(parents=True, exist_ok=True)
        self.paths = [stem.with_suffix(".log"), stem.with_suffix(".asc")]
        self._log = can.CanutilsLogWriter(str(self.paths[0]), channel="can0")
        self._asc = can.ASCWriter(str(self.paths[1]))
        self.frames = 0

    def on_message_received(self, msg: can.Message) -> None:
        self.frames += 1
        self._log.on_message_received(msg)
        self._asc.on_message_received(msg)
        if self.frames % 2000 == 0:
            self._log.file.flush()
            self._asc.file.flush()

    def note(self, text: str, t_s: float) -> None:
        """An event in the trace (the ASC file's comments)."""
        self._asc.log_event(text, t_s)

    def stop(self) -> None:
        self._log.stop()
        self._asc.stop()
