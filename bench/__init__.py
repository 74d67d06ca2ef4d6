"""Hardware-in-the-loop bench for strapdown heading computers over CAN.

The unit under test is the heading system of report HDL-CR-80-384-1; see
``../shared/SPEC.md``. Layers, each importing only those below it (an
import-linter contract in ``pyproject.toml``):

* :mod:`bench.cli`       the ``bench`` command, one file per subcommand; builds the buses
* :mod:`bench.apps`      a run and its files, replay, the studies, benchmarks, vectors
* :mod:`bench.output`    text, Markdown and JSON reports, traces, Rerun recordings
* :mod:`bench.judge`     the monitor (replies paired with truth) and the one verdict
* :mod:`bench.unit`      the C core in-process, and as a process
* :mod:`bench.loop`      clock, link, procedure and pacing, fault injection, the unit's status
* :mod:`bench.stimulus`  motion, truth, sensor models, integrators: scenario -> frames to send
* :mod:`bench.model`     scenario, fault plan and sensor-error types
* :mod:`bench.contract`  the DBC: codec, CRC, names of its value tables, the unit configuration
* :mod:`bench.errors`, :mod:`bench.units`, :mod:`bench.paths`  errors, units, where files are
"""

__version__ = "0.1.0"
