"""Small numeric helpers shared by the formation modules (unnormalised sinc; angle wrapping from geometry)."""

from __future__ import annotations

import math

import numpy as np

from swarmpilot.geometry import wrap_angle_rad

_TAYLOR_BELOW = 1e-4


def sinc_unnormalised(x):
    """sin(x) / x, equal to 1 at 0 and accurate near it (numpy's ``np.sinc`` is sin(pi x)/(pi x)).

    Scalars give a float, arrays an array of the same shape.
    """
    if np.ndim(x) == 0:
        xf = float(x)
        if abs(xf) < _TAYLOR_BELOW:
            x2 = xf * xf
            return 1.0 - x2 / 6.0 + x2 * x2 / 120.0
        return math.sin(xf) / xf
    xa = np.asarray(x, dtype=float)
    x2 = xa * xa
    small = np.abs(xa) < _TAYLOR_BELOW
    safe = np.where(small, 1.0, xa)
    return np.where(small, 1.0 - x2 / 6.0 + x2 * x2 / 120.0, np.sin(safe) / safe)


def wrap_angle(a: float) -> float:
    """Scalar angle wrapped to [-pi, pi) (geometry's wrap_angle_rad, typed for scalars)."""
    return float(wrap_angle_rad(a))


def wrap_angles(a) -> np.ndarray:
    """Array of angles wrapped to [-pi, pi)."""
    return np.asarray(wrap_angle_rad(np.asarray(a, dtype=float)), dtype=float)
