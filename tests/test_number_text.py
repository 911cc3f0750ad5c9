"""The compiled reader of clean numeric tables (vanpos.io.number_text): every number it reads is the one
``float()`` reads, bit for bit; it gives up on everything it does not read simply; and a reader's outcome
(the arrays, or the error and its words) is the same with it as without it, on damaged files too."""

import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vanpos.errors import VanposInputError
from vanpos.io import number_text
from vanpos.io.number_text import _arguments, parse_rows

from .test_fuzz_readers import make_seeds, mutations


@pytest.fixture(scope="module")
def seeds():
    return make_seeds()


def parse(text, n, delimiter=",", header_lines=0, comment="#"):
    """parse_rows (by numba) of ``text``: (rows, line numbers), or None where it gives up."""
    args = _arguments(text.splitlines(keepends=True), n, delimiter, header_lines, comment)
    if args is None:
        return None
    rows = parse_rows(*args)
    return None if rows < 0 else (args[5][:rows], args[6][:rows])


def bits(a):
    return np.asarray(a, np.float64).view(np.int64)


FORMATS = ["%.4f", "%.9f", "%.3e", "%.12g", "%r", "%d"]


@settings(max_examples=300)
@given(st.lists(st.lists(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e12, max_value=1e12),
                         min_size=3, max_size=3), min_size=1, max_size=30),
       st.sampled_from(FORMATS), st.sampled_from([",", None]), st.booleans(), st.booleans(),
       st.lists(st.integers(0, 40), max_size=4))
def test_every_number_read_is_the_one_float_reads(rows, fmt, delimiter, crlf, final_newline, breaks):
    cells = [[(fmt % int(x)) if fmt == "%d" else (repr(x) if fmt == "%r" else fmt % x) for x in row] for row in rows]
    sep = "," if delimiter == "," else "  \t "
    lines = [sep.join(c) for c in cells]
    for at in sorted(breaks, reverse=True):  # blank and comment lines between the rows
        lines.insert(min(at, len(lines)), "# a comment, 1,2,3" if at % 2 else "   ")
    end = "\r\n" if crlf else "\n"
    text = end.join(lines) + (end if final_newline else "")
    got = parse(text, 3, delimiter)
    expected_lines = [k + 1 for k, line in enumerate(lines) if line.strip() and not line.startswith("#")]
    if got is None:  # it may give up only on numbers beyond its exact range (a power of ten beyond 1e+-22:
        # a %.3e field's is its exponent less 3)
        assert fmt in ("%r", "%.12g", "%.9f") or any(abs(x) >= 1e5 for row in rows for x in row) \
            or (fmt == "%.3e" and any(0 < abs(x) < 1e-19 for row in rows for x in row)), text
        return
    values, numbers = got
    assert np.array_equal(bits(values), bits([[float(c) for c in row] for row in cells])), text
    assert numbers.tolist() == expected_lines



@settings(max_examples=200, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.lists(st.integers(-10**6, 10**6), min_size=2, max_size=2), min_size=0, max_size=60),
       st.lists(st.integers(0, 60), max_size=6), st.booleans(), st.booleans(), st.sampled_from([",", None]),
       st.integers(0, 2))
def test_a_long_text_parsed_in_two_parts_at_once_reads_as_in_one(monkeypatch, rows, breaks, crlf, final_newline,
                                                                  delimiter, damage):
    """A text beyond SPLIT_BYTES is parsed as two runs of whole lines at once (the second in a thread): the same
    rows and line numbers as one parse, blank and comment lines in either part, and the same giving up where a
    line of either part is not clean."""
    sep = "," if delimiter == "," else " "
    lines = [sep.join(f"{x / 100:.2f}" for x in row) for row in rows]
    for at in sorted(breaks, reverse=True):
        lines.insert(min(at, len(lines)), "# note" if at % 2 else "")
    if damage and lines:
        lines[(len(lines) - 1) * (damage - 1)] += sep + "x" if delimiter == "," else "x"  # first or last line
    end = "\r\n" if crlf else "\n"
    text = end.join(lines) + (end if final_newline else "")
    raw = text.encode()
    assert parse("1,2\n", 2) is not None  # numba running: the compiled parser is at hand to clean_bytes
    monkeypatch.setattr(number_text, "SPLIT_BYTES", 1 << 60)  # (the fixture is the same for every example)
    whole = number_text.clean_bytes(raw, 0, 2, delimiter, 1, "#")
    if not damage and rows:
        assert whole is not None, text
    monkeypatch.setattr(number_text, "SPLIT_BYTES", 8)
    split = number_text.clean_bytes(raw, 0, 2, delimiter, 1, "#")
    assert (whole is None) == (split is None), text
    if whole is not None:
        assert np.array_equal(bits(whole[0]), bits(split[0])) and whole[1].tolist() == split[1].tolist(), text


def test_a_plain_imu_table_is_read_whole_not_given_up():
    text = "".join(f"2374,{243261.854 + 0.01 * k:.4f},{1752003261.854 + 0.01 * k:.4f},0.116,-0.031,0.985,-0.359,"
                   f"0.946,0.168,{261916 + 10 * k}\n" for k in range(500))
    got = parse(text, 10)
    assert got is not None and got[0].shape == (500, 10)
    assert np.array_equal(bits(got[0]), bits(np.loadtxt(text.splitlines(), delimiter=",")))


@pytest.mark.parametrize("text", [
    "1,nan,3\n", "1,inf,3\n", "1,1.5x,3\n", "1,,3\n", "1,2,3 # note\n", "1,2\r3,4\n", "1,2,\u00e93\n",
    "1,12345678901234567890,3\n", "1,1e400,3\n", "1,2\n", "0x10,2,3\n", "1_000,2,3\n", "1,2,3\n,\n",
    "1,-,3\n", "1,.,3\n", "1,2e,3\n", "1,2,3\x0c\n", "1;2;3\n", "1,2,3\n4,5\n"])
def test_it_gives_up_on_what_it_does_not_read_simply(text):
    assert parse(text, 3) is None, text


def test_extra_fields_after_the_nth_are_ignored_as_loadtxt_ignores_them():
    values, numbers = parse("1,2,3,extra field\n4,5,6\n", 3)
    assert values.tolist() == [[1, 2, 3], [4, 5, 6]] and numbers.tolist() == [1, 2]
    values, numbers = parse("h1\nh2\n1 2 3 x\n\n4 5 6\n", 3, None, header_lines=2)
    assert values.tolist() == [[1, 2, 3], [4, 5, 6]] and numbers.tolist() == [3, 5]


def _outcome(reader, path):
    try:
        result = reader(path)
    except VanposInputError as exc:
        return ("error", str(exc))
    return ("read", result)


def _same(a, b):
    if type(a) is not type(b):
        return False
    if isinstance(a, np.ndarray):
        return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if hasattr(a, "__dict__") and not isinstance(a, type):
        return _same(vars(a), vars(b))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a == b or (a != a and b != b)


@pytest.mark.parametrize("name", ["imu_table.csv", "table.csv", "wheels.csv", "imu.csv", "gnss.pos", "odo.csv"])
def test_a_damaged_table_reads_the_same_with_and_without_the_compiled_reader(seeds, name, monkeypatch):
    if name not in seeds:
        pytest.skip(f"the simulated data set has no {name}")
    data, reader = seeds[name]
    path = Path(tempfile.mkdtemp(prefix="vanpos-clean-")) / name
    used = []

    def parsing(*args):  # the compiled reader, counted where it actually parses
        used.append(1)
        return parse_rows(*args)

    def compiled(args):
        return parsing

    def none(args):
        return None

    @settings(max_examples=int(os.environ.get("VANPOS_FUZZ_EXAMPLES", 60)), deadline=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
    @given(mutations(data))
    def check(damaged):
        path.write_bytes(damaged)
        used.clear()
        with monkeypatch.context() as m:
            m.setattr(number_text.parse_rows, "at_hand", compiled, raising=False)
            with_it = _outcome(reader, path)
        assert len(used) <= 1, "the compiled reader parsed the same text twice"
        with monkeypatch.context() as m:  # numba runs in this process: say the compiled reader is not at hand
            m.setattr(number_text.parse_rows, "at_hand", none, raising=False)
            without = _outcome(reader, path)
        assert with_it[0] == without[0], (with_it, without)
        assert _same(with_it[1], without[1]), (with_it, without)

    check()
    path.write_bytes(data)
    used.clear()
    with monkeypatch.context() as m:
        m.setattr(number_text.parse_rows, "at_hand", compiled, raising=False)
        _outcome(reader, path)
    if name in ("imu_table.csv", "table.csv", "wheels.csv", "gnss.pos"):
        assert used, "the undamaged table was never parsed by the compiled reader"


def test_a_second_part_that_fails_gives_the_whole_table_up_not_half_of_it(monkeypatch):
    """Where the thread's parse of the second part raises, the text is given up (the careful path reads it), never
    returned as its first part's rows alone."""
    text = "".join(f"{k}.5,{k}.25\n" for k in range(40)).encode()
    assert parse("1,2\n", 2) is not None  # numba running: the compiled parser is at hand
    monkeypatch.setattr(number_text, "SPLIT_BYTES", 8)
    real = number_text.parse_rows.at_hand(number_text._example())

    class Failing:
        def at_hand(self, args):
            return lambda *a: real(*a) if a[4] == 1 else 1 / 0  # the second part starts at a later line

    monkeypatch.setattr(number_text, "parse_rows", Failing())
    assert number_text.clean_bytes(text, 0, 2, ",", 1, "#") is None
