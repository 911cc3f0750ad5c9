"""A clean numeric table's text read in compiled code: the numbers ``float()`` reads, 10 times faster than numpy.

:func:`parse_rows` reads only what it can read exactly and simply; anything else makes it give up (−1) and
the caller reads the table as before (numpy's ``loadtxt``, then the careful path that names the line and
field of a mistake). Clean means: ASCII lines ending in ``\\n`` (or ``\\r\\n``; the last may lack it), blank
lines and lines whose first non-blank byte is the comment byte skipped, every other line at least ``n``
fields (what follows the ``n``-th is ignored, as ``loadtxt(usecols=range(n))`` ignores it) separated by the
delimiter (or by runs of blanks), each a plain decimal ``[+-]digits[.digits][e[+-]digits]`` with blanks
around it at most. A comment byte anywhere else, any other byte, an empty, ``nan`` or ``inf`` field give up.

Each number is exact (the nearest double to the decimal, ties to even, as ``float()``): its decimal
significand ``m`` (at most 2**53) and the power of ten ``e`` (``|e| <= 22``) are exact doubles, and one IEEE
multiplication ``m * 10**e`` or division ``m / 10**-e`` rounds their exact product once (Clinger's fast
path). A number outside that (more than 15-16 significant digits, a large exponent) gives up.
"""

import os
import threading

import numpy as np

from vanpos.numba_cache import declare_ahead_of_time, njit

_MAX_EXACT = 2**53


@njit(cache=True, nogil=True)
def parse_rows(buf, n, delimiter, comment, first_line, out, line_numbers):
    """Parse the clean table text ``buf`` (uint8, ASCII: :func:`_byte_arguments` checks) into ``out`` (rows, ``n``) float64 and ``line_numbers``
    (rows,) int64, the line of ``buf``'s first line being ``first_line``; ``delimiter`` a byte, or 32 for
    runs of blanks. Returns the number of rows, or -1 where the text is not clean (see the module) or holds
    more rows than ``out``."""
    powers = np.empty(23)
    p = 1.0
    for k in range(23):  # 10**k, each exact (10**22 < 2**53 * 2**22 is the last exactly representable)
        powers[k] = p
        p *= 10.0
    size = buf.shape[0]
    pos = 0
    row = 0
    line = first_line
    while pos < size:
        # blanks at the start of the line
        start = pos
        while pos < size and (buf[pos] == 32 or buf[pos] == 9):
            pos += 1
        if pos >= size:
            break
        c = buf[pos]
        if c == 10 or (c == 13 and pos + 1 < size and buf[pos + 1] == 10):  # a blank line
            pos += 1 if c == 10 else 2
            line += 1
            continue
        if c == comment:  # a comment line: skipped to its end, any bytes but a lone CR
            while pos < size and buf[pos] != 10:
                if buf[pos] == 13 and not (pos + 1 < size and buf[pos + 1] == 10):
                    return -1
                pos += 1
            pos += 1
            line += 1
            continue
        if row >= out.shape[0]:
            return -1
        pos = start
        for field in range(n):
            while pos < size and (buf[pos] == 32 or buf[pos] == 9):
                pos += 1
            negative = False
            if pos < size and (buf[pos] == 43 or buf[pos] == 45):
                negative = buf[pos] == 45
                pos += 1
            m = 0
            digits = 0  # significant digits in m
            seen = 0  # digits seen at all
            scale = 0  # power of ten of m's last digit
            point = False
            while pos < size:
                c = buf[pos]
                if 48 <= c <= 57:
                    if digits > 0 or c != 48:
                        if digits >= 18:
                            return -1
                        m = m * 10 + (c - 48)
                        digits += 1
                    if point:
                        scale -= 1
                    seen += 1
                elif c == 46 and not point:
                    point = True
                else:
                    break
                pos += 1
            if seen == 0:
                return -1
            if pos < size and (buf[pos] == 101 or buf[pos] == 69):
                pos += 1
                sign = 1
                if pos < size and (buf[pos] == 43 or buf[pos] == 45):
                    sign = -1 if buf[pos] == 45 else 1
                    pos += 1
                exponent = 0
                count = 0
                while pos < size and 48 <= buf[pos] <= 57:
                    if exponent < 10000:
                        exponent = exponent * 10 + (buf[pos] - 48)
                    count += 1
                    pos += 1
                if count == 0:
                    return -1
                scale += sign * exponent
            if m > _MAX_EXACT:
                return -1
            if m == 0:
                value = 0.0
            elif 0 <= scale <= 22:
                value = float(m) * powers[scale]
            elif -22 <= scale < 0:
                value = float(m) / powers[-scale]
            else:
                return -1
            out[row, field] = -value if negative else value
            while pos < size and (buf[pos] == 32 or buf[pos] == 9):
                pos += 1
            if pos >= size or buf[pos] == 10 or (buf[pos] == 13 and pos + 1 < size and buf[pos + 1] == 10):
                if field < n - 1:
                    return -1  # fewer than n fields
            elif delimiter == 32:
                if not (buf[pos - 1] == 32 or buf[pos - 1] == 9):
                    return -1  # something stuck to the number
            elif buf[pos] == delimiter:
                pos += 1
            else:
                return -1
        while pos < size and buf[pos] != 10:  # the fields after the n-th, ignored: plain bytes only
            c = buf[pos]
            if c == comment or (c < 32 and c != 9 and not (c == 13 and pos + 1 < size and buf[pos + 1] == 10)):
                return -1
            pos += 1
        line_numbers[row] = line
        row += 1
        pos += 1
        line += 1
    return row


def _arguments(lines, n, delimiter, header_lines, comment):
    """:func:`parse_rows`'s arguments for ``lines`` after ``header_lines``, or None where the text cannot be
    clean (not ASCII, a delimiter or comment of more than one character)."""
    # UTF-8 is ASCII's bytes where the text is ASCII; other text gives other bytes, which are refused there
    text = "".join(lines[header_lines:]).encode("utf-8", "surrogatepass")
    return _byte_arguments(text, 0, n, delimiter, header_lines + 1, comment)


def _byte_arguments(raw, offset, n, delimiter, first_line, comment):
    """:func:`parse_rows`'s arguments for the bytes ``raw`` from ``offset`` on (not copied), their first line
    being ``first_line``; None where they are not ASCII (the parser reads no other) or a delimiter or comment is
    more than one character."""
    if len(comment) != 1 or (delimiter is not None and len(delimiter) != 1) or not raw.isascii():
        return None
    capacity = raw.count(b"\n", offset) + 1
    return (np.frombuffer(raw, np.uint8, offset=offset), n, 32 if delimiter is None else ord(delimiter),
            ord(comment), first_line, np.empty((capacity, n)), np.empty(capacity, np.int64))


SPLIT_BYTES = 1 << 20
"""A text longer than this is parsed in two parts at once, the second in a thread (the compiled parser releases the
GIL): the drive's 6 MB IMU table takes ~20-27 ms in one."""


def _parsed(make):
    """Rows and line numbers of the arguments ``make()`` gives, parsed where compiled code is at hand; None
    where it is not, the arguments are None, or the text is not clean. A long text (:data:`SPLIT_BYTES`) is
    parsed as two runs of whole lines at once, each into its own rows of the output; the result is the same."""
    if parse_rows.at_hand(_example()) is None:
        return None
    args = make()
    function = None if args is None else parse_rows.at_hand(args)
    if function is None:
        return None
    buf, n, delimiter, comment, first_line, out, line_numbers = args
    split = _split_point(buf) if len(buf) > SPLIT_BYTES and (os.cpu_count() or 1) > 1 else None
    if split is None:
        rows = function(*args)
        return None if rows <= 0 else (out[:rows], line_numbers[:rows])
    lines = int(np.count_nonzero(buf[:split] == 10))  # the first part's lines (it ends with its last newline)
    second = [-1]  # given up, unless the thread's parse returns: its failure reads the table the careful way

    def parse_second():
        try:
            second[0] = function(buf[split:], n, delimiter, comment, first_line + lines, out[lines:],
                                 line_numbers[lines:])
        except Exception:  # noqa: BLE001 -- the careful path reads it and names any mistake
            pass

    thread = threading.Thread(target=parse_second, name="vanpos-parse")
    thread.start()
    try:
        first = function(buf[:split], n, delimiter, comment, first_line, out[:lines], line_numbers[:lines])
    finally:
        thread.join()
    if first < 0 or second[0] < 0 or first + second[0] <= 0:
        return None
    if first == lines:  # no blank or comment line in the first part: its rows run on into the second's
        return out[:lines + second[0]], line_numbers[:lines + second[0]]
    keep = np.r_[0:first, lines:lines + second[0]]
    return out[keep], line_numbers[keep]


def _split_point(buf):
    """The index just after the first newline at or after the middle of ``buf`` (uint8), or None."""
    half = len(buf) // 2
    at = np.flatnonzero(buf[half:half + 65536] == 10)
    return None if len(at) == 0 or half + int(at[0]) + 1 >= len(buf) else half + int(at[0]) + 1


def clean_rows(lines, n, delimiter, header_lines, comment):
    """:func:`parse_rows` of ``lines`` (the file's text lines) after ``header_lines``: (rows (N, n), their
    1-based line numbers), or None where the text is not clean or no compiled code is at hand without numba's
    start (:meth:`vanpos.numba_cache.Compiled.at_hand`: that start would cost more than numpy's reading of a
    table of a few megabytes). The arguments' types are those of :func:`_example`'s, so what is at hand is
    asked with those before the text is joined and the rows allocated."""
    return _parsed(lambda: _arguments(lines, n, delimiter, header_lines, comment))


def clean_bytes(raw, offset, n, delimiter, first_line, comment):
    """:func:`clean_rows` of a file's bytes ``raw`` from ``offset`` on (after its header lines; the first line
    there is line ``first_line``), read as they are: no text decoded, split, joined and encoded again (four
    copies of the file, and the page faults of each); None where they are not ASCII."""
    return _parsed(lambda: _byte_arguments(raw, offset, n, delimiter, first_line, comment))


def _example():
    """Arguments of the types :func:`clean_rows` passes (a two-number line)."""
    return _arguments(["1,2\n"], 2, ",", 0, "#")


declare_ahead_of_time(parse_rows, _example)
