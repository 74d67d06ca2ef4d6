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
:mod:`bench.motion`; the earth-rate part is the trapezoid rule on the substeps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bench import motion
from bench.scenario import Scenario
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
    """Truth at samples k = 0..n (t_s[k] = k T) and the sensed increments of samples 1..n."""

    t_s: FloatArray  # (n+1,)
    quat_nb: FloatArray  # (n+1, 4)
    mat_nb: FloatArray  # (n+1, 3, 3)
    increment_rad: FloatArray  # (n, 3): integral of the inertial body rate over (t[k-1], t[k]]

    @property
    def heading_rad(self) -> FloatArray:
        return attitude_angles(self.mat_nb)[0]


def propagate(scn: Scenario, n_samples: int | None = None) -> Truth:
    """Truth for ``n_samples`` samples (default: the whole scenario)."""
    n = scn.n_samples if n_samples is None else n_samples
    period = scn.sample_period_s
    m = max(1, math.ceil(period / MAX_SUBSTEP_S - 1e-9))
    h = period / m
    j = np.arange(n * m, dtype=np.float64)
    c = math.sqrt(3.0) / 6.0
    w1 = motion.body_rate_rad_s(scn, (j + 0.5 - c) * h)
    w2 = motion.body_rate_rad_s(scn, (j + 0.5 + c) * h)
    phi = 0.5 * h * (w1 + w2) + (math.sqrt(3.0) / 12.0) * h * h * np.cross(w1, w2)
    del w1, w2
    q0 = euler_to_quat(scn.heading_deg * RAD_PER_DEG, scn.pitch_deg * RAD_PER_DEG, scn.roll_deg * RAD_PER_DEG)
    q_sub = np.empty((n * m + 1, 4))
    q_sub[0] = q0
    q_sub[1:] = qmul(q0, prefix_product(rotvec_to_quat(phi)))
    del phi
    q_sub /= np.linalg.norm(q_sub, axis=1, keepdims=True)

    # Earth rate in body axes at every substep boundary: C^T Omega_n, trapezoid per substep.
    omega_n = earth_rate_n_rad_s(scn.latitude_deg)
    mats_sub = quat_to_mat(q_sub)
    earth_b = np.einsum("kij,i->kj", mats_sub, omega_n)
    earth_sub = 0.5 * h * (earth_b[:-1] + earth_b[1:])
    earth_inc = earth_sub.reshape(n, m, 3).sum(axis=1)

    t = np.arange(n + 1, dtype=np.float64) * period
    angles = motion.body_angle_rad(scn, t)
    increment = np.diff(angles, axis=0) + earth_inc
    q = q_sub[::m]
    return Truth(t_s=t, quat_nb=q, mat_nb=mats_sub[::m].copy(), increment_rad=increment)
