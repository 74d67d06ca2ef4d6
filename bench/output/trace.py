"""The trace of a run: every frame both ways, as a candump log (``STEM.log``), Vector ASC (``STEM.asc``)
and BLF (``STEM.blf``), all on the one channel name of the bus the run opened, so that can-utils
(``canplayer -I STEM.log``, ``log2asc``) and python-can's tools replay them as they are.

Timestamps are the frames' epoch seconds, to the microsecond (what the live monitor judged with, so
``bench replay`` sees the same). Events the bench notes (faults it injected) go to the ASC file's
comments; a candump log has none.
"""

from __future__ import annotations

import copy
from datetime import datetime
from pathlib import Path

import can


class ASCWriter(can.ASCWriter):
    """python-can's ASC writer with the milliseconds of its header dates zero-padded (python-can 4.6
    writes 12:00:00.73 for 12:00:00.073, which moves the measurement's start by up to 0.9 s)."""

    def _format_header_datetime(self, dt: datetime) -> str:
        return dt.strftime(f"%a %b %d %H:%M:%S.{dt.microsecond // 1000:03d} %Y")


class Trace(can.Listener):
    """Writes every frame to the three trace files; closed whatever happens to the run."""

    def __init__(self, stem: Path, channel: str = "can0") -> None:
        stem.parent.mkdir(parents=True, exist_ok=True)
        self.channel = channel
        self.paths = [stem.with_suffix(".log"), stem.with_suffix(".asc"), stem.with_suffix(".blf")]
        self._log = can.CanutilsLogWriter(str(self.paths[0]), channel=channel)
        self._asc = ASCWriter(str(self.paths[1]))
        self._blf = can.BLFWriter(str(self.paths[2]))
        self.frames = 0

    def on_message_received(self, msg: can.Message) -> None:
        self.frames += 1
        if msg.channel not in (None, self.channel):
            msg = copy.copy(msg)
            msg.channel = self.channel
        self._log.on_message_received(msg)
        self._asc.on_message_received(msg)
        self._blf.on_message_received(msg)
        if self.frames % 2000 == 0:
            self._log.file.flush()
            self._asc.file.flush()

    def note(self, text: str, t_s: float) -> None:
        """An event in the trace (the ASC file's comments)."""
        self._asc.log_event(text, t_s)

    def stop(self) -> None:
        self._log.stop()
        self._asc.stop()
        self._blf.stop()
