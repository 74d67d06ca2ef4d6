"""Hardware-in-the-loop bench for strapdown heading computers over CAN.

The unit under test is the heading system of report HDL-CR-80-384-1; see
``../shared/SPEC.md``. Modules, one thing each:

* :mod:`bench.units`       constants and conversions
* :mod:`bench.errors`      the error hierarchy
* :mod:`bench.dbc`         the DBC contract: database, CRC, sealed encode/decode
* :mod:`bench.scenario`    scenario TOML -> validated dataclasses
* :mod:`bench.motion`      rate-table emulator: scenario -> body rates and angles
* :mod:`bench.truth`       truth propagator: attitude and sensed increments
* :mod:`bench.integrator`  sensor errors and pulse-rebalanced integrators -> counts
* :mod:`bench.core`        the C core in-process (ctypes)
* :mod:`bench.transport`   CanLink: DBC-named frames over a python-can bus
* :mod:`bench.monitor`     pairs replies with truth, errors, summary, verdict
* :mod:`bench.viz`         Rerun recording and blueprint
* :mod:`bench.runner`      the procedure and pacing of a run over a bus
* :mod:`bench.cli`         the ``bench`` command
"""

__version__ = "0.1.0"
