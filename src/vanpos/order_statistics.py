"""Medians, percentiles and distinct values of arrays, the numbers numpy gives, without importing ``numpy.ma``.

numpy 2's ``np.median`` (of floats), ``np.percentile`` (linear interpolation) and ``np.unique`` (values only)
look up ``np.ma``, which numpy imports on first use: 17-35 ms on the run's critical thread, for sample steps,
stop detection, quality flags and a unit check. These give the same results, bit for bit (the same order
statistics by ``np.partition``, combined by numpy's own formulas; ``np.unique(..., return_counts=True)``),
and do not. A run of ``vanpos process`` imports no ``numpy.ma`` (a test holds it): use these in its path.
"""

import numpy as np


def median(values, axis=None):
    """``np.median(values, axis=axis)``, bit for bit: the middle value, or the mean of the middle two
    (``(a + b) / 2``, as ``np.mean`` of two); NaN for a slice holding a NaN and for no values; a float for
    ``axis`` None, else an array without ``axis``."""
    a, n = _along_first(values, axis)
    if n == 0:
        return np.full(a.shape[1:], np.nan)[()]
    half = n // 2
    a.partition(sorted({half - 1 if n % 2 == 0 else half, half, n - 1}), axis=0)
    result = a[half] if n % 2 else (a[half - 1] + a[half]) / 2.0
    nan = np.isnan(a[-1])  # a NaN partitions last
    if np.any(nan):
        result = np.where(nan, np.nan, result)
    return result[()] if np.ndim(result) == 0 else result


def percentile(values, q, axis=None):
    """``np.percentile(values, q, axis=axis)`` (method "linear"), bit for bit: ``q`` [%] a scalar or 1-D; the
    result has ``q``'s shape prepended to that of ``values`` without ``axis`` (a float for a scalar ``q`` and
    ``axis`` None). A slice holding a NaN gives NaN. ``values`` must not be empty along ``axis``."""
    a, n = _along_first(values, axis)
    if n == 0:
        raise ValueError("percentile of no values")
    virtual = np.asarray((n - 1) * np.true_divide(q, 100), dtype=float)
    lower = np.array(np.floor(virtual))
    upper = np.array(lower + 1.0)
    beyond = virtual >= n - 1
    lower[beyond] = upper[beyond] = -1  # the largest value (numpy's rule: the weight then takes it whole)
    before = virtual < 0
    lower[before] = upper[before] = 0
    gamma = (virtual - lower).reshape(virtual.shape + (1,) * (a.ndim - 1))
    lower, upper = lower.astype(np.intp), upper.astype(np.intp)
    a.partition(sorted({0, n - 1} | {int(i) % n for i in np.concatenate([lower.ravel(), upper.ravel()])}), axis=0)
    below, above = a[lower], a[upper]
    step = above - below
    result = np.where(gamma >= 0.5, above - step * (1 - gamma), below + step * gamma)  # numpy's lerp
    nan = np.isnan(a[-1])  # a NaN partitions last
    if np.any(nan):
        result[..., nan] = np.nan
    return result[()] if result.ndim == 0 else result


def _along_first(values, axis):
    """A float copy of ``values`` with ``axis`` first (flattened where None; the caller partitions it in place),
    and its length along it."""
    a = np.array(values, dtype=float)
    a = a.ravel() if axis is None else np.moveaxis(a, axis, 0)
    return a, a.shape[0]


def distinct(values):
    """The sorted distinct values of ``values`` (flattened): ``np.unique(values)``."""
    return np.unique(values, return_counts=True)[0]
