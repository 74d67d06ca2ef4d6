"""The unit's error model identified from a run, with its uncertainty: what a rate table is for.

The unit's attitude error is the small rotation ``phi`` (NAV axes, rad) with C_unit = (I + [phi x]) C_truth,
from the unit's reported heading, pitch and roll. Each candidate fault of the unit's processing makes phi
grow in a way of its own, a regressor (NAV 3-vectors over the samples), from the counts the unit was sent
(``dtheta``, body increments, rad) and the true attitude ``C`` (body -> NAV):

    bias about body i        b_i    sum over NAVIGATE of C[:, i] T                 (rad/s; said in deg/h)
    scale factor of axis i   s_i    sum of C[:, i] dtheta_i                        (said in %)
    misalignment i <- j      m_ij   sum of C[:, i] dtheta_j: axis i sees j's rate  (rad; said in deg)
    one sample late          l      -C dtheta of the sample itself                 (samples; +1 late)
    earth rate, vertical     e_v    (0, 0, Omega sin(lat) t): the heading's drift as a multiple of it
    earth rate, north        e_n    (Omega cos(lat) t, 0, 0)
    the attitude moving in a STOP, about body i: sum over STOP samples of C[:, i] T (rad/s; deg/h)

with an offset (the error NAVIGATE began with) always. They are fitted jointly by least squares; the model
is chosen by forward selection on BIC (the residuals are correlated in time, so the sample count is the
effective one, n (1 - rho) / (1 + rho) for their lag-1 autocorrelation rho, and so are the standard
errors). A parameter is stated only with its interval (2 standard errors) clear of zero; two regressors
this motion cannot tell apart (correlation past :data:`COLLINEAR`) make the finding **ambiguous**, naming
both; the design's condition number (columns scaled to unit norm) says how well the motion separates them
all. Large, discrete faults (the counts of two axes swapped, an axis's sign) are told first, by integrating
the counts as each would have them from the unit's own attitude and comparing.

Angles in rad inside, deg/h, % and deg in what is said.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from bench.stimulus.truth import euler_matrix, prefix_product, quat_to_mat, rotvec_to_quat
from bench.units import EARTH_RATE_RAD_S, FloatArray

if TYPE_CHECKING:
    from bench.judge.monitor import Monitor

AXES = "XYZ"
MAX_FIT = 20_000  # samples in the fit: a long run on an even subset (its residuals are correlated anyway)
CHUNK = 1 << 16
COLLINEAR = 0.99  # |correlation| past which two regressors are one to this motion
Z_INTERVAL = 2.0  # a parameter is said with its interval of 2 standard errors (95 %)
Z_STATED = 3.0  # and stated only where |value| > 3 (the residuals' correlation is only estimated)
FLOOR_DEG = 2e-3  # the unit's attitude this close to the counts' exact integration: nothing to identify
MIN_GAIN = 0.02  # a term is kept only where it takes at least 2 % off the residual sum of squares
DEG_H_PER_RAD_S = math.degrees(1.0) * 3600.0


@dataclass
class Term:
    name: str  # e.g. "bias_x", "scale_z", "misalign_y_z", "lag", "earth_vertical", "stop_bias_z"
    value: float  # in the regressor's own units (rad/s, ratio, rad, samples, multiples)
    se: float
    text: str = ""  # said in the field's units, with its interval

    @property
    def clear(self) -> bool:
        return abs(self.value) > Z_STATED * self.se


@dataclass
class Identified:
    terms: list[Term] = field(default_factory=list)
    ambiguous: list[str] = field(default_factory=list)
    condition: float = math.nan  # of every candidate's column over this motion
    rms_deg: float = math.nan  # the attitude error's rms about its start (what is to be explained)
    residual_rms_deg: float = math.nan  # and what the chosen model leaves
    samples: int = 0
    effective_samples: float = math.nan
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def error_rotation(c_unit: np.ndarray, c_truth: np.ndarray) -> np.ndarray:
    """phi (k, 3), rad: the small rotation from truth to the unit, C_unit = (I + [phi x]) C_truth."""
    e = np.einsum("kij,klj->kil", c_unit, c_truth)
    s = 0.5 * (e - np.swapaxes(e, 1, 2))
    return np.stack((s[:, 2, 1], s[:, 0, 2], s[:, 1, 0]), axis=1)


def increments_rad(monitor: Monitor) -> np.ndarray:
    """(n + 1, 3): each sample's counts since the one before, rad, as the unit was sent them (0 for sample 0)."""
    r = monitor.stim.readings.astype(np.int64)
    d = (np.diff(r, axis=0) + 32768) % 65536 - 32768
    lsb_rad = math.radians(monitor.stim.scenario.lsb_deg)
    return np.vstack((np.zeros((1, 3)), d * lsb_rad))


def candidate_names() -> list[str]:
    names = [f"bias_{a.lower()}" for a in AXES] + [f"scale_{a.lower()}" for a in AXES]
    names += [f"misalign_{AXES[i].lower()}_{AXES[j].lower()}" for i in range(3) for j in range(3) if i != j]
    return names + ["lag", "earth_vertical", "earth_north"] + [f"stop_bias_{a.lower()}" for a in AXES]


def regressors(monitor: Monitor, k0: int, fit: np.ndarray, navigating: np.ndarray) -> dict[str, np.ndarray]:
    """Every candidate's regressor at the samples ``fit`` (each (len(fit), 3), NAV axes), summed from k0 on;
    ``navigating``: the samples the unit integrates (NAVIGATE; STOP holds the matrix)."""
    scn = monitor.stim.scenario
    dth = increments_rad(monitor)
    period = scn.sample_period_s
    n1 = monitor.stim.n + 1
    names = candidate_names()
    out = {name: np.zeros((fit.size, 3)) for name in names}
    running = {name: np.zeros(3) for name in names if name not in ("lag", "earth_vertical", "earth_north")}
    pos = 0
    for a in range(k0, n1, CHUNK):
        b = min(a + CHUNK, n1)
        c = monitor.stim.truth.mat_nb_at(slice(a, b))  # (m, 3, 3)
        d = dth[a:b].copy()
        if a == k0:
            d[0] = 0.0  # the first NAVIGATE sample's increment is ALIGN's baseline
        nav = navigating[a:b, None]
        stop = ~navigating[a:b, None]
        series: dict[str, np.ndarray] = {}
        for i in range(3):
            col = c[:, :, i]
            series[f"bias_{AXES[i].lower()}"] = col * period * nav
            series[f"stop_bias_{AXES[i].lower()}"] = col * period * stop
            for j in range(3):
                name = f"scale_{AXES[i].lower()}" if i == j else f"misalign_{AXES[i].lower()}_{AXES[j].lower()}"
                series[name] = col * d[:, j : j + 1] * nav
        here = fit[(fit >= a) & (fit < b)] - a
        for name, s in series.items():
            cum = np.cumsum(s, axis=0) + running[name]
            out[name][pos : pos + here.size] = cum[here]
            running[name] = cum[-1]
        lag = -np.einsum("kij,kj->ki", c, d)
        out["lag"][pos : pos + here.size] = lag[here]
        pos += here.size
    t_nav = np.cumsum(navigating[k0:].astype(float)) * period  # NAVIGATE's time: STOP holds the matrix
    t = t_nav[fit - k0]
    lat = math.radians(scn.latitude_deg)
    out["earth_vertical"][:, 2] = EARTH_RATE_RAD_S * math.sin(lat) * t
    out["earth_north"][:, 0] = EARTH_RATE_RAD_S * math.cos(lat) * t
    return out


@dataclass
class Model:
    """A fault model's parameters (the candidates' names: bias_x ... stop_bias_z; 0 where not in the model)."""

    values: dict[str, float] = field(default_factory=dict)

    def get(self, name: str) -> float:
        return self.values.get(name, 0.0)

    def counts(self, d: np.ndarray, navigating: np.ndarray, period_s: float) -> np.ndarray:
        """The increments (k, 3) as a unit with these faults reads them: (I + E) d + b T in NAVIGATE, and the
        STOP's own rate where it moves in one."""
        e = np.eye(3)
        for i in range(3):
            for j in range(3):
                name = f"scale_{AXES[i].lower()}" if i == j else f"misalign_{AXES[i].lower()}_{AXES[j].lower()}"
                e[i, j] += self.get(name)
        bias = np.array([self.get(f"bias_{a.lower()}") for a in AXES]) * period_s
        stop = np.array([self.get(f"stop_bias_{a.lower()}") for a in AXES]) * period_s
        nav = navigating[:, None]
        out: FloatArray = np.where(nav, d @ e.T + bias, stop)
        return out


def observed_bias(monitor: Monitor) -> np.ndarray:
    """(n + 1, 3) rad/s: the bias a correct unit removes at each sample, from the counts it was sent: where the
    scenario asks for BIAS, the mean rate ALIGN's window observed net of the earth rate in body axes (the
    contract's BIAS), refreshed by each STOP's window; 0 elsewhere (the rate of BIAS_AND_RATE is not
    modelled: its bias part is)."""
    scn = monitor.stim.scenario
    out = np.zeros((monitor.stim.n + 1, 3))
    if scn.bias_estimation == "none":
        return out
    d = increments_rad(monitor)
    lat = math.radians(scn.latitude_deg)
    omega = EARTH_RATE_RAD_S * np.array([math.cos(lat), 0.0, -math.sin(lat)])
    current = np.zeros(3)
    for mode, a, b in monitor.stim.phases():
        if mode in ("ALIGN", "STOP") and b > a:
            c = monitor.stim.truth.mat_nb_at(slice(a, a + 1))[0]  # standing still: the body's attitude
            span = (b - a) * scn.sample_period_s  # from the window's baseline sample to its last
            current = d[a + 1 : b + 1].sum(axis=0) / span - c.T @ omega
        else:
            out[a : b + 1] = current
    return out


def reference(
    monitor: Monitor,
    k0: int,
    at: np.ndarray,
    navigating: np.ndarray,
    model: Model | None = None,
    d: np.ndarray | None = None,
) -> np.ndarray:
    """The attitude (body -> NAV) at the samples ``at`` (>= k0) of a unit that integrates the counts exactly,
    with ``model``'s faults: from the unit's own attitude at k0, each sample's increment (as the faults read
    it) an exact rotation, STOP holding the matrix, the NAV frame turned back by the earth's rate over
    NAVIGATE's time (and by the model's earth-rate errors), each reply ``lag`` samples behind. ``d``: the
    increments (n + 1, 3), rad (default: as the unit was sent them). The integrators' quantization is in the
    counts: against this, a correct unit's error is its algorithm's and arithmetic's alone."""
    model = model or Model()
    scn = monitor.stim.scenario
    last = int(at[-1]) + 1
    d = (increments_rad(monitor) if d is None else d)[k0:last] - observed_bias(monitor)[k0:last] * scn.sample_period_s
    seen = model.counts(d, navigating[k0:last], scn.sample_period_s)
    seen[0] = 0.0  # NAVIGATE's first sample: its increment is ALIGN's baseline
    q = prefix_product(rotvec_to_quat(seen))
    lag = model.get("lag")
    shift = round(lag)
    idx = np.clip(at - k0 - shift, 0, None)
    body = quat_to_mat(q[idx])
    c0 = euler_matrix(
        np.radians(monitor.heading_deg[k0]), np.radians(monitor.pitch_deg[k0]), np.radians(monitor.roll_deg[k0])
    )
    lat = math.radians(scn.latitude_deg)
    omega = EARTH_RATE_RAD_S * np.array([math.cos(lat), 0.0, -math.sin(lat)])
    t = np.cumsum(navigating[k0:last].astype(float))[idx] * scn.sample_period_s
    wrong = EARTH_RATE_RAD_S * np.array(
        [model.get("earth_north") * math.cos(lat), 0.0, model.get("earth_vertical") * math.sin(lat)]
    )
    turn = quat_to_mat(rotvec_to_quat(np.outer(t, wrong - omega)))
    c = np.einsum("kij,jl,klm->kim", turn, c0, body)
    frac = lag - shift
    if frac:  # a lag between whole samples: the rest linear, as its regressor has it
        step = -np.einsum("kij,kj->ki", monitor.stim.truth.mat_nb_at(at), increments_rad(monitor)[at])
        c = np.einsum("kij,kjl->kil", _small(frac * step), c)
    return np.asarray(c)


def gap_allowance(monitor: Monitor, nav: np.ndarray, lost: set[int]) -> tuple[float, float]:
    """What lost samples cost a correct unit, deg (heading, tilt): the counts of a gap come with the next
    sample, and the contract has the unit spread them evenly over the gap's periods; the path they took is
    lost. The largest difference, at the replies of ``nav``, between the counts' exact integration with each
    gap spread so and without. A run's heading and tilt limits are widened by it."""
    k = np.flatnonzero(nav & np.isfinite(monitor.heading_deg) & np.isfinite(monitor.pitch_deg))
    gone = np.array(sorted(x for x in lost if k.size and x > k[0]), dtype=np.int64)
    if k.size < 2 or gone.size == 0:
        return 0.0, 0.0
    navigating = np.zeros(monitor.stim.n + 1, dtype=bool)
    for mode, a, b in monitor.stim.phases():
        navigating[a : b + 1] = mode == "NAVIGATE"
    d = increments_rad(monitor)
    spread = d.copy()
    for run in np.split(gone, np.flatnonzero(np.diff(gone) != 1) + 1):
        a, c = int(run[0]), min(int(run[-1]) + 1, monitor.stim.n)
        spread[a : c + 1] = d[a : c + 1].sum(axis=0) / (c - a + 1)
    k0 = int(k[0])
    exact = reference(monitor, k0, k, navigating, d=d)
    gapped = reference(monitor, k0, k, navigating, d=spread)
    heading = np.abs(
        np.degrees(np.arctan2(gapped[:, 1, 0], gapped[:, 0, 0]) - np.arctan2(exact[:, 1, 0], exact[:, 0, 0]))
    )
    heading = np.minimum(heading, 360.0 - heading)
    down_g, down_e = gapped[:, 2, :], exact[:, 2, :]
    tilt = np.degrees(np.arccos(np.clip(np.einsum("kj,kj->k", down_g, down_e), -1.0, 1.0)))
    return float(heading.max()), float(tilt.max())


def _small(phi: np.ndarray) -> np.ndarray:
    """I + [phi x], re-orthonormalised as a rotation (k, 3, 3)."""
    return quat_to_mat(rotvec_to_quat(phi))


def _flat(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=float).reshape(-1)


def _fit(y: np.ndarray, cols: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, float]:
    a = np.stack(cols, axis=1)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    resid = y - a @ coef
    return coef, resid, float(resid @ resid)


def _rho(resid: np.ndarray, m: int) -> float:
    """The residuals' lag-1 autocorrelation, per NAV axis (stacked as (m, 3)), the largest."""
    r = resid.reshape(m, 3)
    out = 0.0
    for ax in range(3):
        x = r[:, ax] - r[:, ax].mean()
        den = float(x @ x)
        if den > 0 and m > 2:
            out = max(out, float(x[1:] @ x[:-1]) / den)
    return min(out, 0.999)


def _bic(rss: float, n_eff: float, p: int, n: int) -> float:
    return n_eff * math.log(max(rss, 1e-300) / n) + p * math.log(max(n_eff, 2.0))


def _centered(x: np.ndarray, m: int) -> np.ndarray:
    r = x.reshape(m, 3)
    return _flat(r - r.mean(axis=0))


@dataclass
class _Problem:
    """One run's identification: the samples fitted, the candidates' regressors, how to make the residual."""

    monitor: Monitor
    k0: int
    fit: np.ndarray
    navigating: np.ndarray
    c_unit: np.ndarray
    cols: dict[str, np.ndarray]  # name: regressor, stacked (3m,)
    offset: list[np.ndarray]

    def residual(self, model: Model) -> np.ndarray:
        return _flat(error_rotation(self.c_unit, reference(self.monitor, self.k0, self.fit, self.navigating, model)))

    def solve(self, chosen: list[str], rounds: int = 4) -> tuple[Model, np.ndarray, float, np.ndarray]:
        """The chosen terms fitted by Gauss-Newton: the regressors the Jacobian, the reference re-integrated
        with the faults each round. Returns the model, its residual, rss and the coefficient covariance's
        unscaled part (A^T A)^-1 with the offset first."""
        model = Model({c: 0.0 for c in chosen})
        a = np.stack(self.offset + [self.cols[c] for c in chosen], axis=1)
        pinv = np.linalg.pinv(a.T @ a)
        for _ in range(rounds):
            y = self.residual(model)
            step = pinv @ (a.T @ y)
            for j, c in enumerate(chosen, start=3):
                model.values[c] += float(step[j])
            if float(np.max(np.abs(step[3:]), initial=0.0)) < 1e-12:
                break
        y = self.residual(model)
        _, resid, rss = _fit(y, self.offset)
        return model, resid, rss, pinv


def identify(monitor: Monitor, nav: np.ndarray) -> Identified:
    """The unit's error model over the replied samples of ``nav`` (NAVIGATE and STOP), chosen by BIC."""
    k = np.flatnonzero(nav & np.isfinite(monitor.pitch_deg) & np.isfinite(monitor.heading_deg))
    if k.size < 50:
        return Identified(note="too few replies in NAVIGATE to identify a model")
    fit = k[:: max(1, k.size // MAX_FIT)]
    k0 = int(k[0])
    navigating = np.zeros(monitor.stim.n + 1, dtype=bool)
    for mode, a, b in monitor.stim.phases():
        navigating[a : b + 1] = mode == "NAVIGATE"
    c_unit = euler_matrix(
        np.radians(monitor.heading_deg[fit]), np.radians(monitor.pitch_deg[fit]), np.radians(monitor.roll_deg[fit])
    )
    m = fit.size
    cand = regressors(monitor, k0, fit, navigating)
    offset = [_flat(np.tile(np.eye(3)[ax], (m, 1))) for ax in range(3)]
    cols = {name: _flat(v) for name, v in cand.items() if float(np.abs(v).max()) > 0}
    prob = _Problem(monitor, k0, fit, navigating, c_unit, cols, offset)
    y = prob.residual(Model())
    out = Identified(samples=m)
    _, _, rss0 = _fit(y, offset)
    n = y.size
    out.rms_deg = math.degrees(math.sqrt(rss0 / n))
    centered = {name: _centered(v, m) for name, v in cols.items()}
    live = {name: v / float(np.linalg.norm(v)) for name, v in centered.items() if float(np.linalg.norm(v)) > 0}
    if live:
        out.condition = float(np.linalg.cond(np.stack(list(live.values()), axis=1)))
    if out.rms_deg < FLOOR_DEG:
        out.residual_rms_deg = out.rms_deg
        out.note = (
            f"the unit's attitude follows the counts it was sent (rms {out.rms_deg:.2g} deg from their exact "
            "integration): no fault of its processing to identify"
        )
        return out
    chosen = _select(y, offset, cols, live, m)
    model, resid, rss, pinv = prob.solve(chosen)
    # what is stated: parameters clear of zero whose part of the error is past the floor, refitted without the rest
    rho = _rho(resid, m)
    sigma2 = rss / max(n - 3 - len(chosen), 1) * (1 + rho) / (1 - rho)
    keep = [
        c
        for j, c in enumerate(chosen, start=3)
        if abs(model.get(c)) > Z_STATED * math.sqrt(max(sigma2 * pinv[j, j], 0.0))
        and math.degrees(abs(model.get(c)) * float(np.linalg.norm(cols[c])) / math.sqrt(n)) > FLOOR_DEG
    ]
    if keep != chosen:
        chosen = keep
        model, resid, rss, pinv = prob.solve(chosen)
        rho = _rho(resid, m)
        sigma2 = rss / max(n - 3 - len(chosen), 1) * (1 + rho) / (1 - rho)
    out.effective_samples = n * (1 - rho) / (1 + rho)
    out.residual_rms_deg = math.degrees(math.sqrt(rss / n))
    for j, name in enumerate(chosen, start=3):
        term = Term(name, model.get(name), math.sqrt(max(sigma2 * pinv[j, j], 0.0)))
        term.text = say(term)
        out.terms.append(term)
        twins = [
            (o, float(live[name] @ live[o])) for o in live if o != name and abs(float(live[name] @ live[o])) > COLLINEAR
        ]
        if twins:
            other, corr = max(twins, key=lambda x: abs(x[1]))
            alt, *_ = prob.solve([other if c == name else c for c in chosen])
            instead = Term(other, alt.get(other), term.se * abs(alt.get(other) / term.value) if term.value else 0.0)
            out.ambiguous.append(
                f"{term.text}, or {say(instead)}: this motion cannot tell them apart (correlation {corr:.3f}); "
                "run scenarios/identify.toml"
            )
    if not out.terms:
        out.note = f"no candidate fault explains the error (rms {out.rms_deg:.3g} deg from the counts' integration)"
    return out


def _select(
    y: np.ndarray, offset: list[np.ndarray], cols: dict[str, np.ndarray], live: dict[str, np.ndarray], m: int
) -> list[str]:
    """Forward selection on BIC (the effective sample count of the residuals' correlation): the term that
    lowers it most, each round, while one does and takes at least MIN_GAIN off the residual."""
    chosen: list[str] = []
    n = y.size
    while True:
        base = offset + [cols[c] for c in chosen]
        _, resid, rss = _fit(y, base)
        if math.degrees(math.sqrt(rss / n)) < FLOOR_DEG:
            return chosen
        rho = _rho(resid, m)
        n_eff = n * (1 - rho) / (1 + rho)
        bic = _bic(rss, n_eff, len(base), n)
        best: tuple[float, str] | None = None
        for name in live:
            if name in chosen:
                continue
            _, _, rss2 = _fit(y, [*base, cols[name]])
            b2 = _bic(rss2, n_eff, len(base) + 1, n)
            if rss2 <= (1 - MIN_GAIN) * rss and b2 < bic and (best is None or b2 < best[0]):
                best = (b2, name)
        if best is None:
            return chosen
        chosen.append(best[1])


def label(name: str) -> str:
    parts = name.split("_")
    if parts[0] == "bias":
        return f"a bias about body {parts[1].upper()}"
    if parts[0] == "scale":
        return f"a {parts[1].upper()} scale factor"
    if parts[0] == "misalign":
        return f"a misalignment of {parts[1].upper()} about {parts[2].upper()}"
    if parts[0] == "stop":
        return f"the attitude moving about body {parts[2].upper()} in STOP"
    if name == "lag":
        return "a reply lag"
    return {"earth_vertical": "an earth-rate error about the vertical", "earth_north": "a north earth-rate error"}[name]


def say(t: Term) -> str:
    """One identified parameter in the field's units, with its 2-sigma interval."""
    v, e = t.value, Z_INTERVAL * t.se
    kind = t.name.split("_")[0]
    if kind == "bias":
        return f"{label(t.name)} {v * DEG_H_PER_RAD_S:+.3f} deg/h +- {e * DEG_H_PER_RAD_S:.3f} deg/h"
    if kind == "stop":
        return (
            f"{label(t.name)} {v * DEG_H_PER_RAD_S:+.3f} deg/h +- {e * DEG_H_PER_RAD_S:.3f} deg/h: "
            "a unit in STOP holds its matrix; this one navigated through the stop"
        )
    if kind == "scale":
        return f"{label(t.name)} {v * 100:+.3f} % +- {e * 100:.3f} %"
    if kind == "misalign":
        i, j = t.name[9].upper(), t.name[11].upper()
        share = f"(axis {i} sees that share of {j}'s rate)"
        return f"{label(t.name)} {math.degrees(v):+.4f} deg +- {math.degrees(e):.4f} deg {share}"
    if t.name == "lag":
        whole = round(v)
        if whole and abs(v - whole) < max(e, 0.05):
            when = "behind" if whole > 0 else "ahead of"
            return (
                f"the replies lag truth by {whole} sample{'s' if abs(whole) != 1 else ''}: each reply is the attitude "
                f"{abs(whole)} sample{'s' if abs(whole) != 1 else ''} {when} the sample it names ({v:+.3f} +- {e:.3f})"
            )
        return f"the replies lag truth by {v:+.3f} samples +- {e:.3f} (+1: each reply is the sample before's attitude)"
    if t.name == "earth_vertical":
        what = {
            -2: ": earth rate added instead of removed",
            -1: ": earth rate not removed",
            1: ": earth rate removed twice",
        }
        return f"{label(t.name)}: the heading drifts {v:+.3f} x Omega sin(latitude) +- {e:.3f}" + what.get(
            round(v) if abs(v - round(v)) < max(e, 0.1) else 0, ""
        )
    return f"{label(t.name)}: {v:+.3f} x Omega cos(latitude) about north +- {e:.3f}"


def permuted(monitor: Monitor, nav: np.ndarray, max_samples: int = 6000) -> list[str]:
    """A discrete fault of the counts (two axes swapped, an axis's sign): the counts integrated as each would
    have them, from the unit's own attitude at NAVIGATE's first reply, against the unit's replies over the
    first ``max_samples`` of NAVIGATE; said where one fits far better than the counts as sent."""
    k = np.flatnonzero(nav & np.isfinite(monitor.pitch_deg) & np.isfinite(monitor.heading_deg))
    if k.size < 50:
        return []
    k0 = int(k[0])
    k1 = min(int(k[-1]), k0 + max_samples)
    seg = k[(k >= k0) & (k <= k1)]
    d = increments_rad(monitor)[k0 + 1 : k1 + 1]
    c0 = euler_matrix(
        np.radians(monitor.heading_deg[k0 : k0 + 1]),
        np.radians(monitor.pitch_deg[k0 : k0 + 1]),
        np.radians(monitor.roll_deg[k0 : k0 + 1]),
    )[0]
    c_unit = euler_matrix(
        np.radians(monitor.heading_deg[seg]), np.radians(monitor.pitch_deg[seg]), np.radians(monitor.roll_deg[seg])
    )
    scn = monitor.stim.scenario
    lat = math.radians(scn.latitude_deg)
    omega_n = EARTH_RATE_RAD_S * np.array([math.cos(lat), 0.0, -math.sin(lat)])

    def misfit(counts: np.ndarray) -> float:
        q = prefix_product(rotvec_to_quat(counts))
        body = np.concatenate((np.eye(3)[None], quat_to_mat(q)))  # rotation of the body since k0
        t = (np.arange(k1 - k0 + 1) * scn.sample_period_s)[seg - k0]
        nav_turn = quat_to_mat(rotvec_to_quat(-np.outer(t, omega_n)))  # the NAV frame turns with the earth
        c = np.einsum("kij,jl,klm->kim", nav_turn, c0, body[seg - k0])
        phi = error_rotation(c_unit, c)
        return float(np.sqrt(np.mean(np.sum(phi * phi, axis=1))))

    plain = misfit(d)
    if not plain > math.radians(0.5):  # the counts as sent explain the replies to half a degree: no such fault
        return []
    found = []
    for i in range(3):
        for j in range(i + 1, 3):
            swapped = d.copy()
            swapped[:, [i, j]] = swapped[:, [j, i]]
            found.append((misfit(swapped), f"the counts of {AXES[i]} and {AXES[j]} swapped"))
        flipped = d.copy()
        flipped[:, i] = -flipped[:, i]
        found.append((misfit(flipped), f"the sign of {AXES[i]}'s counts reversed"))
    best, what = min(found)
    if best < 0.05 * plain:
        return [
            f"{what}: the replies follow those counts to {math.degrees(best):.4f} deg rms over the first "
            f"{seg.size} samples of NAVIGATE, the counts as sent to {math.degrees(plain):.3f} deg"
        ]
    return []
