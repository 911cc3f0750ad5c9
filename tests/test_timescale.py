"""GPST against UTC: the leap-second count at each of its steps since 1980 (IERS Bulletin C)."""

import numpy as np
import pytest
from hypothesis import given, strategies as st

from vanpos.timescale import LEAP_SECONDS, gps_seconds_from_calendar, gps_to_utc, utc_to_gps


def _utc(date, clock):
    """UTC as calendar seconds since 1980-01-06 (the same date arithmetic as GPST's)."""
    return gps_seconds_from_calendar(np.array([date]), np.array([clock]))[0]


@pytest.mark.parametrize("date, clock, leap", [
    ("1980-01-06", "00:00:00", 0), ("1981-06-30", "23:59:59", 0), ("1981-07-01", "00:00:00", 1),
    ("1998-12-31", "23:59:59", 12), ("1999-01-01", "00:00:00", 13), ("2002-06-01", "12:00:00", 13),
    ("2005-12-31", "23:59:59", 13), ("2006-01-01", "00:00:00", 14), ("2016-12-31", "23:59:59", 17),
    ("2017-01-01", "00:00:00", 18), ("2025-07-08", "19:34:18", 18)])
def test_gps_minus_utc_at_the_steps(date, clock, leap):
    utc = _utc(date, clock)
    assert utc_to_gps(utc) - utc == leap
    assert gps_to_utc(utc_to_gps(utc)) == pytest.approx(utc)


def test_every_step_of_the_table_is_one_second():
    counts = [n for _, n in LEAP_SECONDS]
    assert counts == list(range(1, len(counts) + 1))
    for date, n in LEAP_SECONDS:
        t = _utc(date, "00:00:00")
        assert utc_to_gps(t) - t == n and utc_to_gps(t - 1.0) - (t - 1.0) == n - 1


@given(st.floats(0.0, 1.5e9))
def test_round_trip(utc):
    assert gps_to_utc(utc_to_gps(utc)) == pytest.approx(utc, abs=1e-6)


def test_a_calendar_stamp_without_a_date_is_an_error_not_a_time():
    """numpy reads "" and "NaT" as no date (a time of -9.2e18 s, had it been subtracted on); the reader refuses it,
    as it refuses a malformed date."""
    import pytest

    for date in ("", "NaT", "2015/13/01"):
        with pytest.raises(ValueError):
            gps_seconds_from_calendar(np.array([date]), np.array(["00:00:00"]))
