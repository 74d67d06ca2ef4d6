"""Truth propagator: true attitude at every sample and the exact angle increments the sensors see.

Frames: ``mat_nb`` maps body (X fwd, Y right, Z down) to NAV (north, east,
down); quaternions are Hamilton [w, x, y, z] of the same rotation. Earth rate
in NAV is Omega (cos L, 0, -sin L). The motion of the scenario is relative to
NAV, so the attitude does not depend on earth rate; the sensors see the
inertial rate, the motion plus ``mat_nb^T`` times earth rate.

Method: substeps of at most 1.25 ms; on each a fourth-order Magnus step with
two Gauss points (phi = h/2 (w1 + w2) + sqrt(3)/12 h^2 w1 x w2); the
substep rotations are composed by a parallel prefix product (log2 n numpy
passes). The body-rate part of each increment is the closed-form integral of
:mod:`bench.stimulus.motion`; the earth-rate part is the trapezoid rule on the substeps.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from bench.model.scenario import Scenario
from bench.stimulus import motion
from bench.units import EARTH_RATE_RAD_S, RAD_PER_DEG, FloatArray

MAX_SUBSTEP_S = 1.25e-3


def qmul(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton product a * b of quaternion arrays (..., 4)."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def rotvec_to_quat(phi: FloatArray) -> FloatArray:
    """Rotation vectors (..., 3) to unit quaternions (..., 4)."""
    ang = np.linalg.norm(phi, axis=-1)
    half = 0.5 * ang
    small = ang < 1e-8
    k = np.where(small, 0.5 - ang**2 / 48.0, np.sin(half) / np.where(small, 1.0, ang))
    return np.concatenate((np.cos(half)[..., None], phi * k[..., None]), axis=-1)


def quat_to_mat(q: FloatArray) -> FloatArray:
    """Unit quaternions (..., 4) to rotation matrices (..., 3, 3)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty((*q.shape[:-1], 3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - w * z)
    m[..., 0, 2] = 2 * (x * z + w * y)
    m[..., 1, 0] = 2 * (x * y + w * z)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - w * x)
    m[..., 2, 0] = 2 * (x * z - w * y)
    m[..., 2, 1] = 2 * (y * z + w * x)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def mat_to_quat(m: FloatArray) -> FloatArray:
    """Rotation matrices (..., 3, 3) to unit quaternions (..., 4), w >= 0: Shepperd's method (each from the
    largest of 4 w^2, 4 x^2, 4 y^2, 4 z^2, so no division is by a small number)."""
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    d21, d02, d10 = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    s01, s02, s12 = m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1]
    four = np.stack((1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22), axis=-1)
    pick = np.argmax(four, axis=-1)
    big = np.sqrt(np.maximum(np.take_along_axis(four, pick[..., None], axis=-1)[..., 0], 0.0))  # 2 |q_pick|
    cand = np.stack(
        (
            np.stack((big, d21 / big, d02 / big, d10 / big), axis=-1),
            np.stack((d21 / big, big, s01 / big, s02 / big), axis=-1),
            np.stack((d02 / big, s01 / big, big, s12 / big), axis=-1),
            np.stack((d10 / big, s02 / big, s12 / big, big), axis=-1),
        ),
        axis=-2,
    )
    q = 0.5 * np.take_along_axis(cand, pick[..., None, None], axis=-2)[..., 0, :]
    return np.asarray(np.where(q[..., :1] < 0, -q, q))


def quat_to_mat_rows(q: FloatArray, rows: tuple[int, ...]) -> FloatArray:
    """Rows ``rows`` of :func:`quat_to_mat` (..., len(rows), 3), the same numbers, the others not made (the
    heading needs the first two, the vertical the third)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty((*q.shape[:-1], len(rows), 3))
    for i, row in enumerate(rows):
        if row == 0:
            m[..., i, 0] = 1 - 2 * (y * y + z * z)
            m[..., i, 1] = 2 * (x * y - w * z)
            m[..., i, 2] = 2 * (x * z + w * y)
        elif row == 1:
            m[..., i, 0] = 2 * (x * y + w * z)
            m[..., i, 1] = 1 - 2 * (x * x + z * z)
            m[..., i, 2] = 2 * (y * z - w * x)
        else:
            m[..., i, 0] = 2 * (x * z - w * y)
            m[..., i, 1] = 2 * (y * z + w * x)
            m[..., i, 2] = 1 - 2 * (x * x + y * y)
    return m


def euler_to_quat(heading_rad: float, pitch_rad: float, roll_rad: float) -> FloatArray:
    """Body -> NAV quaternion of C = Rz(heading) Ry(pitch) Rx(roll)."""

    def axis(i: int, a: float) -> FloatArray:
        q = np.zeros(4)
        q[0], q[1 + i] = math.cos(a / 2), math.sin(a / 2)
        return q

    return qmul(qmul(axis(2, heading_rad), axis(1, pitch_rad)), axis(0, roll_rad))


def prefix_product(dq: FloatArray) -> FloatArray:
    """Running products dq[0] * dq[1] * ... * dq[j] for every j (Hillis-Steele scan)."""
    p = np.array(dq, dtype=np.float64, copy=True)
    d = 1
    while d < len(p):
        p[d:] = qmul(p[:-d], p[d:])
        d *= 2
    return p


def attitude_angles(mat_nb: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(heading, pitch, roll) in rad of matrices (..., 3, 3): atan2(C21, C11), asin(-C31), atan2(C32, C33)."""
    heading = np.arctan2(mat_nb[..., 1, 0], mat_nb[..., 0, 0])
    pitch = np.arcsin(np.clip(-mat_nb[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(mat_nb[..., 2, 1], mat_nb[..., 2, 2])
    return heading, pitch, roll


def earth_rate_n_rad_s(latitude_deg: float) -> FloatArray:
    lat = latitude_deg * RAD_PER_DEG
    return np.array([EARTH_RATE_RAD_S * math.cos(lat), 0.0, -EARTH_RATE_RAD_S * math.sin(lat)])


@dataclass(frozen=True)
class Truth:
    """Truth at samples k = 0..n (t_s[k] = k T) and the sensed increments of samples 1..n.

    The attitude is held as matrices or as the unit quaternions they come from (``quat_nb``, (n+1, 4):
    less than half the memory of a long run's matrices); :attr:`mat_nb` and :meth:`mat_nb_at` give
    matrices either way, the same numbers."""

    t_s: FloatArray  # (n+1,)
    increment_rad: FloatArray  # (n, 3): integral of the inertial body rate over (t[k-1], t[k]]; (0, 3) when
    # the stimulus was made without them (emulator.stimulus(increments=False), for runs over a bus)
    mats: FloatArray | None = None  # (n+1, 3, 3) mat_nb, or None with quat_nb
    quat_nb: FloatArray | None = None  # (n+1, 4) (w, x, y, z), or None with mats

    @property
    def mat_nb(self) -> FloatArray:
        """(n+1, 3, 3), body to NAV (made whole from the quaternions when those are what is held)."""
        return self.mat_nb_at(slice(None))

    def mat_nb_at(self, index: slice | npt.NDArray[np.intp]) -> FloatArray:
        """mat_nb[index] without making the rest."""
        if self.mats is not None:
            return self.mats[index]
        assert self.quat_nb is not None
        return quat_to_mat(self.quat_nb[index])

    def quat_nb_at(self, index: slice | npt.NDArray[np.intp]) -> FloatArray:
        """The body -> NAV quaternions (w, x, y, z) at ``index`` (made from the matrices where those are held)."""
        if self.quat_nb is not None:
            return self.quat_nb[index]
        assert self.mats is not None
        return mat_to_quat(self.mats[index])

    def mat_nb_rows_at(self, index: slice | npt.NDArray[np.intp], rows: tuple[int, ...]) -> FloatArray:
        """mat_nb[index][:, rows] (..., len(rows), 3) without making the other rows."""
        if self.mats is not None:
            return self.mats[index][..., rows, :]
        assert self.quat_nb is not None
        return quat_to_mat_rows(self.quat_nb[index], rows)

    @property
    def heading_rad(self) -> FloatArray:
        return attitude_angles(self.mat_nb)[0]


Quat = tuple[FloatArray, FloatArray, FloatArray, FloatArray]  # (w, x, y, z) component arrays


def _qmul_soa(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _prefix_soa(q: Quat) -> Quat:
    p = [c.copy() for c in q]
    d, n = 1, len(p[0])
    while d < n:
        new = _qmul_soa((p[0][:-d], p[1][:-d], p[2][:-d], p[3][:-d]), (p[0][d:], p[1][d:], p[2][d:], p[3][d:]))
        for c, v in zip(p, new, strict=True):
            c[d:] = v
        d *= 2
    return p[0], p[1], p[2], p[3]


def _rotate_inverse_soa(q: Quat, v: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Body components q* v q of the NAV vector v."""
    w, ux, uy, uz = q[0], -q[1], -q[2], -q[3]
    tx, ty, tz = 2.0 * (uy * v[2] - uz * v[1]), 2.0 * (uz * v[0] - ux * v[2]), 2.0 * (ux * v[1] - uy * v[0])
    return (
        v[0] + w * tx + (uy * tz - uz * ty),
        v[1] + w * ty + (uz * tx - ux * tz),
        v[2] + w * tz + (ux * ty - uy * tx),
    )


def _sample_rotations(scn: Scenario, k0: int, k1: int, m: int) -> tuple[Quat, Quat]:
    """The rotation of each sample k0..k1-1 over the whole sample and over its first half (its m
    substeps composed), as SoA quaternions: the samples are independent, so they go in chunks."""
    h = scn.sample_period_s / m
    c = math.sqrt(3.0) / 6.0
    s3 = math.sqrt(3.0) / 12.0 * h * h
    j = np.arange(k0 * m, k1 * m, dtype=np.float64).reshape(k1 - k0, m).T.copy()  # (m, samples): substep i
    w1 = motion.body_rate_by_axis(scn, (j + 0.5 - c) * h)  # (3, m, samples)
    w2 = motion.body_rate_by_axis(scn, (j + 0.5 + c) * h)
    del j
    ph = [0.5 * h * (w1[i] + w2[i]) for i in range(3)]
    ph[0] += s3 * (w1[1] * w2[2] - w1[2] * w2[1])
    ph[1] += s3 * (w1[2] * w2[0] - w1[0] * w2[2])
    ph[2] += s3 * (w1[0] * w2[1] - w1[1] * w2[0])
    del w1, w2
    ang = np.sqrt(ph[0] ** 2 + ph[1] ** 2 + ph[2] ** 2)
    small = ang < 1e-8
    k = np.where(small, 0.5 - ang**2 / 48.0, np.sin(0.5 * ang) / np.where(small, 1.0, ang))
    dq = (np.cos(0.5 * ang), ph[0] * k, ph[1] * k, ph[2] * k)  # each (m, samples)
    del ph, ang, k, small
    part: Quat = (dq[0][0], dq[1][0], dq[2][0], dq[3][0])
    mid: Quat = part
    for i in range(1, m):
        part = _qmul_soa(part, (dq[0][i], dq[1][i], dq[2][i], dq[3][i]))
        if i == m // 2 - 1:
            mid = part
    return part, mid


CHUNK_SAMPLES = 1 << 14  # samples whose substeps are computed at once (bounds the memory of long runs)


def propagate(scn: Scenario, n_samples: int | None = None) -> Truth:
    """Truth for ``n_samples`` samples (default: the whole scenario).

    The m substep rotations of each sample are composed within the sample (m
    vectorised products), the samples by the parallel prefix product; the
    earth-rate integral of each sample is Simpson's rule on its start, middle
    and end attitudes (m is even, so the middle is a substep boundary).
    """
    n = scn.n_samples if n_samples is None else n_samples
    if scn.quantize is not None:
        return quantized(scn, n)
    if scn.gimbal:
        return gimbal(scn, n)
    period = scn.sample_period_s
    m = max(2, 2 * math.ceil(period / MAX_SUBSTEP_S / 2 - 1e-9))
    omega_n = earth_rate_n_rad_s(scn.latitude_deg)
    t = np.arange(n + 1, dtype=np.float64) * period
    quats = np.empty((n + 1, 4))
    increment = np.empty((n, 3))
    q_prev = np.asarray(
        euler_to_quat(scn.heading_deg * RAD_PER_DEG, scn.pitch_deg * RAD_PER_DEG, scn.roll_deg * RAD_PER_DEG),
        dtype=np.float64,
    )
    quats[0] = q_prev
    # In chunks of samples (a long run's memory stays that of a chunk): the chunk's rotations by the
    # parallel prefix product, carried on from the attitude the chunk before ended at.
    for k0 in range(0, n, CHUNK_SAMPLES):
        k1 = min(k0 + CHUNK_SAMPLES, n)
        part, mid = _sample_rotations(scn, k0, k1, m)
        carry: Quat = (q_prev[0:1], q_prev[1:2], q_prev[2:3], q_prev[3:4])
        ends = _qmul_soa(carry, _prefix_soa(part))
        norm = np.sqrt(ends[0] ** 2 + ends[1] ** 2 + ends[2] ** 2 + ends[3] ** 2)
        q = np.stack([c_ / norm for c_ in ends], axis=1)  # samples k0+1 .. k1
        del ends, norm, part
        quats[k0 + 1 : k1 + 1] = q
        first = np.vstack((q_prev[None, :], q[:-1]))  # the attitude each sample starts from
        starts: Quat = (first[:, 0], first[:, 1], first[:, 2], first[:, 3])
        e0 = _rotate_inverse_soa(starts, omega_n)
        em = _rotate_inverse_soa(_qmul_soa(starts, mid), omega_n)
        e1 = _rotate_inverse_soa((q[:, 0], q[:, 1], q[:, 2], q[:, 3]), omega_n)
        increment[k0:k1] = np.diff(motion.body_angle_rad(scn, t[k0 : k1 + 1]), axis=0)
        for i in range(3):
            increment[k0:k1, i] += period / 6.0 * (e0[i] + 4.0 * em[i] + e1[i])
        q_prev = q[-1].copy()
    return Truth(t_s=t, increment_rad=increment, quat_nb=quats)


def quantized_steps(target_rad: FloatArray, min_step_rad: float) -> FloatArray:
    """The report's quantized motion: per axis, the step at each instant is the target angle minus the
    angle already applied, applied only if it is at least ``min_step_rad`` (else it waits). (n, 3)."""
    n = target_rad.shape[0] - 1
    steps = np.zeros((n, 3))
    for axis in range(3):
        col = target_rad[:, axis].tolist()
        applied = col[0]
        out = [0.0] * n
        for k in range(1, n + 1):
            step = col[k] - applied
            if abs(step) >= min_step_rad and step != 0.0:
                out[k - 1] = step
                applied += step
        steps[:, axis] = out
    return steps


def quantized(scn: Scenario, n: int) -> Truth:
    """Truth of the report's quantized motion (SPEC 5): the attitude holds between sampling instants
    and turns at each by the exact rotation of that instant's steps; the sensors see the steps plus the
    earth rate through the attitude held over the interval."""
    assert scn.quantize is not None
    period = scn.sample_period_s
    t = np.arange(n + 1, dtype=np.float64) * period
    steps = quantized_steps(motion.sine_angle_rad(scn, t), scn.quantize.min_step_rad)
    q0 = euler_to_quat(scn.heading_deg * RAD_PER_DEG, scn.pitch_deg * RAD_PER_DEG, scn.roll_deg * RAD_PER_DEG)
    q = np.empty((n + 1, 4))
    q[0] = q0
    q[1:] = qmul(q0, prefix_product(rotvec_to_quat(steps)))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    mats = quat_to_mat(q)
    earth = np.einsum("kij,i->kj", mats[:-1], earth_rate_n_rad_s(scn.latitude_deg)) * period
    return Truth(t_s=t, mats=mats, increment_rad=steps + earth)


def euler_matrix(heading: FloatArray, pitch: FloatArray, roll: FloatArray) -> FloatArray:
    """C = Rz(heading) Ry(pitch) Rx(roll), (n, 3, 3)."""
    ch, sh, cp, sp, cr, sr = np.cos(heading), np.sin(heading), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    m = np.empty((*np.shape(heading), 3, 3))
    m[..., 0, 0], m[..., 0, 1], m[..., 0, 2] = cp * ch, sr * sp * ch - cr * sh, cr * sp * ch + sr * sh
    m[..., 1, 0], m[..., 1, 1], m[..., 1, 2] = cp * sh, sr * sp * sh + cr * ch, cr * sp * sh - sr * ch
    m[..., 2, 0], m[..., 2, 1], m[..., 2, 2] = -sp, sr * cp, cr * cp
    return m


def gimbal_state(scn: Scenario, t_s: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Gimbal angles (outer = heading, middle = pitch, inner = roll, rad) and the body rate they make (rad/s).

    A three-axis rate table's attitude is closed form: C = Rz(outer) Ry(middle) Rx(inner) on top of the
    scenario's initial attitude angles; the body rate follows from the Euler rates:
    p = r' - y' sin(b), q = b' cos(r) + y' cos(b) sin(r), r = -b' sin(r) + y' cos(b) cos(r).
    """
    as_body = dataclasses.replace(scn, terms=scn.gimbal)
    angles = motion.sine_angle_rad(as_body, t_s)  # continuous by validation
    rates = motion.body_rate_rad_s(as_body, t_s)
    roll = scn.roll_deg * RAD_PER_DEG + angles[..., 0]
    pitch = scn.pitch_deg * RAD_PER_DEG + angles[..., 1]
    yaw = scn.heading_deg * RAD_PER_DEG + angles[..., 2]
    dr, dp, dy = rates[..., 0], rates[..., 1], rates[..., 2]
    body = np.stack(
        (
            dr - dy * np.sin(pitch),
            dp * np.cos(roll) + dy * np.cos(pitch) * np.sin(roll),
            -dp * np.sin(roll) + dy * np.cos(pitch) * np.cos(roll),
        ),
        axis=-1,
    )
    return np.stack((yaw, pitch, roll), axis=-1), body


def gimbal(scn: Scenario, n: int) -> Truth:
    """Truth of a rate-table profile: closed-form attitude; the increments (body rate plus earth rate
    through the attitude) by an 8-point Gauss-Legendre rule per sample."""
    period = scn.sample_period_s
    t = np.arange(n + 1, dtype=np.float64) * period
    ang, _ = gimbal_state(scn, t)
    mats = euler_matrix(ang[:, 0], ang[:, 1], ang[:, 2])
    nodes, weights = np.polynomial.legendre.leggauss(8)
    omega_n = earth_rate_n_rad_s(scn.latitude_deg)
    inc = np.zeros((n, 3))
    for x, w in zip(nodes, weights, strict=True):
        tq = t[:-1] + 0.5 * period * (x + 1.0)
        a, body = gimbal_state(scn, tq)
        earth = np.einsum("kij,i->kj", euler_matrix(a[:, 0], a[:, 1], a[:, 2]), omega_n)
        inc += 0.5 * period * w * (body + earth)
    return Truth(t_s=t, mats=mats, increment_rad=inc)


def coning_matrix(a_rad_s: float, b_rad_s: float, t_s: FloatArray) -> FloatArray:
    """Closed-form attitude (SPEC 3) for body rates (A sin Bt, A cos Bt, 0) from C = I, (n, 3, 3).

    In a frame turning at B about body Z the rate is the constant (0, A, 0), so
    C(t) = exp(t [(0, A, -B) x]) Rz(B t) (Rodrigues for the exponential).
    """
    t = np.asarray(t_s, dtype=np.float64)
    axis = np.array([0.0, a_rad_s, -b_rad_s])
    rate = float(np.linalg.norm(axis))
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]]) / rate
    s, c = np.sin(rate * t), np.cos(rate * t)
    f = np.eye(3) + s[:, None, None] * k + (1.0 - c)[:, None, None] * (k @ k)
    cb, sb = np.cos(b_rad_s * t), np.sin(b_rad_s * t)
    rz = np.zeros((len(t), 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = cb, -sb, sb, cb, 1.0
    return np.asarray(f @ rz, dtype=np.float64)


def coning_truth(a_rad_s: float, b_rad_s: float, latitude_deg: float, period_s: float, n: int) -> Truth:
    """Closed-form truth and exact sensed increments for SPEC 3's coning, with earth rate.

    The body-rate part of each increment is closed form; the earth-rate part,
    the integral of C(t)^T Omega_n, is an 8-point Gauss-Legendre rule per sample.
    """
    t = np.arange(n + 1, dtype=np.float64) * period_s
    mats = coning_matrix(a_rad_s, b_rad_s, t)
    r = a_rad_s / b_rad_s
    body = np.column_stack((r * (1.0 - np.cos(b_rad_s * t)), r * np.sin(b_rad_s * t), np.zeros_like(t)))
    nodes, weights = np.polynomial.legendre.leggauss(8)
    omega_n = earth_rate_n_rad_s(latitude_deg)
    earth = np.zeros((n, 3))
    for x, w in zip(nodes, weights, strict=True):
        tq = t[:-1] + 0.5 * period_s * (x + 1.0)
        earth += 0.5 * period_s * w * np.einsum("kij,i->kj", coning_matrix(a_rad_s, b_rad_s, tq), omega_n)
    return Truth(t_s=t, mats=mats, increment_rad=np.diff(body, axis=0) + earth)
