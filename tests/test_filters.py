"""keytween.filters.gaussian_filter1d against scipy's, whose arithmetic it writes out: the same bits."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import gaussian_filter1d as scipy_gaussian_filter1d

from keytween.filters import gaussian_filter1d


@pytest.mark.slow
@settings(max_examples=80, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.integers(1, 400),
    st.sampled_from([(), (3,), (2, 4)]),
    st.floats(0.2, 40.0),
    st.sampled_from([np.float64, np.float32]),
)
def test_matches_scipy_nearest_mode_bit_for_bit(seed, frames, trailing, sigma, dtype):
    rng = np.random.default_rng(seed)
    values = (rng.normal(size=(frames, *trailing)) * 10 ** rng.uniform(-3, 3)).astype(dtype)
    for axis in range(values.ndim):
        ours = gaussian_filter1d(values, sigma, axis=axis)
        theirs = scipy_gaussian_filter1d(values, sigma, axis=axis, mode="nearest")
        assert ours.dtype == theirs.dtype and np.array_equal(ours, theirs)


def test_constant_stays_constant_and_integers_are_refused():
    assert np.array_equal(gaussian_filter1d(np.full(50, 2.5), 3.0), np.full(50, 2.5))
    with pytest.raises(TypeError, match="floating-point"):
        gaussian_filter1d(np.arange(10), 2.0)
