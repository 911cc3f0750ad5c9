"""Measurement kinds and the measurements of one run, in columns.

:data:`KIND_TABLE` is the one owner of the measurement schema: each :class:`MeasurementKind` row
gives its code, name, row names and units, and which row (if any) resets the slaved vertical channel
of a vertical-reset layout (``paper19``). The compiled loop gets that table as arrays
(:func:`kind_arrays`) and one h-function per kind (:mod:`vanpos.filter.kernel`); an unknown code is
an error on the Python side and in the loop. Adding a kind is one row here, one h-function and one
branch of the kernel's dispatcher, and one builder on :class:`Measurements`.

A measurement has any number of rows. :class:`Measurements` keeps what the builders add as chunks
(one source, one kind, a fixed row count each) and packs them once, sorted by time, into ragged
columns for the loop (:meth:`Measurements.pack`): values ``(R,)`` with ``row_start`` ``(M + 1,)``,
covariances flattened row-major with ``cov_start`` ``(M + 1,)``. Results come back per measurement
(status, NIS) and per row (innovation), and :meth:`Measurements.rows_of` turns a source's rows back
into an ``(M_s, rows)`` table.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from vanpos.errors import VanposInputError
from vanpos.order_statistics import median
from vanpos.timescale import week_tow

USED, REJECTED, NOT_REACHED, FORCED, RESET, REALIGN = 1, 0, -1, 2, 3, 4
"""Measurement status. FORCED: used after ``max_rejections`` consecutive rejections of its source, with
the covariance inflated so that its innovation fits: a filter that rejects everything it is told has
lost its way, and inflating lets the measurements bring it back instead of leaving it to coast.
RESET: such a measurement of a kind that re-initialises a block, after a run of rejections whose
innovations are one vector (a GNSS position after a persistent jump, not a filter drifting away): the
block's variance grows by the innovation's square before the update (process noise), so the
jump moves that block alone — the position, not the attitude — and the smoother does not carry it back
across the reset. REALIGN: such a measurement of a kind that re-aligns (a GNSS velocity while moving,
the run's innovations growing: the filter has lost its heading): the heading is turned to the course and
the velocity set to the measured one, their variances grown by the change, instead of forcing the
measurement into a wrong attitude; or a position with a course (:class:`PackedMeasurements`) that
disagrees with the heading beyond the kernel's ``REALIGN_SIGMAS``: re-aligned to that course, then taken
against the re-aligned state."""


@dataclass(frozen=True)
class MeasurementKind:
    """One kind of measurement.

    ``rows``: the row names (in the order of ``value``); ``units``: SI unit of each row;
    ``reset_block`` / ``reset_row``: in a vertical-reset layout the row ``reset_row`` does not enter the
    filter but sets the vertical element of block ``reset_block`` (``pos``: the height, ``vel``: the
    down velocity) directly, the innovation times ``reset_sign`` added to it (the innovation is in the
    down sense: +1 for the height, -1 for the down velocity). ``reinitialises``: the block (its rows in
    the order of the measurement's) a forced measurement re-initialises (status RESET) instead of
    inflating the navigation covariance; ``realigns``: a forced measurement of this kind re-aligns the
    heading to its course while moving (status REALIGN).
    """

    code: int
    name: str
    rows: tuple
    units: tuple
    meaning: str
    reset_block: str | None = None
    reset_row: int = -1
    reset_sign: float = 1.0
    reinitialises: str | None = None
    realigns: bool = False


KIND_TABLE = (
    MeasurementKind(0, "position", ("n", "e", "d"), ("m",) * 3,
                    "antenna lla through the lever arm (value: lat, lon [rad], h [m]; covariance NED)",
                    "pos", 2, 1.0, "pos"),
    MeasurementKind(1, "velocity", ("n", "e", "d"), ("m/s",) * 3, "antenna NED velocity through the lever arm",
                    "vel", 2, -1.0, realigns=True),
    MeasurementKind(2, "zero_velocity", ("n", "e", "d"), ("m/s",) * 3, "IMU point at rest: v_n = 0",
                    "vel", 2, -1.0),
    MeasurementKind(3, "heading", ("heading",), ("rad",), "heading of the body x axis"),
    MeasurementKind(4, "baseline", ("azimuth", "elevation"), ("rad", "rad"),
                    "azimuth atan2(dE, dN) and elevation atan2(-dD, |dNE|) of a twin-antenna baseline C_nb l "
                    "(the baseline l in b given as the lever arm): the paper's eq. 1 for any mounting"),
    MeasurementKind(5, "body_velocity", ("x", "y", "z"), ("m/s",) * 3,
                    "velocity in b of the point at the lever arm, v_b = C_bn v_n + omega_ib_b x l (the "
                    "non-holonomic constraint: rows y and z, value 0)"),
    MeasurementKind(6, "odometer", ("x", "y", "z"), ("m/s",) * 3,
                    "the wheel point's speed (the norm of its velocity, signed by its forward component) in row x, "
                    "the odometer's speed divided by 1 + k (k: the odometer scale); rows y and z as body_velocity"),
    MeasurementKind(7, "height", ("h",), ("m",),
                    "ellipsoidal height of the point at the lever arm: a known height (a surveyed "
                    "benchmark, a road of known profile) or a calibrated barometer", "pos", 0, 1.0),
    MeasurementKind(8, "zero_rate", ("x", "y", "z"), ("rad/s",) * 3,
                    "a parked vehicle does not turn: the gyro's mean rate over an interval, corrected by the "
                    "estimated gyro errors, is the Earth rate in b (value: the measured mean rate)"),
    MeasurementKind(9, "odometer_unsigned", ("x", "y", "z"), ("m/s",) * 3,
                    "as odometer, for a wheel speed without a sign (a CAN bus's): row x the norm of the wheel "
                    "point's velocity, forward or reversing"),
)
"""Every measurement kind, by code (the code is the row's index)."""
KIND = {k.name: k for k in KIND_TABLE}
POSITION, VELOCITY, ZERO_VELOCITY, HEADING, BASELINE, BODY_VELOCITY, ODOMETER, HEIGHT, ZERO_RATE, \
    ODOMETER_UNSIGNED = (KIND[name].code for name in ("position", "velocity", "zero_velocity", "heading", "baseline",
                                                      "body_velocity", "odometer", "height", "zero_rate",
                                                      "odometer_unsigned"))
if any(k.code != i for i, k in enumerate(KIND_TABLE)):
    raise AssertionError("KIND_TABLE codes must be 0, 1, 2, ... in order")


_VERTICAL_NAV_STATE = {"pos": 2, "vel": 5}
"""Where the down element of a block sits in the navigation state (lat, lon, h, v_n, q_nb) of
:mod:`vanpos.ins.strapdown`: the height and the down velocity."""


def kind_arrays():
    """The kind table for the compiled loop: per kind code, the navigation-state index its
    vertical-reset row sets (-1: none), that row, the sign of the innovation's share, the start of the
    physical block a forced measurement re-initialises (-1: none), and whether a forced one re-aligns."""
    from vanpos.filter.layout import BLOCKS

    state = np.array([-1 if k.reset_block is None else _VERTICAL_NAV_STATE[k.reset_block] for k in KIND_TABLE],
                     np.int64)
    row = np.array([k.reset_row for k in KIND_TABLE], np.int64)
    sign = np.array([k.reset_sign for k in KIND_TABLE], float)
    reinit = np.array([-1 if k.reinitialises is None else BLOCKS[k.reinitialises] for k in KIND_TABLE], np.int64)
    realign = np.array([k.realigns for k in KIND_TABLE], np.bool_)
    return state, row, sign, reinit, realign


@dataclass
class _Chunk:
    source: str
    kind: int
    time: np.ndarray       # (M,)
    value: np.ndarray      # (M, r)
    cov: np.ndarray        # (M, r, r)
    lever_arm_m: np.ndarray    # (M, 3)
    use: np.ndarray        # (M, r) rows that enter the filter
    course: np.ndarray | None = None   # (M, 3) re-alignment course, see PackedMeasurements


@dataclass
class PackedMeasurements:
    """Measurements in ragged columns sorted by time (stable: equal times keep the order they were added).

    Per measurement (M,): ``time`` GPS s, ``kind``, ``source`` (index into ``sources``), ``lever_arm_m``
    (M, 3); ``row_start`` (M + 1,) into the per-row ``value``, ``use`` (R,); ``cov_start`` (M + 1,) into
    ``cov`` (row-major blocks). ``course`` (M, 3): a horizontal velocity north, east [m/s] and its variance per
    axis [m^2/s^2] that a forced measurement of this one's source may re-align the heading to (a position's,
    from differences of the fixes where the source has no velocity measurement), never a measurement
    itself; NaN where there is none.
    """

    time: np.ndarray
    kind: np.ndarray
    source: np.ndarray
    lever_arm_m: np.ndarray
    row_start: np.ndarray
    value: np.ndarray
    use: np.ndarray
    cov_start: np.ndarray
    cov: np.ndarray
    sources: list
    course: np.ndarray = None

    def __post_init__(self):
        if self.course is None:
            self.course = np.full((len(self.time), 3), np.nan)

    def __len__(self):
        return len(self.time)

    @property
    def row_count(self):
        """(M,) rows of each measurement."""
        return np.diff(self.row_start)

    @property
    def used_rows(self):
        """(M,) rows of each measurement that enter the filter."""
        return np.add.reduceat(self.use, self.row_start[:-1]) if len(self.use) else np.zeros(len(self), np.int64)

    def rows_of(self, per_row, select):
        """A per-row array (R,) as a table (K, r) for the measurements ``select`` (K,), which must all
        have the same row count ``r`` (those of one source do)."""
        idx = np.flatnonzero(select) if np.asarray(select).dtype == bool else np.asarray(select)
        if len(idx) == 0:
            return np.zeros((0, 0))
        counts = self.row_count[idx]
        if np.any(counts != counts[0]):
            raise ValueError("measurements of different row counts")
        return np.asarray(per_row)[self.row_start[idx][:, None] + np.arange(counts[0])]

    def variance_of_row(self, select, row):
        """(K,) variance of row ``row`` of the measurements ``select``."""
        idx = np.flatnonzero(select) if np.asarray(select).dtype == bool else np.asarray(select)
        r = self.row_count[idx]
        return self.cov[self.cov_start[idx] + row * r + row]


@dataclass
class Measurements:
    """The measurements of one run, added by source; see :data:`KIND_TABLE` for the kinds.

    Builders take SI units, GPS seconds and body-frame lever arms ``lever_arm_m`` (IMU to the measured
    point, b [m]); ``parked_windows`` are the (start, end) GPS-second windows given to
    :meth:`add_zero_velocity` (the vehicle stands still there).
    """

    chunks: list = field(default_factory=list)
    sources: list = field(default_factory=list)
    parked_windows: list = field(default_factory=list)
    _packed: PackedMeasurements | None = field(default=None, init=False, repr=False)

    @classmethod
    def empty(cls):
        """True when no measurement has been added."""
        return cls()

    def add(self, source, kind, time, value, cov, lever_arm_m, use=None, course=None):
        """Measurements of one ``source`` and ``kind`` (code or name): ``time`` (M,), ``value`` (M, r),
        ``cov`` (M, r, r), ``lever_arm_m`` (3,) or (M, 3), ``use`` (r,) or (M, r) rows that enter the filter
        (default all), ``course`` (M, 3) or None (:class:`PackedMeasurements`). A used row with a non-finite
        value or a variance that is not positive is an error naming the source: believed exactly, or never
        usable, it would mislead the filter."""
        code = KIND[kind].code if isinstance(kind, str) else int(kind)
        if not 0 <= code < len(KIND_TABLE):
            raise VanposInputError(f"unknown measurement kind {kind!r}; expected one of: "
                                   f"{', '.join(k.name for k in KIND_TABLE)}", field="measurement kind")
        time = np.asarray(time, dtype=float).reshape(-1)
        n = len(time)
        r = len(KIND_TABLE[code].rows)
        value = np.asarray(value, dtype=float).reshape(n, r)
        cov = np.asarray(cov, dtype=float).reshape(n, r, r)
        use = np.broadcast_to(np.ones(r, np.int64) if use is None else np.asarray(use, np.int64), (n, r))
        lever = np.broadcast_to(np.asarray(lever_arm_m, dtype=float), (n, 3))
        used = use.astype(bool)
        variance = np.diagonal(cov, axis1=1, axis2=2)
        bad = np.flatnonzero(~np.isfinite(time) | np.any(used & ~np.isfinite(value), axis=1)
                             | np.any(used & ~(np.isfinite(variance) & (variance > 0)), axis=1))
        if bad.size:  # a zero variance would be a measurement believed exactly; NaN one never used
            k = bad[0]
            week, tow = week_tow(time[k]) if np.isfinite(time[k]) else (None, float(time[k]))
            when = f"GPS week {int(week)}, {float(tow):.3f} s of week" if week is not None else f"time {tow}"
            raise VanposInputError(f"{bad.size} measurement(s) with a non-finite value or a variance that is not "
                                   f"positive, the first at {when}: value {value[k].tolist()}, variance "
                                   f"{variance[k].tolist()}", field=source)
        if source not in self.sources:  # one source per name: the report counts by source
            self.sources.append(source)
        if course is not None:
            course = np.asarray(course, dtype=float).reshape(n, 3)
        self.chunks.append(_Chunk(source, code, time, value, cov, lever, use, course))
        self._packed = None
        return self

    def pack(self) -> PackedMeasurements:
        """Everything added so far in ragged columns sorted by time (computed once, then kept)."""
        if self._packed is not None:
            return self._packed
        chunks = self.chunks
        if not chunks:
            empty = np.zeros(0)
            self._packed = PackedMeasurements(empty, np.zeros(0, np.int64), np.zeros(0, np.int64),
                                              np.zeros((0, 3)), np.zeros(1, np.int64), empty,
                                              np.zeros(0, np.int64), np.zeros(1, np.int64), empty, list(self.sources))
            return self._packed
        time = np.concatenate([c.time for c in chunks])
        order = np.argsort(time, kind="stable")
        where = np.empty(len(order), np.int64)  # where each measurement, in the order added, ends up
        where[order] = np.arange(len(order))
        counts = np.array([len(c.time) for c in chunks])
        rows = np.repeat([c.value.shape[1] for c in chunks], counts)[order]
        row_start = np.concatenate([[0], np.cumsum(rows)])
        cov_start = np.concatenate([[0], np.cumsum(rows * rows)])
        value = np.empty(row_start[-1])
        use = np.empty(row_start[-1], np.int64)
        cov = np.empty(cov_start[-1])
        course = np.full((len(order), 3), np.nan)
        first = 0
        for c, n in zip(chunks, counts):
            at = where[first:first + n]
            r = c.value.shape[1]
            value[row_start[at][:, None] + np.arange(r)] = c.value
            use[row_start[at][:, None] + np.arange(r)] = c.use
            cov[cov_start[at][:, None] + np.arange(r * r)] = c.cov.reshape(n, r * r)
            if c.course is not None:
                course[at] = c.course
            first += n
        self._packed = PackedMeasurements(
            time[order], np.repeat([c.kind for c in chunks], counts)[order],
            np.repeat([self.sources.index(c.source) for c in chunks], counts)[order],
            np.ascontiguousarray(np.concatenate([c.lever_arm_m for c in chunks])[order]), row_start, value, use, cov_start,
            cov, list(self.sources), course)
        return self._packed

    # --- builders, one per kind -------------------------------------------------------------------

    def add_gnss(self, name, gnss, lever_arm_m, velocity=True, correlated=None, white_factor=None,
                 velocity_factor=None, course=True):
        """GNSS position (and velocity, where the solution has it) of one antenna.

        Without velocity measurements (none in the solution, or ``velocity`` false) and with ``course``,
        each position carries the course of the fixes' differences over
        :data:`~vanpos.ins.alignment.COURSE_BASELINE_S` to re-align a lost heading to
        (:class:`PackedMeasurements`), as a velocity measurement's own value is; none where the difference
        spans a gap in the fixes (more than 1.5 times its usual span).

        ``correlated``: the correlated GNSS position error the filter carries as a state
        (:class:`vanpos.filter.noise.GnssErrorModel`), or None. The solution's covariance is the total
        error; the state carries the correlated part, so the position's R is the rest (the total minus
        the correlated variance on the diagonal, at least :data:`WHITE_FLOOR` of the total), counted once.
        ``white_factor`` / ``velocity_factor`` (M,): variance factors on that white part and on the velocity
        covariance (the innovations' evidence, :func:`vanpos.filter.integration.gnss_variance_factors`).
        """
        lever = np.asarray(lever_arm_m, dtype=float)
        cov = gnss.cov_ned
        if correlated is not None:
            cov = white_part(cov * correlated.stated_scale ** 2, correlated.sd_ned)
        if white_factor is not None:
            cov = cov * np.asarray(white_factor, dtype=float)[:, None, None]
        with_velocity = velocity and gnss.v_n is not None
        along = None
        if course and not with_velocity and len(gnss) >= 3:
            from vanpos.ins.alignment import COURSE_BASELINE_S, gnss_velocity

            # the fixes' total covariance (its correlated part largely cancels over 2 s: on the safe side),
            # times the factor (>= 1) the innovations gave the positions: a file's optimistic sigmas are not
            # taken for the course's
            total = gnss.cov_ned if white_factor is None else \
                gnss.cov_ned * np.asarray(white_factor, dtype=float)[:, None, None]
            v, cov_v, t_lo, t_hi = gnss_velocity(replace(gnss, cov_ned=total, v_n=None, cov_v_ned=None),
                                                 baseline_s=COURSE_BASELINE_S, spans=True)
            along = np.column_stack([v[:, 0], v[:, 1], 0.5 * (cov_v[:, 0, 0] + cov_v[:, 1, 1])])
            # none across a gap in the fixes: a chord there is off by half the turn it spans
            usual = max(COURSE_BASELINE_S, 2.0 * float(median(np.diff(gnss.time))))
            along[t_hi - t_lo > 1.5 * usual] = np.nan
        self.add(f"{name} position", POSITION, gnss.time, gnss.lla, cov, lever, course=along)
        if with_velocity:
            cov_v = gnss.cov_v_ned
            if velocity_factor is not None:
                cov_v = cov_v * np.asarray(velocity_factor, dtype=float)[:, None, None]
            self.add(f"{name} velocity", VELOCITY, gnss.time, gnss.v_n, cov_v, lever)
        return self

    def add_heading(self, name, time, heading, sd):
        """Heading of the body x axis [rad] with sigma ``sd`` [rad] ((M,) or scalar)."""
        time = np.asarray(time, dtype=float)
        var = np.broadcast_to(np.asarray(sd, dtype=float) ** 2, time.shape)
        return self.add(name, HEADING, time, np.asarray(heading, dtype=float), var, np.zeros(3))

    def add_baseline(self, name, time, azimuth, elevation, sd_azimuth, sd_elevation, baseline_b):
        """Azimuth and elevation [rad] of a twin-antenna baseline ``baseline_b`` (secondary -> primary,
        b, [m]) with their sigmas [rad] ((M,) or scalars); ``elevation`` None uses the azimuth only."""
        time = np.asarray(time, dtype=float)
        n = len(time)
        value = np.zeros((n, 2))
        cov = np.zeros((n, 2, 2))
        value[:, 0] = azimuth
        cov[:, 0, 0] = np.broadcast_to(np.asarray(sd_azimuth, dtype=float) ** 2, n)
        if elevation is None:
            cov[:, 1, 1] = 1.0
            use = (1, 0)
        else:
            value[:, 1] = elevation
            cov[:, 1, 1] = np.broadcast_to(np.asarray(sd_elevation, dtype=float) ** 2, n)
            use = (1, 1)
        return self.add(name, BASELINE, time, value, cov, np.asarray(baseline_b, dtype=float), use)

    def add_height(self, name, time, height_m, sd_m, lever_arm_m=(0.0, 0.0, 0.0)):
        """Ellipsoidal height [m] of the point at ``lever_arm_m`` (IMU to it, b [m]) with sigma ``sd_m`` [m]
        ((M,) or scalars)."""
        time = np.asarray(time, dtype=float)
        sd = np.broadcast_to(np.asarray(sd_m, dtype=float), time.shape)
        return self.add(name, HEIGHT, time, np.broadcast_to(np.asarray(height_m, dtype=float), time.shape), sd ** 2,
                        np.asarray(lever_arm_m, dtype=float))

    def add_nonholonomic(self, imu_time, lever_arm_m, sd_mps=(0.1, 0.1), rate_hz=10.0, skip_windows=()):
        """The non-holonomic constraint: zero lateral and vertical velocity in b of the point at
        ``lever_arm_m`` (IMU to where the rear wheels touch the road, b [m]), every ``1 / rate_hz`` s over
        the IMU span outside ``skip_windows`` (parked: zero velocity covers it). ``sd_mps``: sigmas of
        the lateral and vertical rows, allowing for side slip, bumps and a residual mounting angle."""
        sd_y, sd_z = np.broadcast_to(np.asarray(sd_mps, dtype=float), (2,))
        if not (sd_y > 0 and sd_z > 0 and rate_hz > 0):
            raise VanposInputError(f"expected positive sigmas and rate, got {sd_mps}, {rate_hz}",
                                   field="nonholonomic")
        t = np.arange(imu_time[0], imu_time[-1], 1.0 / rate_hz)[1:]
        keep = np.ones(len(t), bool)
        for start, end in skip_windows:
            keep &= ~((t >= start) & (t <= end))
        t = t[keep]
        cov = np.zeros((len(t), 3, 3))
        cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2] = 1.0, sd_y ** 2, sd_z ** 2
        return self.add("non-holonomic constraint", BODY_VELOCITY, t, np.zeros((len(t), 3)), cov,
                        np.asarray(lever_arm_m, dtype=float), (0, 1, 1))

    def add_odometer(self, odometer, lever_arm_m, sd_mps=0.05, nonholonomic_sd_mps=None, min_interval_s=0.0,
                     signed=None):
        """Odometer speed (distance increment over its interval, at the interval's middle) of the
        wheel point at ``lever_arm_m`` (IMU to it, b [m]), sigma ``sd_mps``; with ``nonholonomic_sd_mps``
        (lateral, vertical) the same rows carry the non-holonomic constraint. Increments are summed
        over at least ``min_interval_s`` (a fine-grained odometer counts few ticks per sample).
        ``signed``: the increments count down when the vehicle reverses (an encoder with a direction);
        False: a speed without a sign, the norm of the wheel's velocity either way (a CAN bus's wheel
        speed); None: signed where any increment is negative, else without a sign (the same for a
        vehicle that only drives forward)."""
        time = np.asarray(odometer.time, dtype=float)
        dist = np.asarray(odometer.distance, dtype=float)
        if len(time) < 2:
            raise VanposInputError("fewer than two odometer samples", field="odometer")
        ends = [0]
        for k in range(1, len(time)):
            if time[k] - time[ends[-1]] >= min_interval_s:
                ends.append(k)
        ends = np.array(ends)
        cum = np.cumsum(dist)
        speed = np.diff(cum[ends]) / np.diff(time[ends])
        t = 0.5 * (time[ends[1:]] + time[ends[:-1]])
        n = len(t)
        value = np.zeros((n, 3))
        value[:, 0] = speed
        cov = np.zeros((n, 3, 3))
        cov[:, 0, 0] = sd_mps ** 2
        use = (1, 0, 0)
        if nonholonomic_sd_mps is not None:
            sd_y, sd_z = np.broadcast_to(np.asarray(nonholonomic_sd_mps, dtype=float), (2,))
            cov[:, 1, 1], cov[:, 2, 2] = sd_y ** 2, sd_z ** 2
            use = (1, 1, 1)
        else:
            cov[:, 1, 1] = cov[:, 2, 2] = 1.0
        if signed is None:
            signed = bool(np.any(dist < 0.0))
        return self.add("odometer", ODOMETER if signed else ODOMETER_UNSIGNED, t, value, cov,
                        np.asarray(lever_arm_m, dtype=float), use)

    def add_zero_velocity(self, imu_time, windows, sd_mps=0.01, rate_hz=10.0):
        """Zero-velocity updates every ``1 / rate_hz`` s inside each (start, end) window [GPS s]."""
        for start, end in windows:
            if not end > start:
                raise VanposInputError(f"zero-velocity window ends before it starts: {start}..{end}",
                                       field="static window")
            self.parked_windows.append((float(start), float(end)))
            t = np.arange(start, end + 1e-9, 1.0 / rate_hz)
            t = t[(t > imu_time[0]) & (t <= imu_time[-1])]
            n = len(t)
            self.add("zero velocity", ZERO_VELOCITY, t, np.zeros((n, 3)),
                     np.broadcast_to(np.eye(3) * sd_mps ** 2, (n, 3, 3)), np.zeros(3))
        return self

    def add_zero_rate(self, imu, windows, rate_noise_density, rate_hz=10.0):
        """Zero angular rate inside each parked (start, end) window [GPS s]: the gyro's mean rate over each
        ``1 / rate_hz`` s interval of the ``imu`` (:class:`~vanpos.containers.ImuData`) is the Earth rate.
        Each axis's sigma is the larger of the white noise's over the interval (``rate_noise_density``, the
        gyro's root-PSD [rad/s/sqrt(Hz)], a scalar or per axis) and the scatter of the window's interval
        means about their mean (a running engine shakes the van). A window too short for five intervals
        gives none: its scatter cannot be told."""
        density = np.broadcast_to(np.asarray(rate_noise_density, dtype=float), (3,))
        for start, end in windows:
            edges = np.searchsorted(imu.time, np.arange(start, end + 1e-9, 1.0 / rate_hz))
            edges = edges[(edges > 0) & (edges < len(imu))]
            if len(edges) < 6:
                continue
            # interval i holds the increments ending inside it: rows edges[i] + 1 .. edges[i + 1]
            keep = np.diff(edges) > 0
            if np.count_nonzero(keep) < 5:
                continue
            first = edges[:-1][keep] + 1
            rows = slice(first[0], edges[-1] + 1)
            span = np.add.reduceat(imu.dt[rows], first - first[0])
            rate = np.add.reduceat(imu.dtheta_b[rows], first - first[0], axis=0) / span[:, None]
            t = imu.time[edges[1:][keep]]
            var = np.maximum(density ** 2 / median(span), np.var(rate, axis=0, ddof=1))
            cov = np.broadcast_to(np.diag(var), (len(t), 3, 3))
            self.add("zero rate", ZERO_RATE, t, rate, cov, np.zeros(3))
        return self


WHITE_FLOOR = 0.1
"""Smallest share of a GNSS position's reported variance left as white noise when a correlated part
is carried as a state: a declared correlated sigma at or above the reported one would otherwise
leave a measurement with no noise of its own."""


def white_part(cov_ned, correlated_sd_ned):
    """(M, 3, 3) reported covariance minus the correlated variance on the diagonal, each diagonal
    element at least :data:`WHITE_FLOOR` of the reported one."""
    cov = np.array(cov_ned, dtype=float)
    corr = np.asarray(correlated_sd_ned, dtype=float) ** 2
    for i in range(3):
        total = cov[:, i, i]
        white = np.maximum(total - corr[i], WHITE_FLOOR * total)
        scale = np.sqrt(np.divide(white, total, out=np.ones_like(total), where=total > 0))
        # scale the row and column of axis i so the correlation between axes is kept
        cov[:, i, :] *= scale[:, None]
        cov[:, :, i] *= scale[:, None]
    return cov
