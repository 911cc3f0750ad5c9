"""The forward filter from Python: measurements in columns, initial conditions, the run, its result.

``run_forward(imu, init, measurements, noise, layout)`` mechanizes the IMU with closed-loop feedback
(:mod:`vanpos.filter.kernel`) and returns a :class:`ForwardResult`: the trajectory with sigmas at the
IMU rate, the estimated sensor errors, what the smoother needs at each epoch, and a report of every
measurement (used or rejected by the chi-square gate, with its normalised innovation).
"""

from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2

from vanpos import rotation
from vanpos.containers import GnssSolution, ImuData, Trajectory
from vanpos.errors import VanposInputError
from vanpos.filter import kernel
from vanpos.filter.layout import BLOCKS, FIRST_ESTIMATE, MISALIGNMENT_PAIRS, N_PHYSICAL, StateLayout, \
    block_slice, layout as get_layout
from vanpos.filter.noise import GnssErrorModel, NoiseModel
from vanpos.ins.strapdown import initial_state

DEFAULT_GATE_PROBABILITY = 0.9999
"""Innovations beyond this chi-square quantile are rejected (a false rejection once in 10 000)."""
DEFAULT_MAX_INTERVAL_S = 1.0
"""Longest covariance propagation step without a measurement [s]."""


@dataclass
class Measurements:
    """Measurements in columns, sorted by time; see :mod:`vanpos.filter.kernel` for the kinds.

    ``time`` (M,) GPS s; ``kind`` (M,); ``value`` (M, 3) lla [rad, rad, m] or NED velocity [m/s];
    ``cov`` (M, 3, 3) NED [m^2 or (m/s)^2]; ``lever_b`` (M, 3) IMU to antenna [m]; ``rows`` (M, 3)
    which NED rows to use; ``source`` (M,) index into ``sources`` (names for the report).
    """

    time: np.ndarray
    kind: np.ndarray
    value: np.ndarray
    cov: np.ndarray
    lever_b: np.ndarray
    rows: np.ndarray
    source: np.ndarray
    sources: list = field(default_factory=list)

    @classmethod
    def empty(cls):
        return cls(np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)),
                   np.zeros((0, 3), np.int64), np.zeros(0, np.int64), [])

    def _append(self, name, time, kind, value, cov, lever_b, rows):
        n = len(time)
        self.sources.append(name)
        source = np.full(n, len(self.sources) - 1)
        self.time = np.concatenate([self.time, time])
        self.kind = np.concatenate([self.kind, np.full(n, kind, np.int64)])
        self.value = np.concatenate([self.value, value])
        self.cov = np.concatenate([self.cov, cov])
        self.lever_b = np.concatenate([self.lever_b, np.broadcast_to(lever_b, (n, 3))])
        self.rows = np.concatenate([self.rows, np.broadcast_to(np.asarray(rows, np.int64), (n, 3))])
        self.source = np.concatenate([self.source, source])
        order = np.argsort(self.time, kind="stable")
        for name_ in ("time", "kind", "value", "cov", "lever_b", "rows", "source"):
            setattr(self, name_, np.ascontiguousarray(getattr(self, name_)[order]))

    def add_gnss(self, name, gnss: GnssSolution, lever_imu_to_antenna_b, velocity=True):
        """GNSS position (and velocity, where the solution has it) of one antenna."""
        lever = np.asarray(lever_imu_to_antenna_b, dtype=float)
        self._append(f"{name} position", gnss.time, kernel.POSITION, gnss.lla, gnss.cov_ned, lever, (1, 1, 1))
        if velocity and gnss.v_n is not None:
            self._append(f"{name} velocity", gnss.time, kernel.VELOCITY, gnss.v_n, gnss.cov_v_ned, lever,
                         (1, 1, 1))
        return self

    def add_heading(self, name, time, heading, sd):
        """Heading of the body x axis [rad] with sigma ``sd`` [rad] ((M,) or scalar), e.g. twin antennas."""
        time = np.asarray(time, dtype=float)
        n = len(time)
        value = np.zeros((n, 3))
        value[:, 0] = heading
        cov = np.zeros((n, 3, 3))
        cov[:, 0, 0] = np.broadcast_to(np.asarray(sd, dtype=float) ** 2, n)
        cov[:, 1, 1] = cov[:, 2, 2] = 1.0
        self._append(name, time, kernel.HEADING, value, cov, np.zeros(3), (1, 0, 0))
        return self

    def add_baseline(self, name, time, azimuth, sd, baseline_b):
        """Azimuth [rad] of a twin-antenna baseline ``baseline_b`` (secondary -> primary, b, [m])."""
        time = np.asarray(time, dtype=float)
        n = len(time)
        value = np.zeros((n, 3))
        value[:, 0] = azimuth
        cov = np.zeros((n, 3, 3))
        cov[:, 0, 0] = np.broadcast_to(np.asarray(sd, dtype=float) ** 2, n)
        cov[:, 1, 1] = cov[:, 2, 2] = 1.0
        self._append(name, time, kernel.BASELINE, value, cov, np.asarray(baseline_b, dtype=float), (1, 0, 0))
        return self

    def add_zero_velocity(self, imu_time, windows, sd_mps=0.01, rate_hz=10.0):
        """Zero-velocity updates every ``1 / rate_hz`` s inside each (start, end) window [GPS s]."""
        for start, end in windows:
            if not end > start:
                raise VanposInputError(f"zero-velocity window ends before it starts: {start}..{end}",
                                       field="static window")
            t = np.arange(start, end + 1e-9, 1.0 / rate_hz)
            t = t[(t > imu_time[0]) & (t <= imu_time[-1])]
            n = len(t)
            self._append("zero velocity", t, kernel.ZERO_VELOCITY, np.zeros((n, 3)),
                         np.broadcast_to(np.eye(3) * sd_mps ** 2, (n, 3, 3)).copy(), np.zeros(3), (1, 1, 1))
        return self


@dataclass
class InitialConditions:
    """The state the filter starts from, at ``imu.time[start]``, and its sigmas (SI)."""

    lla: np.ndarray
    v_n: np.ndarray
    rph: np.ndarray
    sd_pos_ned: np.ndarray
    sd_vel_ned: np.ndarray
    sd_att: np.ndarray
    """(3,) sigma of the attitude error phi in n (north, east, down) [rad]."""
    sensor: np.ndarray = field(default_factory=lambda: np.zeros(12))
    """(12,) initial estimates of bg, ba [SI], sg, sa [-]."""
    sd_sensor: np.ndarray | None = None
    """(12,) their sigmas (default: the noise model's)."""

    level_from_accel: np.ndarray | None = None
    """(2, 3) ``T`` when the tilt came from levelling: ``phi_ne = T df_b + noise`` with ``df_b`` the
    accelerometer error at the parked specific force, so the initial attitude and the accelerometer
    bias, scale-factor and misalignment errors are correlated (``sd_att`` then holds the noise part)."""
    parked_f_b: np.ndarray | None = None
    """(3,) the mean specific force levelled on [m/s^2] (needed with ``level_from_accel``)."""

    def covariance(self, state_layout: StateLayout, noise: NoiseModel, gnss_error: GnssErrorModel | None):
        """Initial P (n, n) of ``state_layout``."""
        gnss_sd = np.zeros(3) if gnss_error is None else np.asarray(gnss_error.sd_ned, dtype=float)
        sd = np.concatenate([self.sd_pos_ned, self.sd_vel_ned, self.sd_att,
                             noise.sensor_sd() if self.sd_sensor is None else self.sd_sensor, gnss_sd,
                             noise.misalignment_sd()])
        P = np.diag(sd ** 2)
        if self.level_from_accel is not None:
            # df_b = b_a + diag(f_b) s_a + M_a f_b: its Jacobian J over the physical vector.
            f = np.zeros(3) if self.parked_f_b is None else np.asarray(self.parked_f_b, dtype=float)
            J = np.zeros((3, N_PHYSICAL))
            J[:, block_slice("ba")] = np.eye(3)
            J[:, block_slice("sa")] = np.diag(f)
            for p, (i, j) in enumerate(MISALIGNMENT_PAIRS):
                J[i, BLOCKS["ma"] + p] = f[j]
            L = np.zeros((N_PHYSICAL, N_PHYSICAL))
            L[BLOCKS["att"]:BLOCKS["att"] + 2] = self.level_from_accel @ J
            # phi_ne = L x_sensor + noise: the sensor rows are independent, so P <- P + L P L^T + cross terms
            P = P + L @ P @ L.T + L @ P + P @ L.T
        active = list(state_layout.active)
        return P[np.ix_(active, active)]


@dataclass
class ForwardResult:
    """What the forward pass produced.

    ``trajectory``: at the IMU rate with sigmas; ``extra["sensor"]`` (N, 12) estimates of bg, ba, sg, sa
    and ``extra["sd_sensor"]``. ``states`` (N, 10) the filter's navigation states. Per epoch (E,):
    ``epoch_k`` sample index, ``P_minus`` / ``P_plus`` (E, n, n), ``Phi`` (E, n, n) from the previous
    epoch, ``dx`` (E, N_PHYSICAL) correction applied, ``sensor`` (E, N_ESTIMATES) estimates after it
    (bg, ba, sg, sa, GNSS error, misalignments: the physical order from ``bg`` on). ``measurements``
    with ``status`` / ``nis`` / ``innovation`` per measurement.
    """

    layout: StateLayout
    noise: NoiseModel
    imu: ImuData
    start: int
    states: np.ndarray
    epoch_k: np.ndarray
    P_minus: np.ndarray
    P_plus: np.ndarray
    Phi: np.ndarray
    dx: np.ndarray
    sensor: np.ndarray
    measurements: Measurements
    status: np.ndarray
    nis: np.ndarray
    innovation: np.ndarray
    trajectory: Trajectory | None = None

    def rejected(self):
        """Rejected measurements: list of dicts (time, source, NIS)."""
        idx = np.flatnonzero(self.status == kernel.REJECTED)
        return [{"time": float(self.measurements.time[i]),
                 "source": self.measurements.sources[self.measurements.source[i]],
                 "nis": float(self.nis[i])} for i in idx]

    def measurement_summary(self):
        """Per measurement source: counts used / rejected / outside the data, mean NIS of the used."""
        out = {}
        for s, name in enumerate(self.measurements.sources):
            sel = self.measurements.source == s
            st = self.status[sel]
            used = sel & (self.status == kernel.USED)
            dof = self.measurements.rows[used].sum(axis=1)
            out[name] = {"used": int(np.sum(st == kernel.USED)), "rejected": int(np.sum(st == kernel.REJECTED)),
                         "outside_data": int(np.sum(st == kernel.NOT_REACHED)),
                         "mean_nis_per_dof": float(np.mean(self.nis[used] / dof)) if np.any(used) else None}
        return out


def gate_thresholds(measurements: Measurements, probability):
    """(M,) chi-square threshold per measurement for its number of rows (inf when ``probability`` is None).

    A vertical-reset layout drops a row; the threshold for three rows then still passes (it is the
    more lenient), which only matters for gating, not for the update.
    """
    dof = measurements.rows.sum(axis=1)
    if probability is None:
        return np.full(len(dof), np.inf)
    return chi2.ppf(probability, np.maximum(dof, 1))


def run_forward(imu: ImuData, init: InitialConditions, measurements: Measurements, noise: NoiseModel,
                state_layout="full21", gnss_error: GnssErrorModel | None = None, misalignment=False, start=0,
                stop=None, gate_probability=DEFAULT_GATE_PROBABILITY,
                max_interval_s=DEFAULT_MAX_INTERVAL_S) -> ForwardResult:
    """Run the forward filter over ``imu`` rows ``start:stop`` (the initial state is at ``start``).

    ``gnss_error``: a correlated GNSS position error to estimate (adds the layout's ``gnss`` block);
    ``misalignment``: estimate the sensor axes' misalignment (adds ``mg`` and ``ma``, sigmas from the
    noise model). With a vertical-reset layout (``paper19``) the vertical rows of position and
    velocity measurements reset the vertical channel instead of entering the filter.
    """
    state_layout = get_layout(state_layout)
    if gnss_error is not None:
        state_layout = state_layout.with_blocks("gnss")
    if misalignment:
        if not noise.has_misalignment:
            raise VanposInputError("misalignment estimation needs a misalignment sigma in the noise model",
                                   field="misalignment")
        state_layout = state_layout.with_blocks("mg", "ma")
    stop = len(imu) if stop is None else stop
    if stop - start < 2:
        raise VanposInputError("the filter needs at least two IMU samples", field="imu")
    if not max_interval_s > 0:
        raise VanposInputError(f"expected a positive propagation interval, got {max_interval_s}",
                               field="max_interval_s")
    time = np.ascontiguousarray(imu.time[start:stop])
    meas = measurements
    n_meas = len(meas.time)
    n_samples = len(time)
    n = state_layout.n
    span = time[-1] - time[0]
    # An epoch per sample with measurements, per max_interval without, plus the first and last.
    inside = meas.time[(meas.time > time[0]) & (meas.time <= time[-1])]
    e_max = len(np.unique(np.searchsorted(time, inside))) + int(span / max_interval_s) + 3
    states = np.empty((n_samples, 10))
    ep_k = np.empty(e_max, np.int64)
    ep_Pm = np.empty((e_max, n, n))
    ep_Pp = np.empty((e_max, n, n))
    ep_Phi = np.empty((e_max, n, n))
    ep_dx = np.empty((e_max, N_PHYSICAL))
    ep_sensor = np.empty((e_max, kernel.N_ESTIMATES))
    innovation = np.zeros((n_meas, 3))
    nis = np.full(n_meas, np.nan)
    status = np.full(n_meas, kernel.NOT_REACHED, np.int64)
    state0 = initial_state(init.lla, init.v_n, init.rph)
    estimates = np.zeros(kernel.N_ESTIMATES)
    estimates[:12] = init.sensor
    q_psd, tau = noise.continuous_psd(), noise.correlation_times()
    if gnss_error is not None:
        gnss_error.apply(q_psd, tau)
    # Parked where zero-velocity measurements run (each covers the interval to the next one).
    parked = np.zeros(n_samples, np.bool_)
    zupt = meas.time[meas.kind == kernel.ZERO_VELOCITY]
    if len(zupt) > 1:
        gaps = np.diff(zupt)
        step = np.median(gaps)
        starts = np.concatenate([[0], np.flatnonzero(gaps > 1.5 * step) + 1])
        ends = np.concatenate([np.flatnonzero(gaps > 1.5 * step), [len(zupt) - 1]])
        for a, b in zip(starts, ends):
            parked[(time >= zupt[a]) & (time <= zupt[b])] = True
    rows = meas.rows.copy()
    if state_layout.vertical_reset:
        rows[(meas.kind != kernel.HEADING) & (meas.kind != kernel.BASELINE), 2] = 0
    count = kernel.run_forward(
        time, np.ascontiguousarray(imu.dtheta_b[start:stop]), np.ascontiguousarray(imu.dv_b[start:stop]),
        state0, estimates, init.covariance(state_layout, noise, gnss_error),
        np.asarray(state_layout.active, np.int64), q_psd, tau,
        state_layout.vertical_reset, meas.time, meas.kind, meas.value, meas.cov, meas.lever_b,
        rows, gate_thresholds(meas, gate_probability), float(max_interval_s), parked,
        states, ep_k, ep_Pm, ep_Pp, ep_Phi, ep_dx, ep_sensor, innovation, nis, status)
    result = ForwardResult(state_layout, noise, imu, start, states, ep_k[:count], ep_Pm[:count], ep_Pp[:count],
                           ep_Phi[:count], ep_dx[:count], ep_sensor[:count], meas, status, nis, innovation)
    result.trajectory = _forward_trajectory(result)
    return result


def epoch_interpolation(epoch_k, n_samples):
    """For each sample: the epoch before it ``e0`` (E index), the next ``e1`` and the weight of ``e1``.

    A sample that is an epoch has ``e0 == e1`` and weight 1 (its after-update values are used).
    """
    k = np.arange(n_samples)
    e1 = np.searchsorted(epoch_k, k, side="left")
    e1 = np.minimum(e1, len(epoch_k) - 1)
    exact = epoch_k[e1] == k
    e0 = np.where(exact, e1, np.maximum(e1 - 1, 0))
    span = np.maximum(epoch_k[e1] - epoch_k[e0], 1)
    weight = np.where(exact, 1.0, (k - epoch_k[e0]) / span)
    return e0, e1, exact, weight


def rph_sigma(att_cov, rph):
    """Sigmas (N, 3) of roll, pitch, heading from the covariance (N, 3, 3) of phi in n at attitude ``rph``."""
    pitch, heading = rph[:, 1], rph[:, 2]
    E = np.zeros((len(rph), 3, 3))
    E[:, 0, 0] = np.cos(heading) * np.cos(pitch)
    E[:, 1, 0] = np.sin(heading) * np.cos(pitch)
    E[:, 2, 0] = -np.sin(pitch)
    E[:, 0, 1] = -np.sin(heading)
    E[:, 1, 1] = np.cos(heading)
    E[:, 2, 2] = 1.0
    Einv = np.linalg.inv(E)
    cov = Einv @ att_cov @ np.swapaxes(Einv, 1, 2)
    return np.sqrt(np.maximum(np.diagonal(cov, axis1=1, axis2=2), 0.0))


def physical_covariance_parts(P, state_layout):
    """From (E, n, n): physical variances (E, N_PHYSICAL) (NaN where absent) and the attitude block (E, 3, 3)."""
    var = np.full((P.shape[0], N_PHYSICAL), np.nan)
    var[:, list(state_layout.active)] = np.diagonal(P, axis1=1, axis2=2)
    att = state_layout.block("att")
    return var, P[:, att[:, None], att[None, :]]


def build_trajectory(time, states, var, att_cov, sensor, state_layout, vertical_sd=None):
    """Trajectory from navigation states (N, 10), physical variances (N, N_PHYSICAL), attitude covariance
    (N, 3, 3) and estimates (N, N_ESTIMATES)."""
    q = states[:, 6:10]
    rph = rotation.rph_from_quat(q)
    sd = np.sqrt(np.maximum(var, 0.0))
    sd_ned = sd[:, BLOCKS["pos"]:BLOCKS["pos"] + 3].copy()
    sd_v = sd[:, BLOCKS["vel"]:BLOCKS["vel"] + 3].copy()
    if state_layout.vertical_reset and vertical_sd is not None:
        sd_ned[:, 2], sd_v[:, 2] = vertical_sd
    traj = Trajectory(time, states[:, 0:3].copy(), states[:, 3:6].copy(), rph, sd_ned, sd_v,
                      rph_sigma(att_cov, rph))
    traj.extra["q_nb"] = q
    traj.extra["sensor"] = sensor[:, :12]
    traj.extra["sd_sensor"] = sd[:, FIRST_ESTIMATE:FIRST_ESTIMATE + 12]
    for block, key in (("gnss", "gnss_error"), ("mg", "gyro_misalignment"), ("ma", "accel_misalignment")):
        if state_layout.has(block):
            sl = block_slice(block)
            traj.extra[key] = sensor[:, sl.start - FIRST_ESTIMATE:sl.stop - FIRST_ESTIMATE]
            traj.extra["sd_" + key] = sd[:, sl]
    return traj


def _vertical_sd(result: ForwardResult, time):
    """The vertical sigmas of a vertical-reset layout: those of the GNSS solution it was reset from."""
    m = result.measurements
    out = []
    for kind in (kernel.POSITION, kernel.VELOCITY):
        sel = (m.kind == kind) & (result.status != kernel.NOT_REACHED)
        if not np.any(sel):
            out.append(np.full(len(time), np.nan))
        else:
            out.append(np.interp(time, m.time[sel], np.sqrt(m.cov[sel, 2, 2])))
    return out


def _forward_trajectory(result: ForwardResult) -> Trajectory:
    n_samples = len(result.states)
    e0, e1, exact, w = epoch_interpolation(result.epoch_k, n_samples)
    var_p, att_p = physical_covariance_parts(result.P_plus, result.layout)
    var_m, att_m = physical_covariance_parts(result.P_minus, result.layout)
    # Between epochs the variance grows from P+ (after the last update) to P- (before the next).
    var = np.where(exact[:, None], var_p[e1], (1 - w)[:, None] * var_p[e0] + w[:, None] * var_m[e1])
    att = np.where(exact[:, None, None], att_p[e1], (1 - w)[:, None, None] * att_p[e0] + w[:, None, None] * att_m[e1])
    # The sensor estimates in effect at a sample: those after the last epoch at or before it.
    last = np.searchsorted(result.epoch_k, np.arange(n_samples), side="right") - 1
    sensor = result.sensor[last]
    time = result.imu.time[result.start:result.start + n_samples]
    return build_trajectory(time, result.states, var, att, sensor, result.layout, _vertical_sd(result, time))
