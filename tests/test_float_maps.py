"""``bridge.float_maps`` against numpy's matrix products, the obvious reference (the product
alone is checked over every board orientation in ``test_units``)."""

import numpy as np

from bridge.float_maps import affine, product, rows, vec3


def test_affine_agrees_with_numpy() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        m = rng.normal(0, 2, (3, 3))
        v = rng.normal(0, 100, 3)
        offset = rng.normal(0, 10, 3)
        got = affine(rows(m), v, vec3(offset))
        np.testing.assert_allclose(got, m @ (v - offset), rtol=1e-12, atol=1e-9)
        assert type(got) is np.ndarray and got.shape == (3,)
        # A plain sequence (raw counts, a list) is taken as well as an array.
        np.testing.assert_allclose(affine(rows(m), tuple(v), vec3(offset)), got)


def test_rows_are_row_major() -> None:
    m = np.arange(9.0).reshape(3, 3)
    assert rows(m) == tuple(float(x) for x in range(9))
    assert product(rows(m), (1, 0, 0)).tolist() == [0.0, 3.0, 6.0]
