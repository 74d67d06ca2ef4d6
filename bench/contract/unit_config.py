"""The unit's configuration as the contract carries it: HC_CONFIG out, HC_CONFIG_REPORT back.

Names as scenario files say them (lower case, the DBC's VAL_ tables); the sample
period in us, the integrator LSB in deg (carried in steps of 1e-7 deg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from bench.contract import dbc
from bench.contract.names import ALGORITHM, ARITHMETIC, ROUNDING
from bench.units import round_away

#: HC_MAX_RATE_DEG_S of firmware_stub/include/hc_core.h: counts moving faster are a corrupted frame.
UNIT_MAX_RATE_DEG_S = 1000.0


def carried_lsb_deg(lsb_deg: float) -> float:
    """The integrator LSB as HC_CONFIG carries it (in its signal's steps of 1e-7 deg): what the unit is told,
    and so what the bench's integrators must count with (a scenario's LSB is rounded to it once, on load)."""
    step = dbc.load().get_message_by_name("HC_CONFIG").get_signal_by_name("INTEG_LSB").scale
    return float(round_away(lsb_deg / step) * step)


@dataclass(frozen=True)
class UnitConfig:
    sample_period_us: int
    lsb_deg: float
    algorithm: str = "second_order"
    arithmetic: str = "double"
    rounding: str = "nearest"
    orthonormalize: bool = False
    update_divider: int = 1
    count_correction: bool = False  # read the counts 1/2 LSB ahead in the direction of each axis's last pulse

    def signals(self) -> dict[str, float]:
        """The HC_CONFIG signals (physical values, as cantools encodes them)."""
        return {
            "SAMPLE_PERIOD": self.sample_period_us,
            "INTEG_LSB": carried_lsb_deg(self.lsb_deg),
            "ALGORITHM": ALGORITHM.value(self.algorithm),
            "ARITHMETIC": ARITHMETIC.value(self.arithmetic),
            "ROUNDING": ROUNDING.value(self.rounding),
            "ORTHONORMALIZE": int(self.orthonormalize),
            "UPDATE_DIVIDER": self.update_divider,
            "COUNT_CORRECTION": int(self.count_correction),
        }

    def mismatches(self, report: dict[str, float] | None) -> list[str]:
        """What an HC_CONFIG_REPORT says that differs from this configuration, e.g. "ALGORITHM 1 (want 2)"."""
        got = report or {}
        return [
            f"{k} {got.get(k)} (want {v})"
            for k, v in self.signals().items()
            if not math.isclose(got.get(k, math.nan), v, abs_tol=1e-9)
        ]

    def core_args(self) -> tuple[int, float, int, int, int, int, int, int]:
        """The arguments of ``hc_configure`` (hc_config_t), in its field order; the LSB in rad as carried."""
        s = self.signals()
        lsb_rad = carried_lsb_deg(self.lsb_deg) / (180.0 / math.pi)  # as the unit decodes it
        return (
            int(s["SAMPLE_PERIOD"]),
            lsb_rad,
            int(s["ALGORITHM"]),
            int(s["ARITHMETIC"]),
            int(s["ROUNDING"]),
            int(s["ORTHONORMALIZE"]),
            int(s["UPDATE_DIVIDER"]),
            int(s["COUNT_CORRECTION"]),
        )


#: What a unit runs from power-on until an HC_CONFIG is accepted (docs/CONTRACT.md, modes): the report's
#: program, 10-ms samples through 0.06-deg integrators, the second-order update in double precision.
POWER_ON = UnitConfig(sample_period_us=10000, lsb_deg=0.06)
