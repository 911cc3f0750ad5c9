"""Canonical containers: columnar arrays with fixed names, one time scale (GPS seconds since the epoch).

Readers convert units, axes and time scales into these at the file boundary; nothing downstream guesses.
Each container checks shapes on construction.
"""

from dataclasses import dataclass, field

import numpy as np

from vanpos.order_statistics import median


def _as_column(name, value, n=None, width=None):
    arr = np.ascontiguousarray(value, dtype=float)
    expected = (n,) if width is None else (n, width)
    if arr.ndim != len(expected) or (n is not None and arr.shape[0] != n) or (
        width is not None and arr.shape[1] != width
    ):
        raise ValueError(f"{name} must have shape {expected}, got {arr.shape}")
    return arr


def _interval_lengths(time):
    """(N,) lengths of the intervals ending at each stamp; row 0 repeats row 1."""
    dt = np.diff(time, prepend=np.nan)
    if len(dt) > 1:
        dt[0] = dt[1]
    return dt


@dataclass
class ImuData:
    """IMU increments in the body frame.

    Attributes
    ----------
    time : (N,) GPS seconds since the epoch, strictly increasing.
    dtheta_b : (N, 3) angle increments [rad] over ``(time[k-1], time[k]]``.
    dv_b : (N, 3) velocity increments (integrated specific force) [m/s] over the same interval.
    bridge_psd : (N, 2) or None: on samples that bridge a gap in the recorded data
        (:func:`vanpos.ins.gaps.bridge_gaps`), the noise density of the unknown motion there — velocity
        [m^2/s^3] and attitude [rad^2/s] — which the filter adds to its process noise; zero elsewhere.
    """

    time: np.ndarray
    dtheta_b: np.ndarray
    dv_b: np.ndarray
    bridge_psd: np.ndarray | None = None

    def __post_init__(self):
        self.time = _as_column("time", self.time)
        n = self.time.shape[0]
        self.dtheta_b = _as_column("dtheta_b", self.dtheta_b, n, 3)
        self.dv_b = _as_column("dv_b", self.dv_b, n, 3)
        if self.bridge_psd is not None:
            self.bridge_psd = _as_column("bridge_psd", self.bridge_psd, n, 2)
        if n > 1 and not np.all(np.diff(self.time) > 0):
            raise ValueError("IMU time stamps must be strictly increasing")

    def __len__(self):
        return self.time.shape[0]

    @property
    def dt(self):
        """(N,) interval lengths [s]; row 0 repeats row 1."""
        return _interval_lengths(self.time)

    @property
    def rate_hz(self):
        """Median sample rate [Hz]."""
        return 1.0 / float(median(np.diff(self.time)))

    @property
    def omega_ib_b(self):
        """(N, 3) mean angular rate over each interval [rad/s]."""
        return self.dtheta_b / self.dt[:, None]

    @property
    def f_b(self):
        """(N, 3) mean specific force over each interval [m/s^2]."""
        return self.dv_b / self.dt[:, None]

    @classmethod
    def from_rates(cls, time, omega_ib_b, f_b):
        """Build from rates [rad/s] and specific force [m/s^2], each taken as the mean over the
        interval that ends at its time stamp (the convention of most rate-output IMUs)."""
        dt = _interval_lengths(np.asarray(time, dtype=float))
        return cls(time, np.asarray(omega_ib_b) * dt[:, None], np.asarray(f_b) * dt[:, None])


@dataclass
class GnssSolution:
    """A GNSS position (and optionally velocity) solution of one antenna.

    Attributes
    ----------
    time : (N,) GPS seconds since the epoch.
    lla : (N, 3) antenna position: latitude, longitude [rad], ellipsoidal height [m].
    cov_ned : (N, 3, 3) position covariance in NED [m^2].
    v_n : (N, 3) antenna velocity NED [m/s], or None.
    cov_v_ned : (N, 3, 3) velocity covariance [m^2/s^2], or None.
    quality : (N,) integer flag, RTKLIB's Q (1 fix, 2 float, 3 SBAS, 4 DGPS, 5 single, 6 PPP).
    n_sat : (N,) number of satellites (0 where unknown).
    sigma_source : ``"stated"`` (the covariance is the receiver's own, a formal precision) or
        ``"assumed"`` (the file had none: the reader's figure for the fix type and HDOP).
    """

    time: np.ndarray
    lla: np.ndarray
    cov_ned: np.ndarray
    v_n: np.ndarray | None = None
    cov_v_ned: np.ndarray | None = None
    quality: np.ndarray | None = None
    n_sat: np.ndarray | None = None
    sigma_source: str = "stated"
    device_clock: object | None = None
    """A :class:`vanpos.io.table.DeviceClock` where the file stamped its rows with a device's clock too."""

    def __post_init__(self):
        self.time = _as_column("time", self.time)
        n = self.time.shape[0]
        self.lla = _as_column("lla", self.lla, n, 3)
        self.cov_ned = np.ascontiguousarray(self.cov_ned, dtype=float).reshape(n, 3, 3)
        if self.v_n is not None:
            self.v_n = _as_column("v_n", self.v_n, n, 3)
            self.cov_v_ned = np.ascontiguousarray(self.cov_v_ned, dtype=float).reshape(n, 3, 3)
        self.quality = np.ones(n, int) if self.quality is None else np.asarray(self.quality, int)
        self.n_sat = np.zeros(n, int) if self.n_sat is None else np.asarray(self.n_sat, int)

    def __len__(self):
        return self.time.shape[0]


@dataclass
class OdometerData:
    """Odometer (DMI) distance increments.

    Attributes
    ----------
    time : (N,) GPS seconds since the epoch.
    distance : (N,) distance travelled over ``(time[k-1], time[k]]`` [m], signed (negative reversing).
    """

    time: np.ndarray
    distance: np.ndarray

    def __post_init__(self):
        self.time = _as_column("time", self.time)
        self.distance = _as_column("distance", self.distance, self.time.shape[0])

    def __len__(self):
        return self.time.shape[0]


@dataclass
class Trajectory:
    """Position, velocity and attitude of the IMU reference point, with optional 1-sigma figures.

    Attributes
    ----------
    time : (N,) GPS seconds since the epoch.
    lla : (N, 3) latitude, longitude [rad], ellipsoidal height [m].
    v_n : (N, 3) velocity NED [m/s].
    rph : (N, 3) roll, pitch, heading [rad].
    sd_ned : (N, 3) position sigma north, east, down [m], or None.
    sd_v_n : (N, 3) velocity sigma [m/s], or None.
    sd_rph : (N, 3) attitude sigma roll, pitch, heading [rad], or None.
    estimates : block name -> :class:`EstimateSeries`: what a filter estimated besides the navigation
        state (sensor errors, time offset, ...), with sigmas, per filter epoch.
    extra : other per-sample arrays a producer adds, named in its docs (``q_nb`` (N, 4) the attitude
        quaternion, ``sensor`` (N, 12) the smoothed bg, ba, sg, sa at every sample, ...).
    """

    time: np.ndarray
    lla: np.ndarray
    v_n: np.ndarray
    rph: np.ndarray
    sd_ned: np.ndarray | None = None
    sd_v_n: np.ndarray | None = None
    sd_rph: np.ndarray | None = None
    estimates: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        self.time = _as_column("time", self.time)
        n = self.time.shape[0]
        self.lla = _as_column("lla", self.lla, n, 3)
        self.v_n = _as_column("v_n", self.v_n, n, 3)
        self.rph = _as_column("rph", self.rph, n, 3)
        for name in ("sd_ned", "sd_v_n", "sd_rph"):
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, _as_column(name, value, n, 3))

    def __len__(self):
        return self.time.shape[0]

    def take(self, index):
        """The samples ``index`` (indices or a slice) as a new Trajectory: the per-sample fields and the
        per-sample arrays of ``extra`` taken, ``estimates`` (per epoch) shared."""
        n = len(self)
        pick = (lambda a: None if a is None else a[index])
        out = Trajectory(self.time[index], self.lla[index], self.v_n[index], self.rph[index], pick(self.sd_ned),
                         pick(self.sd_v_n), pick(self.sd_rph))
        out.extra = {k: v[index] for k, v in self.extra.items() if isinstance(v, np.ndarray) and len(v) == n}
        out.estimates = self.estimates
        return out


def sample_ticks(time, rate_hz):
    """Indices of the samples at or first after each tick of a ``rate_hz`` [Hz] grid of ``time`` [s]; None
    where every sample is kept (``rate_hz`` None, or the samples no faster than it)."""
    if rate_hz is None or len(time) < 2:
        return None
    tick = np.floor(np.asarray(time) * rate_hz + 1e-6)
    index = np.concatenate([[0], np.flatnonzero(np.diff(tick) > 0) + 1])
    return None if len(index) == len(time) else index


@dataclass
class EstimateSeries:
    """One error-state block's estimate over time, with its 1-sigma.

    ``block``: its name in the filter's block table (``bg``, ``dt``, ...); ``key``: its report name
    (``gyro_bias``, ``time_offset``, ...); ``time`` (E,) GPS s; ``value``, ``sd`` (E, k) in ``unit``
    (SI); ``axes`` (k,) labels of its elements.
    """

    block: str
    key: str
    time: np.ndarray
    value: np.ndarray
    sd: np.ndarray
    unit: str
    axes: tuple

    def __len__(self):
        return self.time.shape[0]

    @property
    def last(self):
        """(value (k,), sd (k,)) at the last epoch."""
        return self.value[-1], self.sd[-1]
