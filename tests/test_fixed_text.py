"""The compiled fixed-point formatter prints exactly what printf's ``%.Nf`` prints: ties, carries,
negative zero, non-finite values; and the trajectory CSV it writes is byte for byte savetxt's."""

import io

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vanpos.io.fixed_text import MAX_MAGNITUDE, fixed_decimals, write_fixed


def _fixed(values, decimals):
    buf = io.BytesIO()
    write_fixed(buf, np.asarray(values, float)[:, None], np.array([decimals]), block=1000)
    return buf.getvalue().decode().split("\n")[:-1]


def test_against_printf_on_ties_carries_and_specials(rng):
    exact_ties = rng.integers(0, 10**6, 20000) / 2.0 ** rng.integers(1, 30, 20000)  # binary fractions: true ties
    values = np.concatenate([
        rng.normal(0, 1, 20000) * 10.0 ** rng.integers(-9, 14, 20000), exact_ties, -exact_ties,
        rng.integers(-10**6, 10**6, 2000) + 0.5,
        [0.5, 1.5, 2.5, -0.5, 0.125, 0.375, -0.0, 0.0, 1e-7, -1e-9, 5e-7, 1.5e-6, 2.675, 1.005, 999999.9999995,
         0.9999999999, 9.9999995, np.nan, np.inf, -np.inf, 243298.4990000001, MAX_MAGNITUDE * 0.999]])
    for decimals in range(16):
        expected = [f"%.{decimals}f" % x for x in values]
        got = _fixed(values, decimals)
        wrong = [(v, g, e) for v, g, e in zip(values, got, expected) if g != e]
        assert not wrong, (decimals, wrong[:3])


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=-MAX_MAGNITUDE * 0.999, max_value=MAX_MAGNITUDE * 0.999)
       | st.sampled_from([float("nan"), float("inf"), -float("inf"), -0.0]), st.integers(0, 15))
def test_any_value_as_printf(value, decimals):
    assert _fixed([value], decimals) == [f"%.{decimals}f" % value]


def test_trimmed_text_is_printfs_without_trailing_zeros(rng):
    """``trim`` drops the trailing zero decimals and a bare point of printf's text, and nothing else."""
    from vanpos.io.fixed_text import format_rows

    values = np.concatenate([rng.normal(0, 1, 3000) * 10.0 ** rng.integers(-6, 10, 3000),
                             [0.0, -0.0, 100.0, 10.5, 1e-12, -2.5, 7.0, np.nan, np.inf]])
    for decimals in range(8):
        dec = np.full(len(values), decimals, np.int64)
        buf = np.empty(len(values) * (decimals + 19) + 1, np.uint8)
        used = format_rows(values[None, :], dec, ord(","), buf, True)
        got = bytes(buf[:used]).decode().rstrip("\n").split(",")
        expected = [t.rstrip("0").rstrip(".") if "." in t else t for t in (f"%.{decimals}f" % x for x in values)]
        assert got == expected


def test_only_fixed_formats_qualify():
    assert fixed_decimals(["%.6f", "%.11f"]).tolist() == [6, 11]
    assert fixed_decimals(["%.6f", "%.3e"]) is None and fixed_decimals(["%d"]) is None and fixed_decimals(["%.16f"]) is None


def test_trajectory_csv_is_savetxts_text(tmp_path, rng, monkeypatch):
    from vanpos.containers import Trajectory
    from vanpos.io.csv_table import write_numeric_csv
    from vanpos.io.trajectory_csv import write_trajectory_csv

    n = 3000
    lla = np.column_stack([np.radians(36.0 + rng.normal(0, 0.01, n)), np.radians(127.0 + rng.normal(0, 0.01, n)),
                           rng.normal(70, 5, n)])
    traj = Trajectory(2374 * 604800.0 + 243000.0 + np.arange(n) * 0.005, lla, rng.normal(0, 10, (n, 3)),
                      rng.uniform(-np.pi, np.pi, (n, 3)), rng.uniform(0, 1, (n, 3)), rng.uniform(0, 1, (n, 3)),
                      rng.uniform(0, 0.01, (n, 3)))
    write_trajectory_csv(tmp_path / "fast.csv", traj)
    import vanpos.io.fixed_text

    monkeypatch.setattr(vanpos.io.fixed_text, "fixed_decimals", lambda formats: None)  # numpy's savetxt
    write_trajectory_csv(tmp_path / "savetxt.csv", traj)
    assert (tmp_path / "fast.csv").read_bytes() == (tmp_path / "savetxt.csv").read_bytes()
    assert len((tmp_path / "fast.csv").read_text().splitlines()) == n + 1
    monkeypatch.undo()
    write_numeric_csv(tmp_path / "slow.csv", {"a": [1.0, 2e20]}, ["%.3f"])  # beyond the compiled range
    assert (tmp_path / "slow.csv").read_text() == "a\n1.000\n200000000000000000000.000\n"
