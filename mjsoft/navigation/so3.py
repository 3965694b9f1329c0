"""Rotations of the geometric heading control (Eqs. (6), (14), (15)) on numpy 3-vectors.

The policies' hot path evaluates these in floats (:func:`mjsoft.navigation.fields.geometric_control`);
the numpy forms here serve its rare branches (vectors antiparallel to r_ref, rotations near pi)
and the head-on rule of Eq. (7), each with the rule for the limit the paper leaves open.
"""

from __future__ import annotations

import math

import numpy as np

EPS = 1e-12           # below this a norm counts as zero
ANTI_EPS = 1e-12      # |r_ref x u| below this (with cos(phi) < 0) counts as antiparallel in Eq. (14)
PI_EPS = 1e-3         # pi - beta below this: axis of the log from the symmetric part
_EYE = np.eye(3)
_AXES = np.eye(3)


def unit(v: np.ndarray) -> tuple[np.ndarray, float]:
    """(v / |v|, |v|), or (zeros, 0) when |v| is below 1e-12."""
    s = math.sqrt(float(v @ v))
    if s <= EPS:
        return np.zeros(3), 0.0
    return v / s, s


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of two 3-vectors (np.cross costs ~20 us on 3-vectors, this ~2 us)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def hat(w: np.ndarray) -> np.ndarray:
    """Eq. (6): the skew matrix of w, hat(w) @ x = w x x."""
    w0, w1, w2 = w
    return np.array([[0.0, -w2, w1], [w2, 0.0, -w0], [-w1, w0, 0.0]])


def perpendicular(n: np.ndarray, hint: np.ndarray | None = None) -> np.ndarray:
    """A unit vector orthogonal to the unit vector n: the part of ``hint`` orthogonal to n when it
    is non-zero, else the part of the world axis least aligned with n (deterministic)."""
    if hint is not None:
        t, s = unit(hint - float(hint @ n) * n)
        if s > 1e-9 * max(1.0, math.sqrt(float(hint @ hint))):
            return t
    axis = _AXES[int(np.argmin(np.abs(n)))]
    return unit(axis - float(axis @ n) * n)[0]




def rotation_to(r_ref: np.ndarray, u: np.ndarray, hint: np.ndarray | None = None) -> np.ndarray:
    """Eq. (14): R = I + hat(w) + hat(w)^2 / (1 + cos phi), w = r_ref x u, cos phi = r_ref.u; R r_ref = u.

    Evaluated as I + hat(w) + (1 - cos phi)(w_hat w_hat^T - I) when cos phi < 0 (the same matrix,
    since hat(w)^2 = w w^T - |w|^2 I and |w|^2 = 1 - cos^2 phi, without dividing by 1 + cos phi).
    Antiparallel rule (|w| < 1e-12 with cos phi < 0, where (14) is 0/0): the rotation by pi about
    a = unit(r_ref x hint) (the axis the other vector of Eq. (15) rotates about, so R_e stays a
    rotation in one plane), else about a fixed axis orthogonal to r_ref: R = 2 a a^T - I.
    """
    cphi = float(r_ref @ u)
    w = cross(r_ref, u)
    W = hat(w)
    if cphi >= 0.0:
        return _EYE + W + (W @ W) / (1.0 + cphi)
    wh, sw = unit(w)
    if sw > ANTI_EPS:
        return _EYE + W + (1.0 - cphi) * (np.outer(wh, wh) - _EYE)
    a = None
    if hint is not None:
        a, s = unit(cross(r_ref, hint))
        if s <= 1e-9 * max(1.0, math.sqrt(float(hint @ hint))):
            a = None
    if a is None:
        a = perpendicular(r_ref)
    return 2.0 * np.outer(a, a) - _EYE


def log(R: np.ndarray) -> np.ndarray:
    """The rotation vector beta * axis of R in SO(3): vee of Eq. (15)'s log(R) = beta/(2 sin beta)(R - R^T).

    beta = atan2(|vee(R - R^T)|, (tr R - 1)) is accurate at every angle. Rules for the limits:
    beta -> 0: beta/(2 sin beta) -> 1/2 (series 1/2 + beta^2/12); beta -> pi (pi - beta < 1e-3):
    the axis from the symmetric part, a a^T = (sym(R) - cos beta I) / (1 - cos beta), signed by
    vee(R - R^T) and, at beta = pi exactly, so that its largest component is positive.
    """
    s = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])   # 2 sin(beta) a
    sin2 = math.sqrt(float(s @ s))           # 2 sin beta
    cos2 = float(np.trace(R)) - 1.0          # 2 cos beta
    beta = math.atan2(sin2, cos2)
    if beta < 1e-4:
        return (0.5 + beta * beta / 12.0) * s
    if math.pi - beta > PI_EPS:
        return (beta / sin2) * s
    cb = 0.5 * cos2
    A = (0.5 * (R + R.T) - cb * _EYE) / (1.0 - cb)
    j = int(np.argmax(np.diag(A)))
    a = A[:, j] / math.sqrt(max(A[j, j], EPS))
    if float(a @ s) < -1e-12:                # at beta = pi exactly, s is rounding noise: keep a_j > 0
        a = -a
    return beta * unit(a)[0]
