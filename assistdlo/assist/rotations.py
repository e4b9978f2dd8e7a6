"""Small quaternion helpers for the control hot path.

Quaternions are ``(x, y, z, w)`` unit vectors, as in
:class:`scipy.spatial.transform.Rotation`. Both helpers are closed forms in
Python floats, because scipy's rotation objects cost tens of microseconds to
build (a ``Slerp`` about a millisecond) and the control step has a budget of
~150 us for both arms. The yaw quaternion ``(0, 0, sin(yaw/2), cos(yaw/2))`` is
bit-identical to ``Rotation.from_euler('xyz', (0, 0, yaw)).as_quat()`` for yaw in
[-pi, pi]; the tests check that, and :func:`quat_slerp` against ``Slerp`` to 1e-12.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "nearest_equivalent_yaw", "quat_angle", "quat_slerp", "rotate_towards",
    "wrap_angle", "yaw_of", "yaw_quaternion",
]

_DOT_LINEAR = 0.9995  # cos of ~1.8 deg: below it, sin(theta) is too small for the slerp ratio


def quat_slerp(q0, q1, t: float) -> list[float]:
    """Spherical linear interpolation along the shorter arc.

    Parameters
    ----------
    q0, q1 : sequence of 4 floats (or ndarray, shape (4,))
        Unit quaternions ``(x, y, z, w)`` (not modified).
    t : float
        Fraction in [0, 1]; 0 gives ``q0``, 1 gives ``q1`` (up to sign).

    Returns
    -------
    list of 4 floats
        Unit quaternion with non-negative ``w``.
    """
    # scalar arithmetic: four components are cheaper in floats than in numpy calls
    a0, a1, a2, a3 = q0
    b0, b1, b2, b3 = q1
    dot = a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3
    if dot < 0.0:  # q and -q are the same rotation: take the short way round
        b0, b1, b2, b3 = -b0, -b1, -b2, -b3
        dot = -dot
    if dot > _DOT_LINEAR:
        wa, wb = 1.0 - t, t
    else:
        theta = math.acos(min(dot, 1.0))
        s = math.sin(theta)
        wa, wb = math.sin((1.0 - t) * theta) / s, math.sin(t * theta) / s
    return _blend(a0, a1, a2, a3, b0, b1, b2, b3, wa, wb)


def _blend(a0: float, a1: float, a2: float, a3: float, b0: float, b1: float, b2: float, b3: float,
           wa: float, wb: float) -> list[float]:
    """``wa a + wb b`` normalised to a unit quaternion with non-negative ``w``."""
    q0, q1, q2, q3 = wa * a0 + wb * b0, wa * a1 + wb * b1, wa * a2 + wb * b2, wa * a3 + wb * b3
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    if q3 < 0.0:
        n = -n
    return [q0 / n, q1 / n, q2 / n, q3 / n]


def quat_angle(a: list[float], b: list[float]) -> float:
    """Rotation angle (radians, in [0, pi]) between two unit quaternions ``[x, y, z, w]``.

    ``2 * 2 atan2(|a - b|, |a + b|)`` with ``b`` sign-aligned to ``a``: unlike
    ``2 acos(|a . b|)`` it keeps full precision for small angles. The same value as
    ``(Rotation.from_quat(a).inv() * Rotation.from_quat(b)).magnitude()``.
    """
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    if a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3 < 0.0:
        b0, b1, b2, b3 = -b0, -b1, -b2, -b3
    d0, d1, d2, d3 = a0 - b0, a1 - b1, a2 - b2, a3 - b3
    s0, s1, s2, s3 = a0 + b0, a1 + b1, a2 + b2, a3 + b3
    return 4.0 * math.atan2(
        math.sqrt(d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3), math.sqrt(s0 * s0 + s1 * s1 + s2 * s2 + s3 * s3)
    )


def rotate_towards(a: list[float], b: list[float], max_angle: float) -> tuple[list[float], bool]:
    """Turn from ``a`` towards ``b`` (unit quaternions ``[x, y, z, w]``) by at most ``max_angle`` radians.

    Returns
    -------
    q : list of 4 floats
        ``b`` itself when it is within ``max_angle`` of ``a``; otherwise the exact
        spherical interpolation ``SLERP(a, b; max_angle / angle(a, b))`` along the
        shorter arc, which lies exactly ``max_angle`` from ``a``.
    limited : bool
        True when the rotation was cut short.
    """
    angle = quat_angle(a, b)
    if angle <= max_angle:
        return b, False
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    if a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3 < 0.0:
        b0, b1, b2, b3 = -b0, -b1, -b2, -b3
    theta = 0.5 * angle  # the quaternions' half angle; angle > max_angle >= 0, so sin(theta) > 0
    t = max_angle / angle
    s = math.sin(theta)
    wa, wb = math.sin((1.0 - t) * theta) / s, math.sin(t * theta) / s
    return _blend(a0, a1, a2, a3, b0, b1, b2, b3, wa, wb), True


def wrap_angle(a: float) -> float:
    """Wrap an angle to ``[-pi, pi)`` radians."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def nearest_equivalent_yaw(yaw: float, reference: float) -> float:
    """The angle ``yaw + k pi`` (k integer) closest to ``reference``, wrapped to [-pi, pi).

    A rope tangent and its negative describe the same strand, so a top-down
    grasp yaw is only defined modulo pi; picking the representative nearest to
    the previous yaw means the gripper never turns by 180 degrees between frames.
    """
    k = round((reference - yaw) / math.pi)
    return wrap_angle(yaw + k * math.pi)


def yaw_quaternion(yaw: float) -> np.ndarray:
    """Quaternion ``(x, y, z, w)`` of the Euler angles (roll, pitch, yaw) = (0, 0, yaw).

    Closed form of ``Rotation.from_euler('xyz', (0, 0, yaw)).as_quat()``, shape (4,).
    """
    half = 0.5 * float(yaw)
    return np.array([0.0, 0.0, math.sin(half), math.cos(half)])


def yaw_of(q: np.ndarray) -> float:
    """Yaw (rotation about world z) of a quaternion's x axis projected on the table, radians."""
    x, y, z, w = (float(v) for v in q)
    # first column of the rotation matrix: R[0,0], R[1,0]
    return math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))
