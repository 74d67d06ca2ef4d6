"""The errors of the rate sensors a scenario states (SPEC 4), per body axis; the models that apply
them are :mod:`bench.stimulus.sensors`. Units as named: deg/h, deg/s, g; scale factors are ratios."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class SensorErrors:
    """The errors of one axis's rate sensor and transducer."""

    bias_deg_h: float = 0.0
    bias_drift_deg_h_h: float = 0.0  # the bias changes by this per hour (SPEC 4: 9 deg/h/h)
    scale_factor: float = 1.0  # 1.02 = 2 % high
    asymmetry: float = 0.0  # positive rates x (1 + a/2), negative x (1 - a/2): a = 0.01 is a 1 % mismatch
    nonlinearity: float = 0.0  # scale factor x (1 + n |rate| / full scale)
    full_scale_deg_s: float = 40.0  # SPEC 1: 40 deg/s maximum rate
    hysteresis_deg_s: float = 0.0  # width of the play between true and reported rate
    cross_axis: tuple[float, float, float] = (0.0, 0.0, 0.0)  # sensitivity to rates about x, y, z (own axis ignored)
    g_sensitivity_deg_h_g: tuple[float, float, float] = (0.0, 0.0, 0.0)  # bias per g of specific force along x, y, z
    arw_deg_rt_h: float = 0.0  # angle random walk

    @property
    def linear_only(self) -> bool:
        return self.asymmetry == 0.0 and self.nonlinearity == 0.0 and self.hysteresis_deg_s == 0.0


@dataclass(frozen=True)
class Vibration:
    """Two-axis quadrature angular vibration seen by the sensors only: a sin(w t), a cos(w t) about two axes."""

    amplitude_deg: float = 0.0
    frequency_hz: float = 0.0
    axes: tuple[int, int] = (0, 1)


@dataclass(frozen=True)
class SensorModel:
    axes: tuple[SensorErrors, SensorErrors, SensorErrors] = (SensorErrors(), SensorErrors(), SensorErrors())
    vibration: Vibration = field(default_factory=Vibration)
    seed: int = 0

    @property
    def perfect(self) -> bool:
        return all(a == SensorErrors() for a in self.axes) and self.vibration.amplitude_deg == 0.0
