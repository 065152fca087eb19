"""Observation encodings (docs/model.md §6): weighted-hot, multi-weighted-hot and the scalar ablation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from covermove.route.encoding import multi_weighted_hot, scalar, weighted_hot


@pytest.mark.parametrize(
    ("x", "expected"),
    [
        (3.2, [0, 0, 0, 0.8, 0.2]),  # docs/model.md §6: h[3] = 1 − 0.2, h[4] = 0.2
        (0.7, [0.3, 0.7, 0, 0, 0]),
        (0.0, [1, 0, 0, 0, 0]),
        (2.0, [0, 0, 1, 0, 0]),  # integers are one-hot
        (3.75, [0, 0, 0, 0.25, 0.75]),
        (4.0, [0, 0, 0, 0, 1]),  # x = L: one-hot in the last cell
    ],
)
def test_weighted_hot_spec_examples(x, expected):
    h = weighted_hot(np.array([x]), 4)
    assert h.shape == (1, 5)
    np.testing.assert_allclose(h[0], expected, atol=1e-6)


def test_weighted_hot_shapes():
    assert weighted_hot(np.float64(3.2), 4).shape == (5,)
    assert weighted_hot(np.zeros((2, 3)), 50).shape == (2, 3, 51)


@given(st.integers(0, 50 * 8).map(lambda k: k / 8))
def test_weighted_hot_sums_to_one_and_decodes(x):
    h = weighted_hot(np.array([x]), 50)[0]
    assert h.shape == (51,)
    assert h.sum() == pytest.approx(1.0, abs=1e-6)
    assert np.all(h >= 0) and np.count_nonzero(h) <= 2
    assert float(h @ np.arange(51)) == pytest.approx(x, abs=1e-4)  # the weights interpolate x


def test_multi_weighted_hot_dimension_and_blocks():
    robots = np.array([0.0, 12.5, 50.0])
    adversaries = np.array([25.0, 45.0])
    v = multi_weighted_hot(robots, adversaries, 50)
    assert v.shape == ((3 + 2) * 51,)  # (n + m)(L + 1) = 255
    blocks = v.reshape(5, 51)
    assert blocks[0, 0] == 1 and blocks[0].sum() == pytest.approx(1)
    np.testing.assert_allclose(blocks[1, 12:14], [0.5, 0.5])
    assert blocks[2, 50] == 1
    assert blocks[3, 25] == 1 and blocks[4, 45] == 1
    assert v.sum() == pytest.approx(5)


def test_multi_weighted_hot_is_batched():
    robots = np.array([[0.0, 1.5], [3.0, 4.0]])
    adversaries = np.array([[2.0], [2.5]])
    v = multi_weighted_hot(robots, adversaries, 4)
    assert v.shape == (2, 3 * 5)
    np.testing.assert_allclose(v[1], multi_weighted_hot(robots[1], adversaries[1], 4))
    np.testing.assert_allclose(v[0], [1, 0, 0, 0, 0, 0, 0.5, 0.5, 0, 0, 0, 0, 1, 0, 0])


def test_scalar_encoding():
    v = scalar(np.array([0.0, 25.0, 50.0]), np.array([10.0]), 50)
    assert v.shape == (4,)
    np.testing.assert_allclose(v, [0.0, 0.5, 1.0, 0.2])
    assert scalar(np.zeros((7, 3)), np.zeros((7, 2)), 50).shape == (7, 5)
