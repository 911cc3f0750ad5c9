"""The whole integration of one drive: alignment while parked, the forward filter, the smoother.

``integrate(imu, antennas, static_windows, noise, options)`` is what ``vanpos demo`` and
``vanpos process`` call, with an :class:`IntegrationOptions` built once: the first static window
aligns (levelling, heading from two antennas, a given value or the course, fine alignment on zero
velocity), then the filter runs over all the data from the start with GNSS position and velocity
of the primary antenna, zero velocity in every static window and the twin-antenna heading in the
first, and the smoother runs back over it.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from vanpos.containers import GnssSolution, ImuData, Trajectory
from vanpos.errors import FilterDiverged, VanposInputError
from vanpos.filter.alignment import KINEMATIC_HEADING_SD, AlignmentResult, fine_align, initial_conditions, \
    kinematic_start
from vanpos.filter.forward import ForwardResult, ForwardSource, InitialConditions, run_forward, whole_trajectory
from vanpos.filter.layout import SENSOR_BLOCKS, block_slice
from vanpos.filter.measurements import NOT_REACHED, USED, Measurements
from vanpos.filter.noise import GnssErrorModel, NoiseModel
from vanpos.filter.options import FilterOptions
from vanpos.filter.smoother import GainsAhead, SmoothedSource
from vanpos.ins.alignment import MIN_COURSE_SPEED, baseline_angles, baseline_headings, coarse_level, course_of, \
    gnss_velocity, heading_changes, mean_heading
from vanpos.ins.gaps import bridge_gaps
from vanpos.order_statistics import distinct, median
from vanpos.rotation import angle_between_rph, mat_from_rotvec, mat_from_rph, rph_from_mat, rotvec_from_mat, \
    wrap_pi


@dataclass
class Antenna:
    """A GNSS antenna: its solution and the lever arm from the IMU to it in b [m]."""

    name: str
    gnss: GnssSolution
    lever_arm_m: np.ndarray


@dataclass
class NonholonomicAid:
    """The non-holonomic constraint: the van's wheels do not slide sideways or leave the road.

    ``lever_arm_m``: IMU to the point it holds at (the middle of the rear axle on the road, b [m]): a
    point ahead of or behind it slides sideways in turns; ``sd_mps``: lateral and vertical sigmas."""

    lever_arm_m: tuple = (0.0, 0.0, 0.0)
    sd_mps: tuple = (0.1, 0.1)
    rate_hz: float = 10.0


@dataclass
class OdometerAid:
    """Odometer speed at the wheel point ``lever_arm_m`` (IMU to it, b [m]) with sigma ``sd_mps``, and
    its scale factor estimated from ``scale_sd`` [-] (the state ``odo``); ``signed``: whether it counts
    down when reversing (None: signed where any increment is negative, :meth:`Measurements.add_odometer`)."""

    data: object
    lever_arm_m: tuple = (0.0, 0.0, 0.0)
    sd_mps: float = 0.05
    scale_sd: float = 0.01
    min_interval_s: float = 0.1
    signed: bool | None = None


@dataclass(frozen=True)
class HeadingSeries:
    """Heading measurements of one source, e.g. a GNSS compass's HDT: ``time`` (M,) GPS s, ``heading``
    (M,) of the body x axis [rad], ``sd`` [rad] (scalar or (M,))."""

    name: str
    time: np.ndarray
    heading: np.ndarray
    sd: object


@dataclass(frozen=True)
class HeightSeries:
    """Height measurements of one source: ``time`` (M,) GPS s, ``height_m`` (M,) ellipsoidal height of
    the point at ``lever_arm_m`` (IMU to it, b [m]), ``sd_m`` [m] (scalar or (M,))."""

    name: str
    time: np.ndarray
    height_m: np.ndarray
    sd_m: object
    lever_arm_m: tuple = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class AidingOptions:
    """Which aids the run uses and how (SI units, radians).

    ``gnss_velocity``: use the primary antenna's velocity too (where its solution has one);
    ``zero_velocity_sd_mps``: sigma of the zero-velocity updates in the static windows; ``zero_rate``:
    zero angular rate there too (the gyro biases and the heading held while parked,
    :meth:`Measurements.add_zero_rate`);
    ``twin_antenna``: where two antennas give a baseline, use it in the alignment only
    (``"alignment"``, the paper's use) or over the whole run (``"always"``); ``heading`` /
    ``heading_sd``: a known initial heading [rad] and its sigma; ``headings``: heading measurements
    (:class:`HeadingSeries`); ``heights``: height measurements (:class:`HeightSeries`);
    ``nonholonomic`` / ``odometer``: the vehicle-motion aids, outside the static windows (the odometer
    carries the non-holonomic rows too where both are on); ``adapt_gnss``: scale the primary antenna's
    stated covariances per fix class where the innovations show them too small (:func:`gnss_variance_factors`).
    """

    gnss_velocity: bool = True
    zero_velocity_sd_mps: float = 0.01
    zero_rate: bool = True
    twin_antenna: str = "alignment"
    heading: float | None = None
    heading_sd: float | None = None
    headings: tuple = ()
    heights: tuple = ()
    nonholonomic: NonholonomicAid | None = None
    odometer: OdometerAid | None = None
    adapt_gnss: bool = True

    def __post_init__(self):
        if self.twin_antenna not in ("alignment", "always"):
            raise VanposInputError(f"expected 'alignment' or 'always', got {self.twin_antenna!r}",
                                   field="twin_antenna")
        if not self.zero_velocity_sd_mps > 0:
            raise VanposInputError(f"expected a positive sigma, got {self.zero_velocity_sd_mps}",
                                   field="zero_velocity_sd_mps")


@dataclass(frozen=True)
class IntegrationOptions:
    """Everything :func:`integrate` is told besides the data: the filter's and the aids' options, and
    whether to smooth."""

    filter: FilterOptions = field(default_factory=FilterOptions)
    aiding: AidingOptions = field(default_factory=AidingOptions)
    smoother: bool = True
    spare_core: bool = True
    """Whether a core is free beside the run: every GNSS adaptation round then makes its smoother's gains while
    it runs (:class:`vanpos.filter.smoother.GainsAhead`), as the last round and the second linearisation always
    do, though a round that is rerun throws them away (the same numbers either way). False where the runs
    already keep every core busy (a batch's workers): only the passes sure to be smoothed make them."""


@dataclass
class IntegrationResult:
    """The alignment, the forward run and the smoothed trajectory (None without the smoother): ``smoothing``
    makes it block by block (:class:`vanpos.filter.smoother.SmoothedSource`), ``smoothed`` is it whole.
    The final pass's smoother runs on first use of ``smoothing``: a caller starts what needs only the
    forward run (its writers) first, and that work overlaps the backward pass."""

    alignment: AlignmentResult
    forward: ForwardResult
    _smoothing: SmoothedSource | None
    imu_gaps: list = field(default_factory=list)
    """:class:`vanpos.ins.gaps.ImuGap` found in the IMU data and bridged (``forward.imu`` is the bridged data)."""
    gnss_error: GnssErrorModel | None = None
    """The correlated GNSS error model the run carried (the default one derived from the solution, where asked)."""
    gnss_scale: dict = field(default_factory=dict)
    """Source name -> {quality flag: factor} applied to the stated covariances (only those above 1)."""
    relinearised_deg: float | None = None
    """How far [deg] the first pass's smoothed start attitude lay from the start where the run was
    linearised again from it (:data:`RELINEARISE_DEG`); None where it was not."""
    smoother: bool = True
    """Whether the run is smoothed (``smoothing`` is None where not)."""
    _smoothed: Trajectory | None = None
    _gains: GainsAhead | None = None
    """The final pass's gains made while it ran, for its smoother (taken by it)."""

    @property
    def smoothing(self) -> SmoothedSource | None:
        """The final pass's smoothed trajectory, block by block (the backward pass runs on first use)."""
        if self._smoothing is None and self.smoother:
            gains, self._gains = self._gains, None
            self._smoothing = SmoothedSource(self.forward, gains)
        return self._smoothing

    @property
    def smoothed(self) -> Trajectory | None:
        """The whole smoothed trajectory (made on first use; a long run's writers take it block by block)."""
        if self._smoothed is None and self.smoothing is not None:
            self._smoothed = whole_trajectory(self.smoothing)
        return self._smoothed

    @property
    def final(self):
        """The source of the run's final trajectory: the smoothed one, or the forward one without the smoother."""
        return self.smoothing if self.smoothing is not None else ForwardSource(self.forward)


@dataclass
class TwinAntennaBaseline:
    """Per-epoch azimuth and elevation [rad] of the baseline ``baseline_b`` (secondary -> primary, b,
    [m]), with per-epoch sigmas [rad] from their scatter while parked."""

    time: np.ndarray
    azimuth: np.ndarray
    elevation: np.ndarray
    sd_azimuth: float
    sd_elevation: float
    baseline_b: np.ndarray

    def add_to(self, meas: Measurements, name, window=None):
        """Add the epochs inside ``window`` (start, end) [GPS s] (all when None) to ``meas``."""
        sel = np.ones(len(self.time), bool) if window is None else \
            (self.time >= window[0]) & (self.time <= window[1])
        meas.add_baseline(name, self.time[sel], self.azimuth[sel], self.elevation[sel], self.sd_azimuth,
                          self.sd_elevation, self.baseline_b)


def alignment_heading(imu: ImuData, antennas, window, heading=None, sd_heading=None, noise: NoiseModel | None = None,
                      time_offset_sd=None):
    """Heading for the alignment: given, else from two antennas over ``window``, else from the course.

    Returns (heading, sd, :class:`TwinAntennaBaseline` or None, source). The filter gets the antennas
    as baseline azimuth and elevation (exact for any mounting); the starting heading converts their
    mean azimuth with the levelled roll and pitch. A course heading is a course after the window less the
    gyro's heading change since the window's end, with its sigma (:func:`parked_course`): a van pulls out
    turning, and a GNSS outage as it moves off puts the first course far from the stop. The filter starts
    from it, as from a given heading, and is not told the course again; the source says which course.
    """
    if heading is not None:
        return float(heading), float(sd_heading if sd_heading is not None else np.radians(1.0)), None, "given"
    if len(antennas) >= 2:
        start = int(np.searchsorted(imu.time, window[0]))
        stop = int(np.searchsorted(imu.time, window[1], side="right"))
        roll, pitch, _ = coarse_level(imu, start, stop)
        primary, secondary = antennas[0], antennas[1]
        t, h = baseline_headings(primary.gnss, secondary.gnss, primary.lever_arm_m,
                                 secondary.lever_arm_m, roll, pitch)
        sel = (t >= window[0]) & (t <= window[1])
        if np.count_nonzero(sel) < 3:
            raise VanposInputError("fewer than three twin-antenna epochs in the static window", field="gnss")
        mean, sd_mean = mean_heading(h[sel])
        t_b, azimuth, elevation = baseline_angles(primary.gnss, secondary.gnss)
        parked = (t_b >= window[0]) & (t_b <= window[1])
        sd_az = max(float(np.std(wrap_pi(azimuth[parked] - mean_heading(azimuth[parked])[0]), ddof=1)), 1e-4)
        sd_el = max(float(np.std(elevation[parked], ddof=1)), 1e-4)
        baseline_b = np.asarray(primary.lever_arm_m) - np.asarray(secondary.lever_arm_m)
        return mean, sd_mean, TwinAntennaBaseline(t_b, azimuth, elevation, sd_az, sd_el, baseline_b), \
            f"twin antennas {primary.name}-{secondary.name} (eq. 1)"
    heading, sd, t_course, baseline = parked_course(imu, antennas[0].gnss, window, noise, time_offset_sd)
    how = ("the receiver's velocity" if antennas[0].gnss.v_n is not None else
           "neighbouring fixes" if baseline is None else f"fixes {baseline:g} s apart")
    source = f"GNSS course {t_course - window[1]:.1f} s after the stop ({how}), turned back by the gyro"
    return heading, sd, None, source


PARKED_COURSE_SPAN_S = 120.0
"""[s] how long after the first course fast enough :func:`parked_course` looks for a better one: a van is
under way within two minutes of pulling out, and the gyro's terms grow with the time since the stop."""
PARKED_COURSE_BASELINES_S = (None, 1.0, 2.0, 4.0)
"""[s] the position differences :func:`parked_course` tries where the fixes have no velocity: the
neighbouring epochs, then the first and last epochs within half of each either side (2 m fixes at 10 Hz:
14, 2.8, 1.4 and 0.7 m/s of noise)."""
NEARLY_BEST = 1.1
""":func:`parked_course` takes the first course whose heading sigma is within this factor of the best
one: as good, and nearer the stop."""


def parked_course(imu: ImuData, gnss: GnssSolution, window, noise: NoiseModel | None = None,
                  time_offset_sd=None):
    """(heading, sd, time, baseline) of the parked heading in ``window`` from the course after it, less the
    gyro's heading change since the window's end (:func:`vanpos.ins.alignment.heading_changes`).

    Every epoch after the stop moving at :data:`~vanpos.ins.alignment.MIN_COURSE_SPEED` or more, up to
    :data:`PARKED_COURSE_SPAN_S` after the first such, is a candidate, with the receiver's velocity or,
    from position-only fixes, each of the differences of :data:`PARKED_COURSE_BASELINES_S`. A candidate's
    sigma (:func:`course_heading_sd`) is its course's noise, the slip and mounting floor, the gyro's terms
    over the turn and the time since, for position differences the chord's (a difference over a span is
    a mean course there: the gyro's heading range over the span over sqrt(12), as if anywhere in it),
    and the IMU's residual time offset ``time_offset_sd`` [s] times the heading rate there. The first
    candidate within :data:`NEARLY_BEST` of the smallest sigma is taken:
    the first course after the stop where that is good (an RTK solution's neighbouring epochs), a
    later, faster and straighter one over a longer span where it is not (2 m fixes without velocity:
    tens of degrees at the first epoch, 2-5 degrees at speed)."""
    start = int(np.searchsorted(imu.time, window[0]))
    stop = int(np.searchsorted(imu.time, window[1], side="right"))
    t = np.asarray(gnss.time)
    after = (t > window[1]) & (t <= imu.time[-1])
    step = float(median(np.diff(t))) if len(t) > 1 else 1.0
    best = None
    for baseline in (None,) if gnss.v_n is not None else PARKED_COURSE_BASELINES_S:
        v_n, cov_v, t_lo, t_hi = gnss_velocity(gnss, baseline_s=baseline, spans=True)
        course, sd_course, speed = course_of(v_n, cov_v)
        k = np.flatnonzero(after & (speed >= MIN_COURSE_SPEED) & (t_lo >= window[1]))
        if len(k) == 0:
            continue
        k = k[t[k] <= t[k[0]] + PARKED_COURSE_SPAN_S]
        # a difference is the mean course over its span: turned back from the span's middle, its chord
        # term the gyro's heading range over the span; the heading rate for the time offset over the span
        # (or a GNSS interval about a receiver's velocity)
        a, b = (t_lo[k], t_hi[k]) if gnss.v_n is None else (t[k] - 0.5 * step, t[k] + 0.5 * step)
        tk = 0.5 * (t_lo[k] + t_hi[k])
        turn, lo, hi = heading_changes(imu, start, stop, window[1],
                                       np.maximum(np.concatenate([tk, a, b]), window[1])).reshape(3, -1)
        extra = np.abs(hi - lo) / np.sqrt(12.0) if gnss.v_n is None else np.zeros(len(k))
        if time_offset_sd:
            extra = np.hypot(extra, np.abs(hi - lo) / (b - a) * time_offset_sd)
        sd = course_heading_sd(np.hypot(sd_course[k], extra), turn, tk - window[1], window[1] - window[0],
                               noise)
        first = int(np.flatnonzero(sd <= NEARLY_BEST * sd.min())[0])
        if best is None or sd[first] < best[1] / NEARLY_BEST:
            best = (float(wrap_pi(course[k[first]] - turn[first])), float(sd[first]), float(tk[first]), baseline)
    if best is None:
        raise VanposInputError(f"the vehicle never moves faster than {MIN_COURSE_SPEED} m/s after the stop it "
                               "aligns in: no course heading; give aiding.heading_deg", field="gnss velocity")
    return best


def course_heading_sd(sd_course, turn, elapsed_s, parked_s, noise: NoiseModel | None):
    """[rad] sigma of a parked heading from a course ``elapsed_s`` after a stop of ``parked_s`` less the
    gyro's ``turn`` since (arrays of candidates, or numbers): the course's ``sd_course`` with the car's
    slip and the IMU's mounting (together :data:`~vanpos.filter.alignment.KINEMATIC_HEADING_SD`), and from
    the gyro's ``noise`` model the scale factor over the turn, the white noise's random walk, and the bias
    left after the stop's mean rate (its white noise over the stop, and its walk since) over the elapsed
    time."""
    var = sd_course ** 2 + KINEMATIC_HEADING_SD ** 2
    if noise is not None:
        g = noise.gyro
        density = float(np.max(g.noise_density))
        walk = float(np.max(g.bias_walk))
        bias_left = density ** 2 / max(parked_s, 1e-3) + walk ** 2 * elapsed_s / 3.0
        var += (g.scale_factor_sd * turn) ** 2 + density ** 2 * elapsed_s + bias_left * elapsed_s ** 2
    return np.sqrt(var)


def parked_heading(headings, window, min_count=3):
    """(heading, sigma, description) from heading measurements (:class:`HeadingSeries`) inside the
    parked ``window`` — a GNSS compass's HDT — or None. The sigma is one measurement's, not divided by
    the square root of their number: a compass's errors while parked are one error."""
    for series in headings:
        t_h = np.asarray(series.time)
        inside = (t_h >= window[0]) & (t_h <= window[1])
        if np.count_nonzero(inside) >= min_count:
            mean, _ = mean_heading(np.asarray(series.heading)[inside])
            return mean, float(np.max(series.sd)), f"{series.name} (mean of {np.count_nonzero(inside)} while parked)"
    return None


def integrate(imu: ImuData, antennas, static_windows, noise: NoiseModel,
              options: IntegrationOptions = IntegrationOptions()) -> IntegrationResult:
    """Align in ``static_windows[0]`` (or, where the data start moving, from the GNSS course and
    acceleration), filter forward over everything, smooth.

    ``antennas``: list of :class:`Antenna`, the first is the primary (its GNSS aids the filter);
    ``static_windows``: (start, end) GPS-second pairs in which the vehicle is parked; the first aligns
    when it starts within :data:`PARKED_START_S` of the data, else the run starts moving
    (:func:`vanpos.filter.alignment.kinematic_start`); ``noise``: the IMU's error model; ``options``: the filter, the aids and the
    smoother (:class:`IntegrationOptions`). The time offset, its drift, the lever arm and the odometer
    scale are not estimated in the parked alignment, where they are unobservable. Gaps in the IMU
    record are bridged first (:func:`vanpos.ins.gaps.bridge_gaps`) and listed in the result.
    """
    aid, filter_options = options.aiding, options.filter
    imu, gaps = bridge_gaps(imu, antennas[0].gnss if antennas else None)
    if not antennas:
        raise VanposInputError("no GNSS antenna given", field="gnss")
    primary = antennas[0]
    g_t = primary.gnss.time
    if len(g_t) == 0 or g_t[-1] < imu.time[0] or g_t[0] > imu.time[-1]:
        span = "none" if len(g_t) == 0 else f"GPS {g_t[0]:.1f}..{g_t[-1]:.1f} s (week {int(g_t[0] // 604800)})"
        raise VanposInputError(f"the GNSS solution ({span}) does not overlap the IMU data (GPS {imu.time[0]:.1f}.."
                               f"{imu.time[-1]:.1f} s, week {int(imu.time[0] // 604800)}): a wrong GPS week, time "
                               "base or file?", field="gnss")
    if isinstance(filter_options.gnss_error, str):  # "auto": the default model of the primary's solution
        filter_options = replace(filter_options, gnss_error=GnssErrorModel.from_solution(primary.gnss))
    parked_start = bool(static_windows) and static_windows[0][0] <= imu.time[0] + PARKED_START_S
    if parked_start:
        window = static_windows[0]
        heading, sd_heading = aid.heading, aid.heading_sd
        compass = parked_heading(aid.headings, window) if heading is None and len(antennas) < 2 else None
        if compass is not None:
            heading, sd_heading = compass[0], compass[1]
        heading, sd, baseline, source = alignment_heading(imu, antennas, window, heading, sd_heading, noise,
                                                          filter_options.time_offset_sd_s)
        if compass is not None:
            source = compass[2]
        alignment = fine_align(imu, primary.gnss, primary.lever_arm_m, window, noise, heading, sd,
                               baseline, source, filter_options, aid.zero_velocity_sd_mps, aid.zero_rate)
        start = int(np.searchsorted(imu.time, window[0]))
        stop = int(np.searchsorted(imu.time, window[1], side="right"))
        init = initial_conditions(imu, start, stop, primary.gnss, primary.lever_arm_m, heading, sd, noise)
    else:  # already moving: a kinematic start from the GNSS course and acceleration
        window, baseline = None, None
        if aid.heading is not None and (aid.heading_sd is None or aid.heading_sd <= BANK_HEADING_SD):
            init, start, alignment = kinematic_start(imu, primary.gnss, primary.lever_arm_m, noise, aid.heading,
                                                     aid.heading_sd)
        else:  # from the course: driving forward or reversing, weighed on the data
            candidates = [kinematic_start(imu, primary.gnss, primary.lever_arm_m, noise, reversing=r)
                          for r in (False, True)]
            probe = _measurements(imu, primary, {}, static_windows, None, None, aid, filter_options, noise)
            init, start, alignment = heading_bank(imu, candidates, probe, noise, filter_options)
    if aid.odometer is not None:
        filter_options = replace(filter_options, odometer_scale_sd=aid.odometer.scale_sd)
    factors = {}
    n = filter_options.state_layout(noise).n

    def ahead():
        """The smoother's gains made beside a pass that will be smoothed (:class:`GainsAhead`)."""
        return GainsAhead(n) if options.smoother else None

    for attempt in range(ADAPT_ROUNDS + 1):
        meas = _measurements(imu, primary, factors, static_windows, window, baseline, aid, filter_options,
                             noise)
        final = not aid.adapt_gnss or attempt == ADAPT_ROUNDS
        # an adaptation round is rerun unless its factors come out 1: it makes gains that may be thrown away
        gains = ahead() if final or options.spare_core else None
        forward = run_forward(imu, init, meas, noise, filter_options, start=start, listener=gains)
        if final:
            break
        found = gnss_variance_factors(forward, primary.name, primary.gnss)
        if not found:
            break
        forward.release()  # the rerun replaces it: not two runs' records in memory at once
        forward = None
        if gains is not None:
            gains.cancel()
        for name, per_quality in found.items():
            for q, f in per_quality.items():
                factors.setdefault(name, {})[q] = factors.get(name, {}).get(q, 1.0) * f
    smoothing = SmoothedSource(forward, gains) if options.smoother else None
    relinearised = None
    if smoothing is not None:
        # Linearised again where the start was far off: the forward filter reruns from the first pass's
        # smoothed start where that pass determined it (:func:`relinearised_start`), the priors' sigmas
        # unchanged (one Gauss-Newton step). Started several degrees and tens of mg off (a moving start
        # always is; a consumer MEMS levelled on a 50-80 mg bias is too), the first pass settles with small
        # sigmas on a tilt and accelerometer bias its first-order error model got wrong by the neglected terms.
        first = smoothing.samples([0])
        moved = float(np.degrees(angle_between_rph(first.rph[0], init.rph)))
        if not parked_start or moved > RELINEARISE_DEG:
            relinearised = moved
            rph, v_n, sensor = relinearised_start(init, smoothing, first, noise, filter_options)
            init = replace(init, rph=rph, v_n=v_n, sensor=sensor)
            forward.release()
            forward = smoothing = None
            gains = ahead()
            forward = run_forward(imu, init, meas, noise, filter_options, start=start, listener=gains)
            # its smoother runs on the result's first use (IntegrationResult.smoothing); its gains are made by
            # then: the caller may fork its writers first
            if gains is not None:
                gains.settle()
    return IntegrationResult(alignment, forward, smoothing, gaps, filter_options.gnss_error, factors,
                             relinearised_deg=relinearised, smoother=options.smoother,
                             _gains=gains if smoothing is None else None)


def relinearised_start(init: InitialConditions, smoothing, first, noise: NoiseModel, options: FilterOptions):
    """(rph, v_n (3,), sensor (12,)) the second linearisation starts from, given the first pass's smoothed
    start ``first`` (a one-sample trajectory of ``smoothing``).

    The second pass takes its start as the prior's mean, with the prior's sigmas. For a linear-Gaussian state
    that moves the final estimate a second time by (smoothed / prior covariance) times the start's shift: the
    data are counted twice. In the prior's whitened coordinates, along each eigen-direction of the smoothed
    start covariance (variance ``lambda`` of the prior's 1) that second move is ``sqrt(lambda) |a|`` smoothed
    sigmas for a shift of ``a`` prior sigmas. Where the data pinned a direction (the attitude, the biases) it is
    nothing, and the start takes the whole smoothed shift. Along a direction the data barely see and the first
    pass moved far (the z accelerometer's scale against its bias under gravity; scale factors a drive's turns
    hardly excite) the whole shift would move the estimate twice as far as the data said, at a sigma that said
    otherwise: the start takes the shift only as far as its second move stays within
    :data:`RELINEARISE_SECOND_MOVE_SD` smoothed sigmas (a step limited like a trust region's; the prior's mean
    along the direction beyond). Components the layout does not carry, or whose prior sigma is 0, start as
    smoothed."""
    lay = smoothing.result.layout
    P = init.physical_covariance(noise, options)
    phys = np.r_[block_slice("att"), block_slice("vel"), np.r_[tuple(block_slice(b) for b in SENSOR_BLOCKS)]]
    C_p, C_s = mat_from_rph(init.rph), mat_from_rph(first.rph[0])
    # the prior start's error if the smoothed start were the truth, in the error state's convention (the
    # filter's value minus the truth; a sensor block holds the residual error its estimate leaves):
    # C_p = (I - [phi x]) C_s, v_p - v_s, s_s - s_p
    e = np.concatenate([rotvec_from_mat(C_s @ C_p.T), init.v_n - first.v_n[0],
                        first.extra["sensor"][0] - init.sensor])
    # the components the layout carries with a prior to whiten by (one of sigma 0 cannot have moved)
    carried = (lay.index[phys] >= 0) & (np.diag(P)[phys] > 0.0)
    rows, states = phys[carried], lay.index[phys[carried]]
    try:
        L = np.linalg.cholesky(P[np.ix_(rows, rows)])
    except np.linalg.LinAlgError:  # a prior not positive definite: the smoothed start as it is
        return first.rph[0].copy(), first.v_n[0].copy(), first.extra["sensor"][0].copy()
    w = np.linalg.solve(L, e[carried])  # the shift in prior sigmas
    Q = np.linalg.solve(L, np.linalg.solve(L, smoothing.P_start[np.ix_(states, states)]).T)
    lam, U = np.linalg.eigh(0.5 * (Q + Q.T))
    a = U.T @ w
    # along each direction the shift whose second move is at most RELINEARISE_SECOND_MOVE_SD smoothed sigmas
    limit = RELINEARISE_SECOND_MOVE_SD / np.sqrt(np.maximum(lam, 1e-300))
    e_new = e.copy()
    e_new[carried] = L @ (U @ np.clip(a, -limit, limit))
    # the start's estimate of the truth from its error relative to the prior start
    rph = rph_from_mat(mat_from_rotvec(e_new[0:3]) @ C_p)
    return rph, init.v_n - e_new[3:6], init.sensor + e_new[6:]


RELINEARISE_SECOND_MOVE_SD = 1.0
"""[smoothed sigmas] largest second move (:func:`relinearised_start`) the second linearisation's start may
cause along any direction: within one of its sigmas an estimate stays honest."""
RELINEARISE_DEG = 1.0
"""A parked start whose first pass's smoothed start attitude lies further than this from the levelled
one is run again from it: the error model's neglected second-order terms (half the angle squared) reach
0.01 deg there, a tenth of the tilt sigma a GNSS-aided MEMS settles at. Moving starts always are."""
BANK_HEADING_SD = np.radians(30.0)
"""A given heading with a wider sigma than this does not start a moving run: the linear filter cannot
carry it, and the course does better (:func:`heading_bank`)."""
BANK_SPANS_S = (60.0, 300.0, np.inf)
"""[s] the spans over which :func:`heading_bank` runs each hypothesis, the next only where the last left it
ambiguous: a car accelerates, brakes or turns within a minute, and a wrong nose direction turns every one
of those into the wrong acceleration; a vehicle that does none of that for minutes gets the whole run."""
BANK_NIS_CAP = 25.0
"""Largest NIS per degree of freedom one measurement adds to a hypothesis's score: a wrong hypothesis
piles up many large ones, an outlier that both see counts once, bounded."""
BANK_DECISIVE = 2.0 * np.log(1000.0)
"""Score difference (-2 ln of a likelihood ratio, 1000 to 1) that decides between two hypotheses; less is
ambiguous and reported."""
NEVER = 1 << 30
"""``max_rejections`` of a hypothesis's probe: a wrong start is never forced in."""


def heading_bank(imu, candidates, measurements, noise, options):
    """The likeliest of the moving-start hypotheses ``candidates`` ((init, start row, AlignmentResult)
    each, the first the a-priori likelier: driving forward), its AlignmentResult carrying every
    hypothesis's score.

    A linearised filter cannot start from a heading that may be 180 degrees off, so each hypothesis
    runs its own filter over the first of :data:`BANK_SPANS_S` from the start with every measurement
    and without forcing (a wrong one rejects and stays wrong, instead of being pulled in), scored by its summed
    NIS (each measurement's capped at :data:`BANK_NIS_CAP` per degree of freedom; -2 ln of the
    likelihood up to the covariances' determinants, alike across hypotheses that differ only in the
    heading). The lowest wins; a difference under :data:`BANK_DECISIVE` runs them over the next, longer
    span, and is ambiguous after the last: the first hypothesis is kept and the run says so
    (:func:`vanpos.filter.integrity.doubtful_periods`).
    """
    probe = replace(options, max_rejections=NEVER)
    start = candidates[0][1]
    for span in BANK_SPANS_S:
        stop = min(len(imu), int(np.searchsorted(imu.time, imu.time[start] + span)) + 1)
        scores = []
        for init, row, _ in candidates:
            try:
                forward = run_forward(imu, init, measurements, noise, probe, start=row, stop=stop)
            except FilterDiverged:  # a hypothesis whose filter leaves the finite numbers is not the drive
                scores.append(np.inf)
                continue
            reached = (forward.status != NOT_REACHED) & np.isfinite(forward.nis)
            dof = np.maximum(forward.measurements.used_rows[reached], 1)
            scores.append(float(np.sum(np.minimum(forward.nis[reached], BANK_NIS_CAP * dof))))
        if not np.any(np.isfinite(scores)):
            raise FilterDiverged(f"every moving-start hypothesis's filter diverged within {span:.0f} s of the start "
                                 "(the IMU's units and axes, the lever arms, the GNSS sigmas?)", field="filter")
        best = int(np.argmin(scores))
        margin = min(s - scores[best] for k, s in enumerate(scores) if k != best)
        if margin >= BANK_DECISIVE or stop == len(imu):
            break
    ambiguous = margin < BANK_DECISIVE
    if ambiguous:
        best = 0
    init, start, alignment = candidates[best]
    span = float(imu.time[stop - 1] - imu.time[start])
    hypotheses = [{"label": c[2].heading_source, "heading_deg": float(np.degrees(c[2].rph[2])), "score": s,
                   "span_s": span, "chosen": k == best} for k, (c, s) in enumerate(zip(candidates, scores))]
    return init, start, replace(alignment, hypotheses=hypotheses, ambiguous=bool(ambiguous))


PARKED_START_S = 60.0
"""A static window starting within this many seconds of the IMU data aligns parked (the data before it
are skipped); later, or none, and the run starts moving (:func:`vanpos.filter.alignment.kinematic_start`)."""
ADAPT_ROUNDS = 3
"""Reruns of the forward filter with the GNSS covariances scaled by the innovations' evidence."""
MIN_ADAPT_EPOCHS = 20
"""Fewest used epochs of a fix class that may scale its covariance."""
MAX_VARIANCE_FACTOR = 100.0
"""Largest variance factor of one round (sigmas at most 10 times the stated)."""


def gnss_variance_factors(forward, name, gnss):
    """Variance factors {source: {quality: factor}} for the primary antenna's position and velocity per fix
    class: the mean NIS per degree of freedom of the class's used epochs where it is significantly above 1
    (beyond three standard errors of the mean of a chi-square per degree of freedom, and beyond 1.1), never
    below 1: a file whose sigmas are honest or cautious is left as it is. The factors apply to the position's
    white part (the innovations between fixes see that, not the slowly varying correlated part) and to the
    velocity."""
    out = {}
    quality = np.zeros(len(gnss), int) if gnss.quality is None else np.asarray(gnss.quality)
    m = forward.measurements
    for source in (f"{name} position", f"{name} velocity"):
        if source not in m.sources:
            continue
        s = m.sources.index(source)
        sel = (m.source == s) & (forward.status == USED)
        if not np.any(sel):
            continue
        dof = np.maximum(m.used_rows[sel], 1)
        nis = forward.nis[sel] / dof
        epoch = np.clip(np.searchsorted(gnss.time, m.time[sel] - 1e-6), 0, len(gnss) - 1)
        for q in distinct(quality[epoch]):
            inside = quality[epoch] == q
            count = int(np.count_nonzero(inside))
            if count < MIN_ADAPT_EPOCHS:
                continue
            mean = float(np.mean(nis[inside]))
            limit = max(1.1, 1.0 + 3.0 * np.sqrt(2.0 / (float(np.mean(dof[inside])) * count)))
            if mean > limit:
                out.setdefault(source, {})[int(q)] = min(mean, MAX_VARIANCE_FACTOR)
    return out


def epoch_factors(gnss: GnssSolution, per_quality):
    """(M,) the factor of each epoch's quality in ``per_quality`` ({quality: factor}; 1 where absent)."""
    quality = np.zeros(len(gnss), int) if gnss.quality is None else np.asarray(gnss.quality)
    return np.array([per_quality.get(int(q), 1.0) for q in quality])


def _measurements(imu, primary, factors, static_windows, window, baseline, aid, filter_options, noise):
    """Every measurement of the run: the primary's GNSS (its white position noise and its velocity noise
    times the ``factors`` {source: {quality: factor}}), zero velocity (and zero rate, the gyro's white noise
    from the IMU ``noise`` model), the baseline, the vehicle aids, headings and heights."""
    meas = Measurements.empty()
    gnss = primary.gnss
    meas.add_gnss(primary.name, gnss, primary.lever_arm_m, velocity=aid.gnss_velocity,
                  correlated=filter_options.gnss_error,
                  white_factor=epoch_factors(gnss, factors.get(f"{primary.name} position", {})),
                  velocity_factor=epoch_factors(gnss, factors.get(f"{primary.name} velocity", {})))
    meas.add_zero_velocity(imu.time, static_windows, sd_mps=aid.zero_velocity_sd_mps)
    if aid.zero_rate:
        meas.add_zero_rate(imu, static_windows, noise.gyro.noise_density)
    if baseline is not None:
        baseline.add_to(meas, "twin-antenna baseline", window if aid.twin_antenna == "alignment" else None)
    nonholonomic, odometer = aid.nonholonomic, aid.odometer
    if odometer is not None:
        nhc_sd = None if nonholonomic is None else nonholonomic.sd_mps
        if nonholonomic is not None and not np.allclose(nonholonomic.lever_arm_m, odometer.lever_arm_m):
            nhc_sd = None
            meas.add_nonholonomic(imu.time, nonholonomic.lever_arm_m, nonholonomic.sd_mps, nonholonomic.rate_hz,
                                  static_windows)
        meas.add_odometer(odometer.data, odometer.lever_arm_m, odometer.sd_mps, nhc_sd, odometer.min_interval_s,
                          odometer.signed)
    elif nonholonomic is not None:
        meas.add_nonholonomic(imu.time, nonholonomic.lever_arm_m, nonholonomic.sd_mps, nonholonomic.rate_hz,
                              static_windows)
    for series in aid.headings:
        meas.add_heading(series.name, series.time, series.heading, series.sd)
    for series in aid.heights:
        meas.add_height(series.name, series.time, series.height_m, series.sd_m, series.lever_arm_m)
    return meas
