"""The forward filter from Python: initial conditions, the run, its result.

``run_forward(imu, init, measurements, noise, options)`` mechanizes the IMU with closed-loop feedback
(:mod:`vanpos.filter.kernel`) and returns a :class:`ForwardResult`: the trajectory with sigmas at the
IMU rate, the estimated sensor errors (per block, :class:`vanpos.containers.EstimateSeries`), what the
smoother needs at each epoch, and a report of every measurement (used or rejected by the chi-square
gate, with its normalised innovation). The measurements are built with
:class:`vanpos.filter.measurements.Measurements`, the settings with
:class:`vanpos.filter.options.FilterOptions`.
"""

import math
from dataclasses import dataclass, field, replace

import numpy as np

from vanpos import rotation
from vanpos.containers import EstimateSeries, ImuData, Trajectory
from vanpos.errors import FilterDiverged, VanposInputError
from vanpos.filter import kernel
from vanpos.filter.layout import BLOCK_TABLE, BLOCKS, MISALIGNMENT_PAIRS, N_ESTIMATES, \
    N_PHYSICAL, SENSOR_BLOCKS, StateLayout, block_slice, estimate_slice
from vanpos.filter.measurements import FORCED, KIND, KIND_TABLE, NOT_REACHED, REALIGN, REJECTED, RESET, USED, \
    Measurements, PackedMeasurements, kind_arrays
from vanpos.filter.noise import NoiseModel
from vanpos.filter.options import FilterOptions
from vanpos.filter.records import RecordStore
from vanpos.ins.strapdown import initial_state
from vanpos.order_statistics import distinct

__all__ = ["ForwardResult", "InitialConditions", "Measurements", "run_forward"]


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
    """(12,) initial estimates of the sensor blocks bg, ba [SI], sg, sa [-] (their places in the
    estimates vector, which starts with them)."""
    sd_sensor: np.ndarray | None = None
    """(12,) their sigmas (default: the noise model's)."""

    level_from_accel: np.ndarray | None = None
    """(2, 3) ``T`` when the tilt came from levelling: ``phi_ne = T df_b + noise`` with ``df_b`` the
    accelerometer error at the parked specific force, so the initial attitude and the accelerometer
    bias, scale-factor and misalignment errors are correlated (``sd_att`` then holds the noise part)."""
    parked_f_b: np.ndarray | None = None
    """(3,) the mean specific force levelled on [m/s^2] (needed with ``level_from_accel``)."""

    def covariance(self, state_layout: StateLayout, noise: NoiseModel, options: FilterOptions):
        """Initial P (n, n) of ``state_layout``: every block's prior sigma looked up by its name."""
        active = list(state_layout.active)
        return self.physical_covariance(noise, options)[np.ix_(active, active)]

    def physical_covariance(self, noise: NoiseModel, options: FilterOptions):
        """The prior (N_PHYSICAL, N_PHYSICAL) over the whole physical error vector (:meth:`covariance` picks
        a layout's rows and columns)."""
        sd = np.zeros(N_PHYSICAL)
        sd[block_slice("pos")] = self.sd_pos_ned
        sd[block_slice("vel")] = self.sd_vel_ned
        sd[block_slice("att")] = self.sd_att
        sensor_sd = noise.block_sd()
        for name in SENSOR_BLOCKS:
            sd[block_slice(name)] = sensor_sd[name] if self.sd_sensor is None else \
                self.sd_sensor[estimate_slice(name)]
        for name in ("mg", "ma"):
            sd[block_slice(name)] = sensor_sd[name]
        if options.gnss_error is not None:
            sd[block_slice("gnss")] = options.gnss_error.sd_ned
        for name, (_, prior_sd) in options.priors().items():
            sd[block_slice(name)] = prior_sd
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
        return P

    def estimates(self, options: FilterOptions):
        """(N_ESTIMATES,) the estimates the filter starts from: the sensor errors, the optional blocks'
        initial values, zero elsewhere."""
        est = np.zeros(N_ESTIMATES)
        for name in SENSOR_BLOCKS:
            est[estimate_slice(name)] = self.sensor[estimate_slice(name)]
        for name, (initial, _) in options.priors().items():
            est[estimate_slice(name)] = initial
        return est


@dataclass
class ForwardResult:
    """What the forward pass produced.

    ``trajectory``: at the IMU rate with sigmas, and the estimate of every block the filter holds per
    epoch (``trajectory.estimates``, by block name). Per epoch (E,): ``epoch_k`` sample index;
    ``P_minus`` / ``P_plus`` (E, n (n + 1) / 2) before / after the update, packed upper triangles
    (:meth:`covariance` unpacks one); the transition from the previous epoch
    as its navigation rows ``Phi_top`` (E, n_nav, n) and its diagonal ``Phi_diag`` (E, n) (its other
    rows are diagonal); ``dx`` (E, N_PHYSICAL) the correction applied; ``estimates`` (E, N_ESTIMATES) the
    estimates after it (the physical order from ``bg`` on). ``measurements``: the packed measurements
    (:meth:`Measurements.pack`) as the filter used them (``use``: the rows that entered it, without the
    vertical-reset rows of ``paper19``); ``status`` / ``nis`` (M,) per measurement, ``innovation`` (R,)
    per row.
    """

    layout: StateLayout
    noise: NoiseModel
    imu: ImuData
    start: int
    epoch_k: np.ndarray
    dx: np.ndarray
    estimates: np.ndarray
    measurements: PackedMeasurements
    status: np.ndarray
    nis: np.ndarray
    innovation: np.ndarray
    records: RecordStore
    """Per epoch: ``P_minus``, ``P_plus`` (packed), ``Phi_top`` and ``Phi_diag``, in memory or on disk (:mod:`.records`)."""
    nav: RecordStore
    """Per IMU sample of the run: ``lla``, ``v_n``, ``q_nb`` as the filter held them (the smoother corrects these)."""
    parts: tuple
    """Per epoch, what the forward sigmas need: position / velocity variances (E, 6) and attitude block
    (E, 3, 3) after and before the update, and the diagonal of the covariance after it (E, n)."""
    _trajectory: Trajectory | None = None

    def release(self):
        """Close the run's record files now (a rerun replaces it), not when it is collected."""
        self.records.close()
        self.nav.close()

    @property
    def P_minus(self):
        """(E, n (n + 1) / 2) packed covariances before each update (a map of the file for long runs)."""
        return self.records.array("P_minus")

    @property
    def P_plus(self):
        """(E, n (n + 1) / 2) packed covariances after each update."""
        return self.records.array("P_plus")

    @property
    def Phi_top(self):
        """(E, n_nav, n) navigation rows of the transition from the previous epoch."""
        return self.records.array("Phi_top")

    @property
    def Phi_diag(self):
        """(E, n) diagonal of the transition from the previous epoch."""
        return self.records.array("Phi_diag")

    @property
    def states(self):
        """(lla, v_n, q_nb) at each IMU sample of the run, as the filter held them."""
        return tuple(self.nav.array(name) for name in ("lla", "v_n", "q_nb"))

    @property
    def trajectory(self) -> Trajectory:
        """The forward trajectory at the IMU rate on GPS time, with sigmas and the estimates (made whole on
        first use: a long run's writers take it block by block, :func:`forward_blocks`)."""
        if self._trajectory is None:
            self._trajectory = whole_trajectory(ForwardSource(self))
        return self._trajectory

    def covariance(self, epoch, after=True):
        """The full (n, n) covariance of ``epoch`` after (or before) its update."""
        from vanpos.filter.kalman import unpack_symmetric

        out = np.empty((self.layout.n, self.layout.n))
        unpack_symmetric((self.P_plus if after else self.P_minus)[epoch], out)
        return out

    def rejected(self, status=REJECTED):
        """Rejected (or, with ``status=FORCED``, forced) measurements: dicts of time, source, NIS."""
        m = self.measurements
        idx = np.flatnonzero(self.status == status)
        return [{"time": float(m.time[i]), "source": m.sources[m.source[i]], "nis": float(self.nis[i])}
                for i in idx]

    def measurement_summary(self):
        """Per measurement source: counts used / rejected / forced / outside the data, mean NIS of the used."""
        m = self.measurements
        dof_all = m.used_rows
        out = {}
        for s, name in enumerate(m.sources):
            sel = m.source == s
            st = self.status[sel]
            used = sel & (self.status == USED)
            dof = np.maximum(dof_all[used], 1)
            out[name] = {"used": int(np.sum(st == USED)), "rejected": int(np.sum(st == REJECTED)),
                         "forced": int(np.sum(st == FORCED)), "reset": int(np.sum(st == RESET)),
                         "realign": int(np.sum(st == REALIGN)),
                         "outside_data": int(np.sum(st == NOT_REACHED)),
                         "mean_nis_per_dof": float(np.nanmean(self.nis[used] / dof)) if np.any(used) else None}
        return out

    def innovations(self, source):
        """(time (K,), innovation (K, r) with NaN in rows that did not enter the filter, NIS per degree of
        freedom (K,)) of the used and forced measurements of ``source`` (a name)."""
        m = self.measurements
        s = m.sources.index(source)
        sel = (m.source == s) & np.isin(self.status, (USED, FORCED, RESET, REALIGN))
        innov = m.rows_of(self.innovation, sel)
        use = m.rows_of(m.use, sel).astype(bool)
        dof = np.maximum(m.used_rows[sel], 1)
        return m.time[sel], np.where(use, innov, np.nan), self.nis[sel] / dof


def epochs_at_least(time, m_time):
    """A lower bound of the epochs the kernel records over the samples ``time``: the first and the last sample and
    each sample with measurements (times ``m_time``) due; those ``max_interval`` adds come on top."""
    inside = m_time[(m_time > time[0]) & (m_time < time[-1])]
    return len(distinct(np.searchsorted(time, inside))) + 2 if len(time) > 1 else 1


def gate_thresholds(dof, probability):
    """(M,) chi-square threshold per measurement for its degrees of freedom ``dof`` (M,) (inf when
    ``probability`` is None)."""
    if probability is None:
        return np.full(len(dof), np.inf)
    dof = np.maximum(np.asarray(dof), 1)
    values, where = np.unique(dof, return_inverse=True)
    return np.array([chi_square_quantile(int(k), 1.0 - probability) for k in values])[where].reshape(dof.shape)


def chi_square_tail(dof, x):
    """P(X > x) for X chi-square with the integer ``dof`` degrees of freedom: the regularised upper incomplete
    gamma Q(dof / 2, x / 2), summed from Q(1/2, y) = erfc(sqrt y) or Q(1, y) = exp(-y) by
    Q(a + 1, y) = Q(a, y) + y^a exp(-y) / Gamma(a + 1)."""
    y = 0.5 * x
    if y <= 0.0:
        return 1.0
    if dof % 2:
        a, total, term = 0.5, math.erfc(math.sqrt(y)), math.sqrt(y) * math.exp(-y) / (0.5 * math.sqrt(math.pi))
    else:
        a, total, term = 1.0, math.exp(-y), y * math.exp(-y)
    while a < 0.5 * dof - 0.25:
        total += term
        a += 1.0
        term *= y / a
    return total


def chi_square_quantile(dof, tail):
    """The x with P(X > x) = ``tail`` (0 < tail < 1) for the integer ``dof`` degrees of freedom, by bisection
    to the last bit (scipy.special's import would cost a run more than all its gates' thresholds)."""
    if dof < 1 or dof != int(dof):
        raise ValueError(f"expected a positive integer number of degrees of freedom, got {dof}")
    if not 0.0 < tail < 1.0:
        raise ValueError(f"expected a tail probability in (0, 1), got {tail}")
    lo, hi = 0.0, float(dof) + 10.0
    while chi_square_tail(dof, hi) > tail:
        lo, hi = hi, 2.0 * hi
    while True:
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            return hi
        if chi_square_tail(dof, mid) > tail:
            lo = mid
        else:
            hi = mid


CHUNK_SAMPLES = 1 << 16
"""IMU samples the compiled forward pass runs per call (it resumes from its carried state)."""
CHUNK_EPOCHS = 4096
"""Epoch records the compiled forward pass fills per call."""
LISTENED_CHUNK_EPOCHS = 512
"""The same, while a listener takes the records as they are made (:func:`run_forward`): small enough that it
works beside the pass, not after it (each call costs some 0.3 ms besides; an 8 h pass all in such chunks
held some 80 MB more at its peak)."""


class EpochBuffers:
    """The compiled pass's epoch buffers (:func:`kernel.run_forward`'s ``epoch_out``), a new set per chunk, each
    next set's memory written once in a thread while the pass fills the current one. Memory a process touches
    for the first time costs a page fault per 4 KiB (3-4.4 us on the 2-core virtual machine this was measured on,
    where the real drive's first pass made ~17 thousand of them in its records: ~60 ms of the pass's own thread);
    the thread (``memset``, without the GIL) takes them on the other core. Later passes reuse the memory the
    earlier ones freed (:func:`vanpos.process.keep_freed_memory`), which the thread then writes for nothing but a
    fraction of a millisecond per chunk. The contents are not used: the pass writes every row it returns."""

    def __init__(self, packed, n_nav, n):
        import ctypes

        self._memset = ctypes.memset
        self._shapes = ((), (packed,), (packed,), (n_nav, n), (n,), (N_PHYSICAL,), (N_ESTIMATES,), (n,), (n,), (6,),
                        (6,), (3, 3), (3, 3))
        self._pool = None
        self._ahead = None  # (capacity, buffers, future of their touching)

    def _new(self, capacity):
        return tuple(np.empty((capacity,) + shape, np.int64 if i == 0 else float)
                     for i, shape in enumerate(self._shapes))

    def take(self, capacity, more=True):
        """A set of buffers of ``capacity`` epochs; the next set is made and touched meanwhile where ``more`` (the
        pass will certainly need another chunk): a set made for nothing would cost the other core its writing,
        and the pass its wait at :meth:`close` (a short pass's 4096-epoch set: ~30 ms)."""
        if self._ahead is not None and self._ahead[0] == capacity:
            _, buffers, touched = self._ahead
            touched.result()
        else:
            buffers = self._new(capacity)
        self._ahead = None
        if more:
            if self._pool is None:
                from concurrent.futures import ThreadPoolExecutor

                self._pool = ThreadPoolExecutor(1, thread_name_prefix="vanpos-epoch-buffers")
            ahead = self._new(capacity)
            self._ahead = (capacity, ahead, self._pool.submit(self._touch, ahead))
        return buffers

    def _touch(self, arrays):
        for a in arrays:
            self._memset(a.ctypes.data, 0, a.nbytes)

    def close(self):
        """Wait for the thread and drop the set made ahead (before this process forks a writer)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        self._ahead = None


def new_carry(start_in, n, n_sources):
    """The state the compiled forward pass carries from one call to the next (:func:`kernel.run_forward`),
    at its start: navigation state, previous state, estimates, covariance, the increments' sums since the
    last epoch, the previous increments, the rejection runs per source, the parked linearisation, and the
    scalars (time, bridge noise since the last epoch, the parked latitude and height; measurement index,
    parked flag)."""
    state0, estimates0, P0 = start_in
    return (state0.copy(), state0.copy(), estimates0.copy(), P0.copy(), np.zeros((3, 3)), np.zeros((3, 3, 3)),
            np.zeros((3, 3, 3)), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(n_sources, np.int64),
            np.zeros((n_sources, 3)), np.zeros(n_sources), np.zeros(n_sources), np.zeros((3, 3)),
            np.zeros((3, 3, 3)), np.zeros((3, 3, 3)), np.zeros(3), np.zeros(5), np.zeros(2, np.int64))


def run_forward(imu: ImuData, init: InitialConditions, measurements: Measurements, noise: NoiseModel,
                options: FilterOptions = FilterOptions(), start=0, stop=None, listener=None) -> ForwardResult:
    """Run the forward filter over ``imu`` rows ``start:stop`` (the initial state is at ``start``).

    ``options`` decides the state (:meth:`FilterOptions.state_layout`) and the priors of its optional
    blocks. With a vertical-reset layout (``paper19``) the vertical rows of position, velocity and
    height measurements reset the vertical channel instead of entering the filter.

    ``listener``: an object handed each chunk's epoch records as the pass makes them, in chunks of
    :data:`LISTENED_CHUNK_EPOCHS` while it is ``active`` (``chunk(P_minus, P_plus, Phi_top, Phi_diag, last)``,
    arrays never written again), and told if the pass fails (``cancel()``): the smoother's
    :class:`vanpos.filter.smoother.GainsAhead`.
    """
    state_layout = options.state_layout(noise)
    stop = len(imu) if stop is None else stop
    if stop - start < 2:
        raise VanposInputError("the filter needs at least two IMU samples", field="imu")
    time = np.ascontiguousarray(imu.time[start:stop])
    meas = measurements.pack()
    n_meas = len(meas)
    n_samples = len(time)
    n = state_layout.n
    innovation = np.zeros(len(meas.value))
    nis = np.full(n_meas, np.nan)
    status = np.full(n_meas, NOT_REACHED, np.int64)
    q_psd, tau = noise.continuous_psd(), noise.correlation_times()
    if options.gnss_error is not None:
        options.gnss_error.apply(q_psd, tau)
    parked = np.zeros(n_samples, np.bool_)
    for a, b in measurements.parked_windows:
        parked[(time >= a) & (time <= b)] = True
    if state_layout.vertical_reset:  # the reset rows do not enter the filter: the result says so too
        use = meas.use.copy()
        for k in KIND_TABLE:
            if k.reset_block is not None:
                use[meas.row_start[:-1][meas.kind == k.code] + k.reset_row] = 0
        meas = replace(meas, use=use)
    dof = meas.used_rows
    bridge = np.zeros((1, 2)) if imu.bridge_psd is None else np.ascontiguousarray(imu.bridge_psd[start:stop])
    imu_in = (time, np.ascontiguousarray(imu.dtheta_b[start:stop]), np.ascontiguousarray(imu.dv_b[start:stop]),
              parked, bridge)
    start_in = (initial_state(init.lla, init.v_n, init.rph), init.estimates(options),
                init.covariance(state_layout, noise, options))
    model = (np.asarray(state_layout.active, np.int64), q_psd, tau, kernel.block_offsets(),
             kernel.misalignment_pairs(), bool(state_layout.vertical_reset), float(options.max_interval_s),
             int(options.max_rejections))
    meas_in = (meas.time, meas.kind, meas.source, meas.lever_arm_m, meas.row_start, meas.value, meas.use, meas.cov_start,
               meas.cov, gate_thresholds(dof, options.gate_probability), np.ascontiguousarray(meas.course))
    n_nav = state_layout.n_navigation
    packed = n * (n + 1) // 2  # the covariances' upper triangles: half the memory, exactly
    carry = new_carry(start_in, n, max(1, int(meas.source.max()) + 1) if n_meas else 1)
    records = RecordStore({"P_minus": (float, (packed,)), "P_plus": (float, (packed,)), "Phi_top": (float, (n_nav, n)),
                           "Phi_diag": (float, (n,))})
    nav = RecordStore({"lla": (float, (3,)), "v_n": (float, (3,)), "q_nb": (float, (4,))})
    size = min(CHUNK_SAMPLES, n_samples)
    nav_out = (np.empty((size, 3)), np.empty((size, 3)), np.empty((size, 4)))
    small = []
    buffers = EpochBuffers(packed, n_nav, n)
    epochs = epochs_at_least(time, meas.time)
    recorded = 0
    try:
        k0 = 0
        while k0 < n_samples:  # in chunks: the kernel resumes from its carry, the result is that of one pass
            k1 = min(n_samples, k0 + size)
            listened = listener is not None and listener.active
            capacity = min(LISTENED_CHUNK_EPOCHS if listened else CHUNK_EPOCHS, n_samples + 1)
            # new epoch buffers each chunk: the record store keeps them as they are, no copy; the next chunk's
            # made meanwhile where this one cannot end the pass (too few samples, or epochs)
            epoch_out = buffers.take(capacity, more=k1 < n_samples or recorded + capacity < epochs)
            count, k_next = kernel.run_forward(imu_in, start_in, model, kind_arrays(), meas_in, nav_out, epoch_out,
                                               (innovation, nis, status), carry, (k0, k1))
            rows = k_next - k0
            block = [x[:rows] for x in nav_out]
            if not all(np.isfinite(b).all() for b in block):  # (the rows' own test only to name the first bad one)
                finite = np.isfinite(block[0]).all(axis=1) & np.isfinite(block[1]).all(axis=1) & \
                    np.isfinite(block[2]).all(axis=1)
                k = k0 + int(np.argmin(finite))
                raise FilterDiverged(f"the filter diverged at GPS {time[k]:.3f} s (week second {time[k] % 604800.0:.3f}): "
                                     "the state is no longer finite; check the IMU's units and axes, the lever arms and "
                                     "the GNSS sigmas", field="filter")
            nav.append(lla=block[0], v_n=block[1], q_nb=block[2])
            ep_k, ep_Pm, ep_Pp, ep_Phi, ep_Phi_diag, ep_dx, ep_est, diag_p, diag_m, var_p, var_m, att_p, att_m = \
                (x[:count] for x in epoch_out)
            recorded += count
            records.append(own=True, P_minus=ep_Pm, P_plus=ep_Pp, Phi_top=ep_Phi, Phi_diag=ep_Phi_diag)
            if listened:
                listener.chunk(ep_Pm, ep_Pp, ep_Phi, ep_Phi_diag, k_next >= n_samples)
            _check_covariance(diag_p, diag_m, time[ep_k], state_layout)
            small.append([ep_k, ep_dx, ep_est, var_p, att_p, var_m, att_m, diag_p])
            if rows <= 0 and k0 < n_samples - 1:
                raise RuntimeError(f"the forward pass made no progress at sample {k0}")
            k0 = k_next
    except BaseException:
        if listener is not None:
            listener.cancel()  # its thread stops with the pass
        raise
    finally:
        buffers.close()
    whole = []
    for field_index in range(len(small[0])):  # one field at a time: never the chunks and the whole of all at once
        whole.append(np.concatenate([c[field_index] for c in small]))
        for c in small:
            c[field_index] = None
    ep_k, ep_dx, ep_est, *parts = whole
    return ForwardResult(state_layout, noise, imu, start, ep_k, ep_dx, ep_est, meas, status, nis,
                         innovation, records, nav, tuple(parts))


def _check_covariance(var_after, var_before, t, state_layout):
    """Raise :class:`FilterDiverged` at the first epoch whose variances (E, n) after or before its update are
    not finite or negative. The state can stay finite where its covariance is not (a negative prior variance of a
    scale factor ran a whole simulated drive through), and the sigmas would be nonsense beside a trajectory
    that looks fine; a NaN would end in a LinAlgError inside the smoother instead of a named error."""
    if not var_after.size or all(v.min() >= 0.0 and v.max() < np.inf for v in (var_after, var_before)):
        return  # (a NaN makes its array's min NaN, and the test false)
    good = np.isfinite(var_after) & (var_after >= 0.0) & np.isfinite(var_before) & (var_before >= 0.0)
    e, i = np.argwhere(~good)[0]
    value = var_after[e, i] if not (np.isfinite(var_after[e, i]) and var_after[e, i] >= 0.0) else var_before[e, i]
    raise FilterDiverged(f"the filter diverged at GPS {t[e]:.3f} s (week second {t[e] % 604800.0:.3f}): the variance "
                         f"of {state_layout.names[i]} is {value:.6g}, not a variance; check the IMU noise figures and "
                         "the priors (the project's [imu.noise] and [filter] sigmas)", field="filter")


def estimate_series(result, diag, estimates, time):
    """Per block the filter holds (the sensor blocks always, the extension blocks its layout carries):
    an :class:`EstimateSeries` of the estimate and its sigma per epoch. ``estimates`` (E, N_ESTIMATES),
    ``diag`` (E, n) the diagonal of the covariance per epoch; ``time`` is the trajectory's (N,), so the
    series is on the same time scale."""
    column = {p: i for i, p in enumerate(result.layout.active)}  # physical index -> state index
    t = time[result.epoch_k]
    out = {}
    for b in BLOCK_TABLE:
        if b.navigation or not (b.name in SENSOR_BLOCKS or result.layout.has(b.name)):
            continue
        sl = block_slice(b.name)
        sd = np.full((diag.shape[0], sl.stop - sl.start), np.nan)
        for i, p in enumerate(range(sl.start, sl.stop)):
            if p in column:
                sd[:, i] = np.sqrt(np.maximum(diag[:, column[p]], 0.0))
        # the values are views of ``estimates`` (kept whole by the run): no copy per block
        out[b.name] = EstimateSeries(b.name, b.report_key, t, estimates[:, estimate_slice(b.name)], sd, b.unit, b.axes)
    return out


def build_trajectory(time, lla, v_n, q_nb, var_after, var_before, att_after, att_before, e0, e1, w, state_layout,
                     vertical_sd=None):
    """Trajectory from navigation states (N, 3), (N, 3), (N, 4) and the epochs' position / velocity variances (E, 6)
    and attitude covariances (E, 3, 3) after and before each update, interpolated to the samples."""
    n = len(time)
    rph = np.empty((n, 3))
    args = (np.ascontiguousarray(q_nb, dtype=float), float(rotation.GIMBAL_COS), rph)
    compiled = kernel.rph_of_quats.at_hand(args)  # rotation.rph_from_quat's numbers, in compiled code
    if compiled is not None:
        compiled(*args)
    else:
        rph = rotation.rph_from_quat(q_nb)
    sd_ned, sd_v, sd_rph = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    kernel.sample_sigmas(var_after, var_before, att_after, att_before, e0, e1, w, rph, sd_ned, sd_v, sd_rph)
    if state_layout.vertical_reset and vertical_sd is not None:
        sd_ned[:, 2], sd_v[:, 2] = vertical_sd
    traj = Trajectory(time, lla, v_n, rph, sd_ned, sd_v, sd_rph)
    traj.extra["q_nb"] = q_nb
    return traj


def time_offset_at(estimates, t, t_ref):
    """The IMU time offset [s] of estimates (N_ESTIMATES,) or (N, N_ESTIMATES) at stamps ``t``:
    ``dt + dtr (t - t_ref)``."""
    est = np.asarray(estimates)
    return est[..., estimate_slice("dt").start] + est[..., estimate_slice("dtr").start] * (t - t_ref)


def _vertical_sd(result: ForwardResult, time):
    """The vertical sigmas of a vertical-reset layout: those of the measurements it was reset from
    (the position's and the velocity's down rows)."""
    m = result.measurements
    out = []
    for kind in (KIND["position"], KIND["velocity"]):
        sel = (m.kind == kind.code) & (result.status != NOT_REACHED)
        if not np.any(sel):
            out.append(np.full(len(time), np.nan))
        else:
            out.append(np.interp(time, m.time[sel], np.sqrt(m.variance_of_row(sel, kind.reset_row))))
    return out


BLOCK_SAMPLES = 1 << 16
"""IMU-rate samples of a trajectory made at a time for the writers."""


class TrajectorySource:
    """A run's trajectory at the IMU rate, made from the filter's records for the samples asked
    (:meth:`samples`; :func:`blocks` for all of them in order, :func:`whole_trajectory` at once). ``times``
    (N,) its GPS times; ``estimates`` its block series (per epoch).

    On GPS time: the IMU stamps run late by the delay, and the state at stamp t_k is that of GPS time
    t_k - tau_k; the trajectory is those states (held at ``held``) read at its ``times`` (one shift, times
    stay increasing), linearly between the two held states around each (:func:`resample_pairs`, :func:`resampled`).
    """

    def __init__(self, result: ForwardResult):
        self.result = result
        self.n = len(result.nav)
        self.stamps = result.imu.time[result.start:result.start + self.n]  # the IMU's (a view)
        self.shifted = result.layout.has("dt")
        self.times = self.stamps
        self.held = None

    def __len__(self):
        return self.n

    def states(self, rows):
        """(lla, v_n, q_nb) held at the sorted sample indices ``rows``, and what else the samples carry
        (``extra`` arrays), before the time shift."""
        raise NotImplementedError

    def sigmas(self, index):
        """The epoch arrays :func:`build_trajectory` interpolates: (var_after, var_before, att_after, att_before)."""
        raise NotImplementedError

    def samples(self, index) -> Trajectory:
        """The trajectory at the sorted, unique sample indices ``index`` (with sigmas, without estimates)."""
        r = self.result
        index = np.asarray(index, np.int64)
        time = self.times[index]
        if self.shifted:
            idx = np.clip(np.searchsorted(self.held, time, side="right") - 1, 0, self.n - 2)
            rows = sorted_union(idx, idx + 1, index)  # the held pairs, and the stamps' own rows
            lla, v_n, q_nb, extra = self.states(rows)
            at0, at1 = np.searchsorted(rows, idx), np.searchsorted(rows, idx + 1)
            lla, v_n, q_nb = resampled(self.held[idx], self.held[idx + 1], time, (lla[at0], lla[at1]),
                                            (v_n[at0], v_n[at1]), (q_nb[at0], q_nb[at1]))
            extra = {k: v[np.searchsorted(rows, index)] for k, v in extra.items()}  # at the stamps' own rows
        else:
            lla, v_n, q_nb, extra = self.states(index)
        e0, e1, w = epoch_interpolation(r.epoch_k, index)
        var_a, var_b, att_a, att_b = self.sigmas(index)
        traj = build_trajectory(time, lla, v_n, q_nb, var_a, var_b, att_a, att_b, e0, e1, w, r.layout,
                                self.vertical_sd(index, time) if r.layout.vertical_reset else None)
        traj.extra.update(extra)
        return traj

    def vertical_sd(self, index, time):
        """The vertical sigmas of a vertical-reset layout at the samples ``index`` (times ``time``)."""
        return _vertical_sd(self.result, time)


def epoch_interpolation(epoch_k, index):
    """For the sample indices ``index``: the epoch at or before each ``e0``, the next epoch ``e1`` and the weight
    of ``e1``. At a sample that is an epoch ``e0 == e1`` and the weight is 0 (its after-update values are used);
    in between, ``value = (1 - w) after[e0] + w before[e1]``."""
    k = np.asarray(index)
    e0 = np.searchsorted(epoch_k, k, side="right") - 1
    e1 = np.minimum(e0 + 1, len(epoch_k) - 1)
    exact = epoch_k[e0] == k
    e1[exact] = e0[exact]
    span = np.maximum(epoch_k[e1] - epoch_k[e0], 1)
    return e0, e1, np.where(exact, 0.0, (k - epoch_k[e0]) / span)


def resampled(held0, held1, time, lla, v_n, q_nb):
    """:func:`resample_pairs`, in compiled code (:func:`vanpos.filter.kernel.resample_states`, the same numbers)
    where it is at hand."""
    args = tuple(np.ascontiguousarray(a, dtype=float) for a in (held0, held1, time) + tuple(lla) + tuple(v_n)
                 + tuple(q_nb))
    n = len(time)
    out = (np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 4)))
    compiled = kernel.resample_states.at_hand(args + out)
    if compiled is None:
        return resample_pairs(held0, held1, time, lla, v_n, q_nb)
    compiled(*args, *out)
    return out


def resample_pairs(held0, held1, time, lla, v_n, q_nb):
    """States held at the increasing times around each of ``time``, read at it: ``lla``, ``v_n``, ``q_nb`` as
    (at held0, at held1) pairs; position and velocity linearly, attitude by normalised linear quaternion
    interpolation (sign-aligned neighbours)."""
    span = held1 - held0
    w = np.clip(np.divide(time - held0, span, out=np.zeros_like(span), where=span > 0), 0.0, 1.0)[:, None]
    lla_r = lla[0] * (1 - w) + lla[1] * w
    v_r = v_n[0] * (1 - w) + v_n[1] * w
    q0, q1 = q_nb
    q1 = np.where(np.sum(q0 * q1, axis=1, keepdims=True) < 0, -q1, q1)
    q_r = q0 * (1 - w) + q1 * w
    return lla_r, v_r, q_r / np.linalg.norm(q_r, axis=1, keepdims=True)


class ForwardSource(TrajectorySource):
    """The forward trajectory of a :class:`ForwardResult`: between epochs the variance grows from P+ (after
    the last update) to P- (before the next); the state held at stamp t_k is that of the offset estimated then."""

    def __init__(self, result: ForwardResult):
        super().__init__(result)
        r = result
        if self.shifted:
            e0, _, _ = epoch_interpolation(r.epoch_k, np.arange(self.n))
            self.held = np.maximum.accumulate(self.stamps - time_offset_at(r.estimates[e0], self.stamps, self.stamps[0]))
            del e0
            self.times = self.stamps - time_offset_at(r.estimates[-1], self.stamps, self.stamps[0])
        self.estimates = estimate_series(r, r.parts[4], r.estimates, self.times)

    def states(self, rows):
        """The filter's states at ``rows``."""
        nav = self.result.nav
        return nav.take("lla", rows), nav.take("v_n", rows), nav.take("q_nb", rows), {}

    def sigmas(self, index):
        """P+ after the last epoch, P- before the next."""
        var_p, att_p, var_m, att_m, _ = self.result.parts
        return var_p, var_m, att_p, att_m


class WholeSource:
    """A trajectory already whole in memory, offered as a :class:`TrajectorySource` (a short run's: made once
    and shared by its writers instead of made by each)."""

    def __init__(self, source: TrajectorySource):
        self.trajectory = whole_trajectory(source)
        self.times = self.trajectory.time
        self.estimates = source.estimates
        self.n = len(self.times)

    def __len__(self):
        return self.n

    def samples(self, index) -> Trajectory:
        """The samples ``index`` of the whole trajectory."""
        return self.trajectory if len(index) == self.n else self.trajectory.take(index)


def blocks(source: TrajectorySource, size=None, index=None):
    """The trajectory of ``source`` at the sample indices ``index`` (default: all), in consecutive blocks
    of ``size`` samples (:data:`BLOCK_SAMPLES`)."""
    size = BLOCK_SAMPLES if size is None else size
    if index is None:
        for a in range(0, len(source), size):
            yield source.samples(np.arange(a, min(len(source), a + size)))
    else:
        for a in range(0, len(index), size):
            yield source.samples(index[a:a + size])


def whole_trajectory(source: TrajectorySource) -> Trajectory:
    """The whole trajectory of ``source``, with its estimates (for runs that fit in memory)."""
    traj = concatenate(list(blocks(source)))
    traj.estimates = source.estimates
    return traj


def bracketing(times, at):
    """Sample indices of ``times`` (N,) around each of the times ``at`` (the pair linear interpolation
    uses, :func:`vanpos.evaluation.antenna_at`) and the first and last: a sparse trajectory of these gives the
    whole one's interpolation."""
    i0 = np.clip(np.searchsorted(times, at, side="right") - 1, 0, len(times) - 2)
    return sorted_union(i0, i0 + 1, [0, len(times) - 1])


def sorted_union(*indices):
    """The sorted unique values of the integer arrays ``indices`` together (``np.union1d`` of them all, by a
    stable sort and a neighbour comparison: some 30 times faster on the mostly sorted rows a trajectory
    asks for, where ``np.unique`` hashes)."""
    rows = np.concatenate([np.asarray(i, np.int64).ravel() for i in indices])
    rows.sort(kind="stable")
    keep = np.empty(len(rows), np.bool_)
    keep[:1] = True
    np.not_equal(rows[1:], rows[:-1], out=keep[1:])
    return rows[keep]


def concatenate(parts) -> Trajectory:
    """One trajectory of consecutive blocks (their per-sample ``extra`` arrays too)."""
    if len(parts) == 1:
        return parts[0]

    def cat(name):
        values = [getattr(p, name) for p in parts]
        return None if values[0] is None else np.concatenate(values)

    traj = Trajectory(cat("time"), cat("lla"), cat("v_n"), cat("rph"), cat("sd_ned"), cat("sd_v_n"), cat("sd_rph"))
    traj.extra = {k: np.concatenate([p.extra[k] for p in parts]) for k in parts[0].extra}
    return traj
