"""Linear and affine maps of 3-vectors in Python floats, for the per-sample stages (units,
calibration): on a 3-vector, numpy's per-call cost is larger than the arithmetic (a 3x3
product costs about 0.9 us with numpy and 0.5 us in floats on the README's machine), and these
run for every sample. The maps are set up once from numpy matrices; the results are float
arrays, as ``ImuSample`` carries them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

Rows = tuple[float, float, float, float, float, float, float, float, float]
"""A 3x3 matrix, row-major, as nine floats."""
Vec3 = tuple[float, float, float]


def rows(m: np.ndarray | Sequence[Sequence[float]]) -> Rows:
    """The 3x3 matrix ``m`` as ``Rows``."""
    a = np.asarray(m, dtype=float).reshape(9).tolist()
    return (a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8])


def vec3(v: np.ndarray | Sequence[float]) -> Vec3:
    """The 3-vector ``v`` as three floats."""
    a = np.asarray(v, dtype=float).reshape(3).tolist()
    return (a[0], a[1], a[2])


def product(m: Rows, v: Sequence[float]) -> np.ndarray:
    """``m @ v``, as a float array (``v``: any three numbers, e.g. raw counts)."""
    x, y, z = v
    a, b, c, d, e, f, g, h, i = m
    return np.array((a * x + b * y + c * z, d * x + e * y + f * z, g * x + h * y + i * z))


def affine(m: Rows, v: np.ndarray | Sequence[float], offset: Vec3) -> np.ndarray:
    """``m @ (v - offset)``, as a float array."""
    x, y, z = v.tolist() if type(v) is np.ndarray else v
    a, b, c, d, e, f, g, h, i = m
    x, y, z = x - offset[0], y - offset[1], z - offset[2]
    return np.array((a * x + b * y + c * z, d * x + e * y + f * z, g * x + h * y + i * z))
