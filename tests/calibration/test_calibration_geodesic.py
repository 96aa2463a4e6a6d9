"""The 80 geodesic sections: numbering, coverage, the mask."""

from __future__ import annotations

import numpy as np

from bridge.calibration import geodesic


def section_triangle(index: int) -> np.ndarray:
    """ArduPilot's ``AP_GeodesicGrid::section_triangle``: sub-triangle j of triangle i, as rows."""
    i, j = divmod(index, 4)
    t, m = geodesic.TRIANGLES[i], geodesic.MID_TRIANGLES[i]
    corners = ((m[0], m[1], m[2]), (t[0], m[0], m[2]), (m[0], t[1], m[1]), (m[2], m[1], t[2]))
    return np.array(corners[j])


def test_each_vector_lies_in_the_triangle_of_its_section() -> None:
    """Slow obvious reference: the ray crosses the section's own triangle (non-negative
    barycentric coordinates)."""
    rng = np.random.default_rng(0)
    v = rng.standard_normal((2000, 3))
    for vec, index in zip(v, geodesic.sections(v), strict=True):
        assert 0 <= index < 80
        coefficients = np.linalg.solve(section_triangle(int(index)).T, vec)
        assert np.all(coefficients >= -1e-9), (index, coefficients)


def test_centroids_map_to_their_own_sections_and_all_80_exist() -> None:
    centroids = np.array([section_triangle(i).mean(axis=0) for i in range(80)])
    assert geodesic.sections(centroids).tolist() == list(range(80))
    assert geodesic.sections(-centroids[:40]).tolist() == [
        int(i) for i in geodesic.sections(-centroids[:40])
    ]
    assert geodesic.count(geodesic.mask(centroids)) == 80
    assert geodesic.mask(centroids) == b"\xff" * 10


def test_mirrored_triangles_are_the_second_half() -> None:
    centroid = section_triangle(5).mean(axis=0)  # triangle 1, sub 1
    assert geodesic.sections(-centroid[None, :])[0] == 4 * 11 + 1


def test_mask_bits_and_the_zero_vector() -> None:
    assert geodesic.sections(np.zeros((1, 3)))[0] == -1
    one = section_triangle(9).mean(axis=0)[None, :]
    mask = geodesic.mask(one)
    assert mask == bytes([0, 0b10, 0, 0, 0, 0, 0, 0, 0, 0])
    assert geodesic.mask(np.zeros((0, 3))) == bytes(10)
    assert geodesic.count(mask) == 1
