"""The unit as a process: the SocketCAN shell ``build/hc_unit CHANNEL``, started for a run and stopped
after it, and restarted (a power loss) by fault injection."""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from bench.errors import UnitError

_RUNNING: list[UnitProcess] = []  # the unit processes this bench has started and not yet stopped


def pids() -> list[int]:
    """The pids of the unit processes this bench started (the run's watchdog reads their waits for a CPU)."""
    return [u.proc.pid for u in _RUNNING if u.proc.poll() is None]


class UnitProcess:
    """The unit binary on a channel, which the bench can restart (fault injection)."""

    def __init__(self, exe: Path, channel: str) -> None:
        self.exe, self.channel = exe, channel
        self.restarts = 0
        self.proc = self._start()

    def _start(self) -> subprocess.Popen[bytes]:
        try:
            proc = subprocess.Popen([str(self.exe.resolve()), self.channel])
        except OSError as exc:
            raise UnitError(f"{self.exe}: cannot start the unit: {exc.strerror}") from exc
        time.sleep(0.05)
        if proc.poll() is not None:
            raise UnitError(f"{self.exe} {self.channel}: exited at once with status {proc.returncode}")
        return proc

    def alive(self) -> bool:
        return self.proc.poll() is None

    def restart(self) -> None:
        """Kill the unit (as a power loss would) and start it again."""
        self.proc.kill()
        self.proc.wait()
        self.proc = self._start()
        self.restarts += 1

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=3)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@contextmanager
def unit_process(path: str | None, channel: str) -> Iterator[UnitProcess | None]:
    """Start the C unit on ``channel`` for the duration of a run (if a path is given)."""
    if path is None:
        yield None
        return
    exe = Path(path)
    if not exe.exists():
        raise UnitError(f"{exe}: no such unit binary (run make)")
    unit = UnitProcess(exe, channel)
    _RUNNING.append(unit)
    try:
        yield unit
    finally:
        _RUNNING.remove(unit)
        unit.stop()
