"""vanpos.order_statistics gives numpy's medians, percentiles and distinct values bit for bit, without numpy.ma."""

import subprocess
import sys

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from vanpos.order_statistics import distinct, median, percentile

_values = st.one_of(
    arrays(np.float64, st.tuples(st.integers(1, 40)), elements=st.one_of(st.floats(-1e6, 1e6), st.just(np.nan))),
    arrays(np.float64, st.tuples(st.integers(1, 40), st.integers(1, 3)),
           elements=st.floats(-1e3, 1e3, allow_nan=False, width=32)),
    arrays(np.int64, st.tuples(st.integers(1, 40)), elements=st.integers(-5, 5)),
)
_q = st.one_of(st.floats(0.0, 100.0), st.lists(st.floats(0.0, 100.0), min_size=1, max_size=4),
               st.sampled_from([0.0, 50.0, 90.0, 99.0, 99.9, 100.0]))


def _same(a, b):
    assert type(a) is type(b) and np.shape(a) == np.shape(b)
    assert np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True), (a, b)


@settings(max_examples=300, deadline=None)
@given(_values, st.booleans())
def test_median_is_numpys(values, along_rows):
    axis = 0 if along_rows else None
    with np.errstate(invalid="ignore"):
        _same(median(values, axis=axis), np.median(values, axis=axis))


@settings(max_examples=300, deadline=None)
@given(_values, _q, st.booleans())
def test_percentile_is_numpys(values, q, along_rows):
    axis = 0 if along_rows else None
    _same(percentile(values, q, axis=axis), np.percentile(values, q, axis=axis))


@settings(max_examples=100, deadline=None)
@given(arrays(np.int64, st.integers(0, 50), elements=st.integers(-3, 3)))
def test_distinct_is_numpys_unique(values):
    _same(distinct(values), np.unique(values))


def test_median_of_no_values_is_nan_and_the_input_is_left_alone():
    assert np.isnan(median(np.array([])))
    values = np.array([3.0, 1.0, 2.0])
    assert median(values) == 2.0 and percentile(values, 50) == 2.0
    assert values.tolist() == [3.0, 1.0, 2.0]  # partitioned a copy


def test_none_of_them_imports_numpy_ma():
    code = ("import sys, numpy as np\nfrom vanpos.order_statistics import distinct, median, percentile\n"
            "x = np.random.default_rng(0).normal(size=(101, 3))\n"
            "median(x); median(x, axis=0); percentile(x, 99.9, axis=0); percentile(x[:, 0], [50, 90])\n"
            "distinct([3, 1, 3])\n"
            "print('numpy.ma' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "False", out.stdout + out.stderr
