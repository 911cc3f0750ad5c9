"""RTKLIB solution files (``.pos``), as written by rnx2rtkp / RTKPOST (and the demo5 fork).

Lines starting with ``%`` are header; the last of them names the columns. Each data line is the
epoch time — calendar ``yyyy/mm/dd hh:mm:ss.sss`` or GPS ``week seconds`` — in GPST (or UTC, which the
header's column line then says), then either

* llh: ``lat(deg) lon(deg) height(m) Q ns sdn sde sdu sdne sdeu sdun age ratio``, or
* xyz: ``x-ecef(m) y-ecef(m) z-ecef(m) Q ns sdx sdy sdz sdxy sdyz sdzx age ratio``,

optionally followed by velocity ``vn ve vu sdvn sdve sdvu sdvne sdveu sdvun`` (llh; east-north-UP
order is RTKLIB's vn, ve, vu) or ``vx vy vz sdvx ...`` (xyz). The cross terms are RTKLIB's *signed
square roots* of the covariances: ``cov_ne = sign(sdne) * sdne**2``. Heights are ellipsoidal.
"""

import numpy as np

from vanpos import geodesy
from vanpos.containers import GnssSolution
from vanpos.errors import VanposInputError
from vanpos.io.atomic import atomic_open
from vanpos.io.table import is_number, read_lines, require_file
from vanpos.timescale import calendar_strings, gps_seconds, gps_seconds_from_calendar, utc_to_gps


MAX_COUNT = 1e6
"""Largest quality flag or satellite count a line may hold (RTKLIB's Q is 1-6, ns a few dozen)."""

def _signed_square(x):
    return np.sign(x) * x * x


def _cov_from_rtklib(sd, cross):
    """(N, 3, 3) covariance from sigma columns (a, b, c) and signed-root cross terms (ab, bc, ca)."""
    n = sd.shape[0]
    cov = np.zeros((n, 3, 3))
    cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2] = sd[:, 0] ** 2, sd[:, 1] ** 2, sd[:, 2] ** 2
    ab, bc, ca = (_signed_square(cross[:, i]) for i in range(3))
    cov[:, 0, 1] = cov[:, 1, 0] = ab
    cov[:, 1, 2] = cov[:, 2, 1] = bc
    cov[:, 2, 0] = cov[:, 0, 2] = ca
    return cov


def _neu_cov_to_ned(cov_enu):
    """Reorder a (N, 3, 3) covariance in (n, e, u) order to NED: only the up sign flips."""
    flip = np.diag([1.0, 1.0, -1.0])
    return flip @ cov_enu @ flip


def _plain_numbers(rows, n_fields):
    """The numeric fields (N, n_fields - 2) of the split data lines ``rows``, read in compiled code where they
    are plain decimals and that code is at hand (:func:`vanpos.io.number_text.clean_rows`: the numbers
    ``float()`` reads, ~10 times faster than numpy's conversion of strings); else None."""
    from vanpos.io.number_text import clean_rows

    got = clean_rows([" ".join(row[2:n_fields]) + "\n" for row in rows], n_fields - 2, None, 0, "%")
    return None if got is None or len(got[0]) != len(rows) else got[0]


def read_pos(path) -> GnssSolution:
    """Read an RTKLIB ``.pos`` file into a GnssSolution (velocity when the file has it)."""
    path = require_file(path)
    header, rows, lines = None, [], []
    for number, line in enumerate(read_lines(path), start=1):
        if line.startswith("%"):
            if "lat" in line or "ecef" in line:
                header = line[1:].split()
            continue
        if line.strip():
            rows.append(line.split())
            lines.append(number)
    if header is None:
        raise VanposInputError("no column header line ('%  GPST  latitude(deg) ...'): not an RTKLIB .pos "
                               "file, or written with the header switched off", path, 1)
    if not rows:
        raise VanposInputError("no solution epochs", path)
    time_system = header[0].upper()
    if time_system not in ("GPST", "UTC"):
        raise VanposInputError(f"unknown time system '{header[0]}' in the column header; expected GPST or UTC",
                               path, field="time")
    xyz = any("ecef" in name for name in header)
    has_velocity = any(name.startswith(("vn", "vx")) for name in header)
    calendar = "/" in rows[0][0]
    n_fields = 2 + 13 + (9 if has_velocity else 0)
    short = next((i for i, row in enumerate(rows) if len(row) < n_fields), None)
    if short is not None:
        raise VanposInputError(f"expected {n_fields} fields, got {len(rows[short])} (truncated line?)",
                               path, lines[short])
    values = _plain_numbers(rows, n_fields)
    if values is None:  # not plain decimals (or no compiled reader at hand): numpy's reading, and its errors
        try:
            values = np.array([row[2:n_fields] for row in rows]).astype(float)
        except ValueError:
            row, col = next((i, j) for i, row in enumerate(rows) for j, x in enumerate(row[2:n_fields])
                            if not is_number(x))
            names = header[1:]
            raise VanposInputError(f"expected a number, got {rows[row][2 + col]!r}", path, lines[row],
                                   names[col] if col < len(names) else None) from None
    first, second = [row[0] for row in rows], [row[1] for row in rows]
    try:
        time = (gps_seconds_from_calendar(first, second) if calendar
                else gps_seconds(np.array(first).astype(int), np.array(second).astype(float)))
    except ValueError:
        expected = "yyyy/mm/dd hh:mm:ss" if calendar else "week seconds"
        row = next(i for i, r in enumerate(rows) if not _is_time(r[0], r[1], calendar))
        raise VanposInputError(f"expected a time as {expected}, got {' '.join(rows[row][:2])!r}", path,
                               lines[row], "time") from None
    if time_system == "UTC":
        time = utc_to_gps(time)
    bad = np.flatnonzero(np.diff(time) <= 0)
    if bad.size:
        raise VanposInputError("time stamps must increase strictly", path, lines[bad[0] + 1], "time")
    if not np.all(np.isfinite(values)):
        row = int(np.argwhere(~np.isfinite(values))[0, 0])
        raise VanposInputError("expected finite numbers", path, lines[row])

    sigma_columns = [5, 6, 7] + ([16, 17, 18] if has_velocity else [])
    not_positive = values[:, sigma_columns] <= 0
    if np.any(not_positive):  # a sigma of 0 would make a fix certain: the filter would trust it absolutely
        row, col = (int(x) for x in np.argwhere(not_positive)[0])
        names = header[1:]
        name = names[sigma_columns[col]] if sigma_columns[col] < len(names) else None
        raise VanposInputError(f"expected a sigma above 0, got {values[row, sigma_columns[col]]:g} (a solution "
                               "that states no uncertainty: scale it with sd_scale or drop the epoch)",
                               path, lines[row], name)
    for col in (3, 4):  # Q and ns: whole numbers (a 1e30 would turn into any integer as it is cast)
        column = values[:, col]
        bad = np.flatnonzero((column != np.round(column)) | (column < 0) | (column > MAX_COUNT))
        if bad.size:
            names = header[1:]
            name = names[col] if col < len(names) else ("Q", "ns")[col - 3]
            raise VanposInputError(f"expected a whole number from 0 to {MAX_COUNT:g}, got {column[bad[0]]:g}", path,
                                   lines[bad[0]], name)
    quality, n_sat = values[:, 3].astype(int), values[:, 4].astype(int)
    if xyz:
        lla = geodesy.ecef2lla(values[:, 0:3])
        C_en = geodesy.mat_en(lla[:, 0], lla[:, 1])
        cov = np.einsum("nji,njk,nkl->nil", C_en, _cov_from_rtklib(values[:, 5:8], values[:, 8:11]), C_en)
    else:
        bad = np.flatnonzero((np.abs(values[:, 0]) > 90.0) | (np.abs(values[:, 1]) > 360.0))
        if bad.size:
            hint = " (ECEF numbers under an llh header?)" if np.abs(values[bad[0], 0]) > 1e4 else ""
            raise VanposInputError(f"expected a latitude within +-90 deg and a longitude within +-360 deg, got "
                                   f"{values[bad[0], 0]:.9g}, {values[bad[0], 1]:.9g}{hint}", path, lines[bad[0]],
                                   "latitude(deg)")
        lla = np.column_stack([np.radians(values[:, 0]), np.radians(values[:, 1]), values[:, 2]])
        cov = _neu_cov_to_ned(_cov_from_rtklib(values[:, 5:8], values[:, 8:11]))
    v_n = cov_v = None
    if has_velocity:
        vel = values[:, 13:22]
        if xyz:
            v_n = np.einsum("nji,nj->ni", C_en, vel[:, 0:3])
            cov_v = np.einsum("nji,njk,nkl->nil", C_en, _cov_from_rtklib(vel[:, 3:6], vel[:, 6:9]), C_en)
        else:
            v_n = vel[:, 0:3] * np.array([1.0, 1.0, -1.0])
            cov_v = _neu_cov_to_ned(_cov_from_rtklib(vel[:, 3:6], vel[:, 6:9]))
    return GnssSolution(time, lla, cov, v_n, cov_v, quality, n_sat)


def _is_time(date, clock, calendar):
    try:
        if calendar:
            gps_seconds_from_calendar(np.array([date]), np.array([clock]))
        else:
            int(date), float(clock)
    except ValueError:
        return False
    return True



MIN_SD_M = 1e-4
"""[m] the smallest position sigma written: the file's resolution (a simulated perfect fix gets it)."""
MIN_SD_MPS = 1e-5
"""[m/s] the smallest velocity sigma written."""


def _signed_root(cov):
    return np.sign(cov) * np.sqrt(np.abs(cov))


def write_pos(path, solution: GnssSolution, program="vanpos simulate"):
    """Write ``solution`` as an RTKLIB llh ``.pos`` file (calendar GPST, velocity columns if present)."""
    cov = _neu_cov_to_ned(solution.cov_ned)  # the same flip maps NED back to (n, e, u)
    lines = [
        f"% program   : {program}\n",
        "% pos mode  : simulated\n",
        "% (lat/lon/height=WGS84/ellipsoidal,Q=1:fix,2:float,3:sbas,4:dgps,5:single,6:ppp,ns=# of satellites)\n",
    ]
    column_line = ("%  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)"
                   "   sdu(m)  sdne(m)  sdeu(m)  sdun(m) age(s)  ratio")
    if solution.v_n is not None:
        column_line += "    vn(m/s)    ve(m/s)    vu(m/s)      sdvn     sdve     sdvu    sdvne    sdveu    sdvun"
        cov_v = _neu_cov_to_ned(solution.cov_v_ned)
    lines.append(column_line + "\n")
    stamps = calendar_strings(solution.time, 3)
    for k in range(len(solution)):
        lat, lon = np.degrees(solution.lla[k, 0:2])
        c = cov[k]
        sd = np.maximum(np.sqrt(np.diag(c)), MIN_SD_M)  # a stated 0 would make the fix certain
        cross = _signed_root(np.array([c[0, 1], c[1, 2], c[2, 0]]))
        line = (f"{stamps[k]} {lat:14.9f} {lon:14.9f} {solution.lla[k, 2]:10.4f} {solution.quality[k]:3d} "
                f"{solution.n_sat[k]:3d} " + " ".join(f"{x:8.4f}" for x in (*sd, *cross)) + "   0.00    0.0")
        if solution.v_n is not None:
            cv = cov_v[k]
            v = solution.v_n[k] * np.array([1.0, 1.0, -1.0])
            line += " " + " ".join(f"{x:10.5f}" for x in v) + " " + " ".join(
                f"{x:9.5f}" for x in (*np.maximum(np.sqrt(np.diag(cv)), MIN_SD_MPS),
                                      *_signed_root(np.array([cv[0, 1], cv[1, 2], cv[2, 0]]))))
        lines.append(line + "\n")
    with atomic_open(path) as handle:
        handle.writelines(lines)
