"""Local gravity and the Earth's rotation (WGS 84)."""

from __future__ import annotations

import math

import numpy as np

EARTH_RATE = 7.292115e-5
"""Earth's rotation rate, rad/s (WGS 84)."""

_GE = 9.7803253359  # normal gravity at the equator, m/s²
_K = 0.00193185265241  # Somigliana's constant
_E2 = 0.00669437999013  # first eccentricity squared
_A = 6378137.0  # semi-major axis, m
_F = 1 / 298.257223563
_M = 0.00344978650684  # ω²a²b/GM


def normal_gravity(latitude_deg: float, height_m: float = 0.0) -> float:
    """Normal gravity (m/s²) on the WGS 84 ellipsoid (Somigliana), with the second-order free-air
    correction for the height above the ellipsoid (NIMA TR8350.2, eq. 4-3)."""
    s2 = math.sin(math.radians(latitude_deg)) ** 2
    g0 = _GE * (1 + _K * s2) / math.sqrt(1 - _E2 * s2)
    h = height_m
    return g0 * (1 - 2 / _A * (1 + _F + _M - 2 * _F * s2) * h + 3 / _A**2 * h * h)


def earth_rate_enu(latitude_deg: float) -> np.ndarray:
    """The Earth's rotation in the local east-north-up frame, rad/s: (0, Ω·cos B, Ω·sin B)."""
    b = math.radians(latitude_deg)
    return np.array([0.0, EARTH_RATE * math.cos(b), EARTH_RATE * math.sin(b)])
