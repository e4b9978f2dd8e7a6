"""Small quaternion helpers for the control hot path.

Quaternions are ``(x, y, z, w)`` unit vectors, as in
:class:`scipy.spatial.transform.Rotation`. The yaw quaternion is built with
``Rotation.from_euler``; SLERP is the textbook closed form evaluated in numpy,
because constructing a ``scipy.spatial.transform.Slerp`` object costs about a
millisecond per call on our machines (100x the whole control budget). The tests
check :func:`quat_slerp` against ``Slerp`` to 1e-12.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["nearest_equivalent_yaw", "quat_slerp", "wrap_angle", "yaw_of", "yaw_quaternion"]

_DOT_LINEAR = 0.9995  # cos of ~1.8 deg: below it, sin(theta) is too small for the slerp ratio


def quat_slerp(q0: np.ndarray, q1: np.ndarray, t: float) -> np.ndarray:
    """Spherical linear interpolation along the shorter arc.

    Parameters
    ----------
    q0, q1 : ndarray, shape (4,)
        Unit quaternions ``(x, y, z, w)``.
    t : float
        Fraction in [0, 1]; 0 gives ``q0``, 1 gives ``q1`` (up to sign).

    Returns
    -------
    ndarray, shape (4,)
        Unit quaternion with non-negative ``w``.
    """
    # scalar arithmetic: four components are cheaper in floats than in numpy calls
    a = [float(v) for v in q0]
    b = [float(v) for v in q1]
    dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
    if dot < 0.0:  # q and -q are the same rotation: take the short way round
        b = [-v for v in b]
        dot = -dot
    if dot > _DOT_LINEAR:
        wa, wb = 1.0 - t, t
    else:
        theta = math.acos(min(dot, 1.0))
        s = math.sin(theta)
        wa, wb = math.sin((1.0 - t) * theta) / s, math.sin(t * theta) / s
    q = [wa * x + wb * y for x, y in zip(a, b, strict=True)]
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[3] < 0.0:
        n = -n
    return np.array([q[0] / n, q[1] / n, q[2] / n, q[3] / n])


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
    """Quaternion ``(x, y, z, w)`` of the Euler angles (roll, pitch, yaw) = (0, 0, yaw)."""
    return Rotation.from_euler("xyz", (0.0, 0.0, yaw)).as_quat()


def yaw_of(q: np.ndarray) -> float:
    """Yaw (rotation about world z) of a quaternion's x axis projected on the table, radians."""
    x, y, z, w = (float(v) for v in q)
    # first column of the rotation matrix: R[0,0], R[1,0]
    return math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))
