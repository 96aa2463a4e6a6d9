"""The 80 sphere sections of MAG_CAL_PROGRESS's ``completion_mask``, numbered as ArduPilot does.

ArduPilot's AP_GeodesicGrid (Intel, 2016) divides the sphere by an icosahedron: 20 triangles,
each split into 4 by its edge midpoints, 80 sections in all; section ``4 i + j`` is sub-triangle
``j`` of triangle ``i`` (``j`` = 0 the middle one, 1 at vertex 0, 2 at vertex 1, 3 at vertex 2).
A vector belongs to the section its ray crosses. The triangle table below is ArduPilot's, so
the mask means the same sections to a ground station; the search is a plain one (solve for the
ray's barycentric coordinates in every triangle) rather than ArduPilot's neighbour umbrellas.
"""

from __future__ import annotations

import math

import numpy as np

SECTIONS = 80
MASK_BYTES = 10

_G = (1.0 + math.sqrt(5.0)) / 2.0
_FIRST_TEN = np.array(
    [
        [[-_G, 1, 0], [-1, 0, -_G], [-_G, -1, 0]],
        [[-1, 0, -_G], [-_G, -1, 0], [0, -_G, -1]],
        [[-_G, -1, 0], [0, -_G, -1], [0, -_G, 1]],
        [[-1, 0, -_G], [0, -_G, -1], [1, 0, -_G]],
        [[0, -_G, -1], [0, -_G, 1], [_G, -1, 0]],
        [[0, -_G, -1], [1, 0, -_G], [_G, -1, 0]],
        [[_G, -1, 0], [1, 0, -_G], [_G, 1, 0]],
        [[1, 0, -_G], [_G, 1, 0], [0, _G, -1]],
        [[1, 0, -_G], [0, _G, -1], [-1, 0, -_G]],
        [[0, _G, -1], [-_G, 1, 0], [-1, 0, -_G]],
    ],
    dtype=float,
)
TRIANGLES = np.concatenate([_FIRST_TEN, -_FIRST_TEN])
"""(20, 3, 3): triangle i's three vertices (rows); triangles 10..19 are 0..9 mirrored."""
MID_TRIANGLES = np.stack(
    [
        (TRIANGLES[:, 0] + TRIANGLES[:, 1]) / 2.0,
        (TRIANGLES[:, 1] + TRIANGLES[:, 2]) / 2.0,
        (TRIANGLES[:, 2] + TRIANGLES[:, 0]) / 2.0,
    ],
    axis=1,
)
_INVERSES = np.linalg.inv(np.transpose(TRIANGLES, (0, 2, 1)))
_MID_INVERSES = np.linalg.inv(np.transpose(MID_TRIANGLES, (0, 2, 1)))
_EPS = 1e-9


def sections(vectors: np.ndarray) -> np.ndarray:
    """Section index (0..79) of each row of ``vectors`` (n, 3); -1 for a zero vector."""
    v = np.atleast_2d(np.asarray(vectors, dtype=float))
    # Barycentric coordinates of each ray in each triangle: (n, 20, 3).
    w = np.einsum("tij,nj->nti", _INVERSES, v)
    inside = np.all(w >= -_EPS * np.linalg.norm(v, axis=1)[:, None, None], axis=2)
    triangle = np.argmax(inside, axis=1)
    m = np.einsum("nij,nj->ni", _MID_INVERSES[triangle], v)
    sub = np.where(m[:, 0] < 0, 3, np.where(m[:, 1] < 0, 1, np.where(m[:, 2] < 0, 2, 0)))
    index = 4 * triangle + sub
    return np.where(inside.any(axis=1) & (np.linalg.norm(v, axis=1) > 0), index, -1)


def mask(vectors: np.ndarray) -> bytes:
    """``completion_mask``: bit ``i % 8`` of byte ``i // 8`` set for each section ``i`` hit."""
    out = bytearray(MASK_BYTES)
    if len(vectors):
        for i in np.unique(sections(vectors)):
            if i >= 0:
                out[i // 8] |= 1 << (i % 8)
    return bytes(out)


def count(mask_bytes: bytes) -> int:
    """Sections covered in a mask."""
    return sum(bin(b).count("1") for b in mask_bytes)
