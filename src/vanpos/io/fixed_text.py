"""Fixed-point text of numeric tables in compiled code: what ``"%.Nf" % x`` prints, 20-40 times faster.

Each value is rounded exactly as C's ``printf`` rounds it (to nearest on the exact binary value, a
true tie to even): the integer and fractional parts are split exactly, the fraction times ``10**N``
is formed with its rounding error (Dekker's two-product), and that error decides the ties the product
alone cannot. Non-finite values print as ``nan``, ``inf``, ``-inf``, and a negative value that rounds to
zero keeps its sign (``-0.00``), as ``printf`` does. A table holding a value of magnitude 1e15 or more
(beyond what an integer holds at these scales) is left to Python's formatting by the caller, as are
formats other than ``%.Nf`` (:func:`fixed_decimals` says which qualify).
"""

import math
import re

import numpy as np

from vanpos.numba_cache import njit

MAX_MAGNITUDE = 1e15
"""Largest magnitude the compiled formatter handles (its integer part in an int64, exactly)."""
_MAX_DECIMALS = 15
_SPLIT = 134217729.0  # 2**27 + 1, Veltkamp's splitter for float64


def fixed_decimals(formats):
    """The decimals of printf formats that are all ``%.Nf`` (N <= 15), or None where one is not."""
    out = []
    for fmt in formats:
        match = re.fullmatch(r"%\.(\d+)f", fmt)
        if match is None or int(match.group(1)) > _MAX_DECIMALS:
            return None
        out.append(int(match.group(1)))
    return np.array(out, np.int64)


@njit(cache=True)
def _two_product(a, b):
    """(p, e): p = fl(a b) and e its exact error, a b = p + e (no FMA needed)."""
    p = a * b
    t = _SPLIT * a
    ah = t - (t - a)
    al = a - ah
    t = _SPLIT * b
    bh = t - (t - b)
    bl = b - bh
    e = ((ah * bh - p) + ah * bl + al * bh) + al * bl
    return p, e


@njit(cache=True)
def _put_int(buf, pos, value, width):
    """Write the non-negative ``value`` (uint64) with at least ``width`` digits at ``buf[pos:]``; new position."""
    count = 1
    rest = value // np.uint64(10)
    while rest > np.uint64(0):
        count += 1
        rest //= np.uint64(10)
    count = max(count, width)
    ten = np.uint64(10)
    for i in range(count - 1, -1, -1):
        q = value // ten
        buf[pos + i] = np.uint8(48 + (value - q * ten))
        value = q
    return pos + count


@njit(cache=True)
def _put_word(buf, pos, word):
    for i in range(len(word)):
        buf[pos + i] = word[i]
    return pos + len(word)


@njit(cache=True, nogil=True)
def format_rows(table, decimals, delimiter, buf, trim=False):
    """Write the rows of ``table`` (N, C) as text into ``buf`` (uint8, large enough: :func:`row_bound`),
    column ``c`` with ``decimals[c]`` decimals, ``delimiter`` between columns and a newline after each
    row; returns the number of bytes written, or -1 at a finite value of magnitude :data:`MAX_MAGNITUDE`
    or more (the caller formats the table otherwise). With ``trim``, a value's trailing zero decimals
    and a point left bare are dropped (``2.50`` -> ``2.5``, ``3.00`` -> ``3``)."""
    nan = np.array([110, 97, 110], np.uint8)
    inf = np.array([105, 110, 102], np.uint8)
    pos = 0
    n_rows, n_cols = table.shape
    scales = np.empty(n_cols)
    for c in range(n_cols):
        scales[c] = 10.0 ** decimals[c]
    for r in range(n_rows):
        for c in range(n_cols):
            if c:
                buf[pos] = delimiter
                pos += 1
            x = table[r, c]
            if math.isnan(x):
                pos = _put_word(buf, pos, nan)
                continue
            if math.copysign(1.0, x) < 0.0:
                buf[pos] = 45  # '-'
                pos += 1
            a = abs(x)
            if math.isinf(a):
                pos = _put_word(buf, pos, inf)
                continue
            if a >= MAX_MAGNITUDE:
                return -1
            d = decimals[c]
            scale = scales[c]
            whole = math.floor(a)
            frac = a - whole  # exact
            p, e = _two_product(frac, scale)
            digits = math.floor(p)
            rest = p - digits  # exact; the fraction's remainder is rest + e
            # (rest == 0 with e < 0: just below the integer p, which is still the nearest)
            last = digits if d > 0 else whole  # a tie goes to the even last printed digit
            if rest > 0.5 or (rest == 0.5 and (e > 0.0 or (e == 0.0 and np.int64(last) % 2 == 1))):
                digits += 1.0
            whole_i = np.uint64(whole)
            digits_i = np.uint64(digits)
            if digits_i >= np.uint64(scale):
                whole_i += np.uint64(1)
                digits_i -= np.uint64(scale)
            pos = _put_int(buf, pos, whole_i, 1)
            if d > 0:
                buf[pos] = 46  # '.'
                pos += 1
                pos = _put_int(buf, pos, digits_i, d)
                if trim:
                    while buf[pos - 1] == 48:  # '0'
                        pos -= 1
                    if buf[pos - 1] == 46:
                        pos -= 1
        buf[pos] = 10
        pos += 1
    return pos


def row_bound(decimals):
    """Most bytes one row can take (sign, 16 integer digits, point, decimals, delimiter per column)."""
    return int(np.sum(decimals + 19)) + 1


def write_fixed(handle, columns, decimals, delimiter=",", block=65536):
    """Write the table of ``columns`` ((N,) float arrays, or one (N, C) array) to the binary ``handle`` as
    :func:`format_rows` prints it, ``block`` rows at a time (so no whole-table copy is made); False
    (and the handle's text incomplete) where a finite value reaches :data:`MAX_MAGNITUDE`."""
    if isinstance(columns, np.ndarray):
        columns = list(np.asarray(columns, dtype=np.float64).T)
    decimals = np.ascontiguousarray(decimals, dtype=np.int64)
    n = len(columns[0]) if len(columns) else 0
    buf = np.empty(row_bound(decimals) * min(block, max(n, 1)), np.uint8)
    table = np.empty((min(block, max(n, 1)), len(columns)))
    for start in range(0, n, block):
        rows = min(block, n - start)
        for c, column in enumerate(columns):
            table[:rows, c] = column[start:start + rows]
        used = format_rows(table[:rows], decimals, ord(delimiter), buf)
        if used < 0:
            return False
        handle.write(memoryview(buf)[:used])
    return True
