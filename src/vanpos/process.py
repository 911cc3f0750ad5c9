"""``vanpos process``: a project file in, the standard products out.

Data flow: read the inputs (repairs reported) -> withhold GNSS in the evaluation outages -> find
the stops -> align, filter forward, smooth (:func:`vanpos.filter.integration.integrate`) -> write
``forward.csv``, ``smoothed.csv``, ``smoothed.sbet`` + ``smoothed_smrmsg.out``, ``track.kml``,
``track.geojson``, ``log.json``, ``report.html`` (each atomically) -> score the outages against the
withheld fixes.
"""

import sys
import time as _time
from dataclasses import replace
from pathlib import Path

import numpy as np

from vanpos import numba_cache
from vanpos.containers import GnssSolution, ImuData
from vanpos.errors import VanposInputError
from vanpos.evaluation import horizontal_errors, in_windows, outage_score, parse_outages, seconds_of_week, \
    withhold
from vanpos.filter.layout import BLOCK, estimate_slice
from vanpos.filter.integrity import doubtful_periods, gyro_scale_against_course, verdict
from vanpos.filter.measurements import FORCED
from vanpos.filter.noise import GnssErrorModel
from vanpos.filter.options import FilterOptions
from vanpos.filter.stops import detect_stops
from vanpos.io.table import Repairs
from vanpos.order_statistics import percentile
from vanpos.project import Project, load_project
from vanpos.runlog import DoubtfulPeriod, OffsetEstimate, RunLog, Score, TimeOffset
from vanpos.timescale import week_tow


def read_imu(project: Project, repairs: Repairs, clock=None) -> ImuData:
    """The project's IMU file in whichever format it declares, its given time offset applied."""
    imu_in = project.imu
    if imu_in.format == "table":
        from vanpos.io.imu_csv import read_imu_table

        imu = read_imu_table(imu_in.file, imu_in.table, repairs, clock)
    elif imu_in.format == "kfgins":
        from vanpos.io.kfgins import read_kfgins_imu

        imu = read_kfgins_imu(imu_in.file, imu_in.gps_week, repairs)
    else:
        from vanpos.io.imu_csv import read_imu_csv

        imu = read_imu_csv(imu_in.file)
    if imu_in.time_offset_s:
        imu = ImuData(imu.time - imu_in.time_offset_s, imu.dtheta_b, imu.dv_b)
    check_imu(imu, imu_in.file)
    return imu


MIN_IMU_SPAN_S = 10.0
"""Shortest IMU record a run is made of."""
MAX_RATE = 100.0
"""[rad/s] a sample beyond this (10 times the fastest vehicle's) is not a measurement."""
MAX_SPECIFIC_FORCE = 50.0 * 9.80665
"""[m/s^2] a sample beyond 50 g is not a car's."""


def check_imu(imu: ImuData, path):
    """An IMU record too short to process, or a sample no vehicle's IMU measures, is an error naming the file
    and the sample's time."""
    span = float(imu.time[-1] - imu.time[0]) if len(imu) else 0.0
    if len(imu) < 10 or span < MIN_IMU_SPAN_S:
        raise VanposInputError(f"the IMU record holds {len(imu)} samples over {span:.2f} s: too short to align and "
                               f"filter (at least {MIN_IMU_SPAN_S:.0f} s)", path, field="imu.file")
    rate = np.linalg.norm(imu.omega_ib_b, axis=1)
    force = np.linalg.norm(imu.f_b, axis=1)
    bad = np.flatnonzero((rate > MAX_RATE) | (force > MAX_SPECIFIC_FORCE) | ~np.isfinite(rate + force))
    if bad.size:
        k = int(bad[0])
        raise VanposInputError(f"sample {k + 1} (week second {seconds_of_week(imu.time[k]):.3f}) reads "
                               f"{rate[k]:.3g} rad/s and {force[k]:.3g} m/s^2: beyond any vehicle's IMU "
                               f"({MAX_RATE:.0f} rad/s, 50 g); a corrupt row or a wrong unit", path, field="imu.file")


def read_gnss(gnss_in, repairs: Repairs):
    """(GnssSolution, headings (time, value) or None) of one antenna, filtered by quality."""
    headings = None
    if gnss_in.format == "rtklib":
        from vanpos.io.rtklib_pos import read_pos

        sol = read_pos(gnss_in.file)
    elif gnss_in.format == "kfgins":
        from vanpos.io.kfgins import read_kfgins_gnss

        sol = read_kfgins_gnss(gnss_in.file, gnss_in.gps_week, repairs)
    elif gnss_in.format == "table":
        from vanpos.io.gnss_table import read_gnss_table

        sol = read_gnss_table(gnss_in.file, gnss_in.table, repairs)
    else:
        from vanpos.io.nmea import read_nmea

        log = read_nmea(gnss_in.file, gnss_in.date, repairs)
        sol = log.solution
        if len(log.heading_time):
            headings = (log.heading_time, log.heading)
    keep = np.isin(sol.quality, gnss_in.accept_quality)
    if not np.any(keep):
        raise VanposInputError(f"no epoch with an accepted quality flag {list(gnss_in.accept_quality)}",
                               gnss_in.file, field="accept_quality")
    scale2 = gnss_in.sd_scale ** 2
    sol = GnssSolution(sol.time[keep], sol.lla[keep], sol.cov_ned[keep] * scale2,
                       None if sol.v_n is None else sol.v_n[keep],
                       None if sol.cov_v_ned is None else sol.cov_v_ned[keep] * scale2,
                       sol.quality[keep], sol.n_sat[keep], sol.sigma_source, sol.device_clock)
    return sol, headings


def read_inputs(project: Project):
    """(GNSS solutions, heading series, device clock, IMU, odometer, repairs) of ``project``: everything its
    files hold, read and checked (:class:`vanpos.errors.VanposInputError` for a user mistake)."""
    repairs = Repairs()
    gnss_all, headings_all = [], []
    for g in project.gnss:
        sol, hdt = read_gnss(g, repairs)
        gnss_all.append(sol)
        headings_all.append(hdt)
    # a device clock fitted on a GNSS table that stamps its rows with it maps the IMU's and odometer's
    clock = next((s.device_clock for s in gnss_all if s.device_clock is not None), None)
    imu = read_imu(project, repairs, clock)
    if project.output.rate_hz is not None and project.output.rate_hz > imu.rate_hz * 1.01:
        raise VanposInputError(f"expected at most the IMU rate ({imu.rate_hz:.1f} Hz), got {project.output.rate_hz:g}",
                               project.path, field="output.rate_hz")
    odometer = None
    if project.odometer is not None and project.odometer.table is not None:
        from vanpos.io.odometer_table import read_odometer_table

        odometer = read_odometer_table(project.odometer.file, project.odometer.table, repairs, clock)
    elif project.odometer is not None:
        from vanpos.io.odometer_csv import read_odometer_csv

        odometer = read_odometer_csv(project.odometer.file)
    return gnss_all, headings_all, clock, imu, odometer, repairs


def return_freed_memory():
    """glibc: arrays of 256 KiB or more in their own mappings, given back to the system when freed. By default
    glibc raises that threshold as large arrays come and go, and a long run's freed blocks then stay in the
    process (a third more resident memory on a 2 h mission). A short run keeps its freed memory instead
    (:func:`keep_freed_memory`)."""
    _mallopt(256 * 1024, 128 * 1024)


def keep_freed_memory():
    """glibc: a short run's arrays below 32 MiB taken from the heap, and its freed memory kept there for the next
    ones (never trimmed), instead of mapped afresh and each page faulted in again: a page fault cost 3-4.4 us on
    the 2-core virtual machine this was measured on, and the real drive's run made 94-131 thousand of them with
    glibc's defaults, ~79 thousand with these. Its resident memory grows by what its heap held at its peak (the
    drive's: ~215 -> ~270 MiB). A long run returns to :func:`return_freed_memory` once it knows its length.
    32 MiB is the largest mmap threshold glibc takes on a 64-bit machine (its DEFAULT_MMAP_THRESHOLD_MAX); the
    trim threshold, 1 GiB, is "never" for such a run."""
    _mallopt(32 * 2**20, 2**30)


def _mallopt(mmap_threshold, trim_threshold):
    import ctypes
    import sys

    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None)
            libc.mallopt(-3, mmap_threshold)  # M_MMAP_THRESHOLD, fixed
            libc.mallopt(-1, trim_threshold)  # M_TRIM_THRESHOLD
        except (OSError, AttributeError):
            pass


READ_BESIDE_BYTES = 64 * 2**20
"""Inputs of at most this many bytes together are read in a forked process while this one starts numba
(~0.3-0.6 s: its import, its registries, the compiled loops' caches). Beyond, the reading takes many times
that, and handing its arrays over (a pickle through a pipe) would hold them twice."""


def _input_bytes(project: Project):
    """The size of every file ``project`` reads, together."""
    return sum(Path(f).stat().st_size for f in project_inputs(project) if Path(f).is_file())


def _read_beside(outputs, project: Project, fork=True):
    """A function giving :func:`read_inputs` of ``project``, read meanwhile in a forked process (:func:`_forked`)
    where that helps (``fork``: small inputs, see :data:`READ_BESIDE_BYTES`; and numba to start here, not where
    the ahead-of-time module serves the filter, :mod:`vanpos.aot`, whose start takes milliseconds), else read
    here and now. Only a complete reading comes back from the fork: where it failed (a user mistake, or the
    process died) the inputs are read again here, so each error is raised, and worded, as it always is."""
    fork = fork and not numba_cache.ahead_of_time("vanpos.filter.kernel.run_forward")
    wait = _forked(outputs, read_inputs, project) if fork else None
    if wait is None:
        inputs = read_inputs(project)
        return lambda: inputs

    def read():
        ok, inputs = wait()
        return inputs if ok else read_inputs(project)

    return read


def _start_compiled():
    """numba's one-time start (its registries and the BLAS it looks for, ~0.3 s) by a first call of a small
    compiled function, so that it runs while a forked process reads the inputs (:func:`_read_beside`); where
    the ahead-of-time module serves it, that module's loading (milliseconds)."""
    from vanpos.filter.kalman import pack_symmetric

    pack_symmetric(np.eye(1), np.empty(1))


def _week_seconds(entries):
    """The forward filter's rejected / forced entries with their time as GPS seconds of week (``tow_s``), as
    every time in the run log is."""
    return [{"tow_s": float(seconds_of_week(e["time"])), **{k: v for k, v in e.items() if k != "time"}}
            for e in entries]


def _span(t):
    week, tow = week_tow(np.array([t[0], t[-1]]))
    return {"gps_week": int(week[0]), "start_tow_s": float(tow[0]), "end_tow_s": float(tow[1]),
            "duration_s": float(t[-1] - t[0])}


def _innovation_statistics(forward):
    out = {}
    for name in forward.measurements.sources:
        _, innov, nis = forward.innovations(name)
        if not len(nis):
            continue
        out[name] = {"rms_per_row": [None if np.all(np.isnan(innov[:, r])) else float(np.sqrt(np.nanmean(innov[:, r] ** 2)))
                                     for r in range(innov.shape[1])],
                     "nis_per_dof_percentiles_50_90_99": percentile(nis, [50, 90, 99]).tolist()}
    return out


def _sensor_summary(traj):
    """Every block's estimate at the last epoch under its report key: the sensor blocks in datasheet
    units (``gyro_bias_deg_per_h``), the others in SI; the time offset has its own entry."""
    out = {}
    for block, series in traj.estimates.items():
        if block in ("dt", "dtr"):
            continue
        b = BLOCK[block]
        value, sd = series.last
        out[b.datasheet_key], out["sd_" + b.datasheet_key] = b.to_datasheet(value).tolist(), b.to_datasheet(sd).tolist()
    return out


def body_motion(traj, imu: ImuData, rows):
    """Body acceleration (specific force with gravity removed) and compensated rate at the trajectory's
    samples, from the IMU rows ``rows`` (one per sample) and the smoothed sensor errors."""
    from vanpos.earth import gravity

    dt = imu.time[rows] - imu.time[np.maximum(rows - 1, 0)]
    dt[rows == 0] = imu.time[1] - imu.time[0]
    rate = imu.dtheta_b[rows] / dt[:, None]
    force = imu.dv_b[rows] / dt[:, None]
    sensor = traj.extra.get("sensor")
    if sensor is not None:
        rate -= sensor[:, estimate_slice("bg")]
        force -= sensor[:, estimate_slice("ba")]
    # C_bn g_n with g_n = (0, 0, g): g times the last row of C_nb = Rz(heading) Ry(pitch) Rx(roll)
    roll, pitch = traj.rph[:, 0], traj.rph[:, 1]
    down = np.column_stack([-np.sin(pitch), np.sin(roll) * np.cos(pitch), np.cos(roll) * np.cos(pitch)])
    accel = force + down * gravity(traj.lla[:, 0], traj.lla[:, 2])[:, None]
    return accel, rate


def _time_offset_log(project, forward, fwd_source, smoothed_source, imu) -> TimeOffset:
    """The IMU time offset (given + estimated) at the start of the run, its drift, with sigmas."""
    given = project.imu.time_offset_s
    out = TimeOffset(given, float(seconds_of_week(imu.time[forward.start:forward.start + 1])[0]))
    for label, traj in (("forward_final", fwd_source), ("smoothed", smoothed_source)):
        if traj is None:
            continue
        row = -1 if label == "forward_final" else 0  # smoothed: constants, the same at every epoch
        offset = traj.estimates["dt"]
        est = OffsetEstimate(given + float(offset.value[row, 0]), float(offset.sd[row, 0]))
        if "dtr" in traj.estimates:
            drift = float(traj.estimates["dtr"].value[row, 0])
            est.drift_ppm, est.drift_sd_ppm = drift * 1e6, float(traj.estimates["dtr"].sd[row, 0]) * 1e6
            est.at_end_s = est.offset_s + drift * float(imu.time[-1] - imu.time[forward.start])
        setattr(out, label, est)
    return out


def check_gyro_unit(project: Project, imu: ImuData, gnss: GnssSolution):
    """A gyro whose turns disagree with the GNSS course by a factor (a unit mistake: 57.3 for rad/s read
    as deg/s) or in sign (a mirrored axis) is an error naming the key to fix."""
    found = gyro_scale_against_course(imu, gnss)
    if found is None:
        return
    scale, corr, total = found
    key = "imu.gyro_unit" if project.imu.format == "table" else "imu.file"
    if corr > 0.7 and not 0.5 < scale < 2.0:
        hint = ""
        if abs(scale / np.degrees(1.0) - 1.0) < 0.3:
            hint = " (rad/s declared as deg/s?)"
        elif abs(scale * np.degrees(1.0) - 1.0) < 0.3:
            hint = " (deg/s declared as rad/s?)"
        columns = ""
        if project.imu.format == "table":
            cols = project.imu.table.columns
            columns = f"; the gyro columns {', '.join(repr(cols[k]) for k in ('gx', 'gy', 'gz'))} are read as " \
                      f"{project.imu.table.gyro_unit!r}"
        raise VanposInputError(f"the GNSS course turns {scale:.3g} times as far as the gyro integrates over "
                               f"{np.degrees(total):.0f} deg of turns while driving{hint}{columns}",
                               project.imu.file, field=key)
    if corr < -0.7:
        raise VanposInputError(f"the gyro turns the opposite way to the GNSS course (scale {scale:.2f} over "
                               f"{np.degrees(total):.0f} deg of turns): a mirrored axis? check the columns and "
                               "sensor_to_body_rph_deg", project.imu.file,
                               field="imu.sensor_to_body_rph_deg" if project.imu.format == "table" else key)


def integration_options(project: Project, headings=(), odometer=None):
    """The run's :class:`vanpos.filter.integration.IntegrationOptions` from the project file, in SI: built
    once, here.

    ``headings``: the heading series read from the GNSS files (:class:`vanpos.filter.integration.HeadingSeries`);
    ``odometer``: the odometer's data (:class:`vanpos.containers.OdometerData`) where the project has one.
    """
    from vanpos.filter.integration import AidingOptions, IntegrationOptions, NonholonomicAid, OdometerAid

    f, ai, imu = project.filter, project.aiding, project.imu
    if f.gnss_error_sd_m:
        gnss_error = GnssErrorModel(f.gnss_error_sd_m, f.gnss_error_tau_s)
    else:
        gnss_error = "auto" if f.gnss_error == "auto" else None
    filter_options = FilterOptions(
        layout=f.layout, gnss_error=gnss_error,
        misalignment=f.misalignment,
        time_offset_sd_s=imu.time_offset_sd_s if imu.estimate_time_offset else None,
        time_drift_sd=imu.time_drift_sd_ppm * 1e-6 if imu.estimate_time_drift else None,
        lever_arm_sd_m=f.lever_arm_sd_m if f.lever_arm_sd_m > 0 else None,
        vehicle_misalignment_sd=np.radians(ai.vehicle_misalignment_sd_deg)
        if ai.vehicle_misalignment_sd_deg > 0 and (ai.nonholonomic or odometer is not None) else None,
        gate_probability=f.gate_probability, max_interval_s=f.max_interval_s, max_rejections=f.max_rejections)
    odo = None
    if odometer is not None:
        o = project.odometer
        odo = OdometerAid(odometer, o.lever_arm_m, o.sd_mps, o.scale_sd, o.min_interval_s, o.signed)
    aiding = AidingOptions(
        gnss_velocity=project.gnss[0].velocity, zero_velocity_sd_mps=ai.zero_velocity_sd_mps, zero_rate=ai.zero_rate,
        twin_antenna=ai.twin_antenna, heading=None if ai.heading_deg is None else np.radians(ai.heading_deg),
        heading_sd=None if ai.heading_sd_deg is None else np.radians(ai.heading_sd_deg),
        headings=tuple(headings),
        nonholonomic=NonholonomicAid(ai.nonholonomic_lever_arm_m, ai.nonholonomic_sd_mps) if ai.nonholonomic else None,
        odometer=odo, adapt_gnss=f.adapt_gnss)
    return IntegrationOptions(filter_options, aiding, smoother=f.smoother)


def run_project(project: Project, out_dir=None, outages=None, progress=print, fork_writers=True):
    """Process ``project`` (a :class:`vanpos.project.Project`) into ``out_dir`` (default: the project's
    output folder), withholding GNSS in the ``outages`` (start, end) windows [GPS s of week] besides
    the project's own; returns the :class:`~vanpos.runlog.RunLog` (also written as ``log.json``).
    ``fork_writers``: write the report and the forward CSV in forked processes beside this one (False: one
    after the other here — what a batch worker does when the drives already keep every core busy)."""
    out = Path(out_dir) if out_dir is not None else project.output.dir
    from vanpos.io.outputset import OutputSet

    with OutputSet(out, field="--out" if out_dir is not None else "output.dir") as outputs:  # checked (and staged) before any work: see vanpos.io.outputset
        return _run(project, outputs, outages, progress, fork_writers)


def _run(project: Project, outputs, outages, progress, fork_writers=True):
    wall = _time.perf_counter()
    out = outputs.target
    from vanpos.io.outputset import input_checksums

    progress(f"1/6 reading {project.imu.file.name} and {len(project.gnss)} GNSS file(s)")
    small = _input_bytes(project) <= READ_BESIDE_BYTES
    if small:  # a short run, most likely (a long one says so once read)
        keep_freed_memory()
    inputs = _read_beside(outputs, project, small and fork_writers)  # while numba starts here
    checksums = input_checksums(project_inputs(project))
    from vanpos.filter.integration import PARKED_START_S, Antenna, HeadingSeries, integrate
    from vanpos.filter.forward import ForwardSource, WholeSource, bracketing

    _start_compiled()
    gnss_all, headings_all, clock, imu, odometer, repairs = inputs()
    if len(imu) > WHOLE_SAMPLES:
        return_freed_memory()
    if clock is not None:
        progress(f"    device clock from the GNSS rows: drift {clock.drift * 1e6:.1f} ppm, residual "
                 f"{clock.residual_rms_s * 1e3:.2f} ms RMS over {clock.pairs} pairs")
    for message in repairs.messages():
        progress(f"    repaired: {message}")
    windows = list(project.outages) + (parse_outages(path=project.outage_file) if project.outage_file else [])
    windows = sorted(windows + list(outages or []))
    gnss_used = [withhold(s, windows) for s in gnss_all] if windows else gnss_all
    if windows and len(gnss_used[0]) == 0:
        raise VanposInputError(f"the {len(windows)} outage window(s) withhold every epoch of the primary GNSS "
                               f"({len(gnss_all[0])} epochs, week seconds {seconds_of_week(gnss_all[0].time[0]):.1f}.."
                               f"{seconds_of_week(gnss_all[0].time[-1]):.1f}): nothing would aid the filter",
                               project.path, field="evaluation.outages")
    t_read = _time.perf_counter() - wall

    progress("2/6 finding stops" + (f"; GNSS withheld in {len(windows)} outage window(s)" if windows else ""))
    primary = gnss_used[0]
    ai = project.aiding
    if ai.zero_velocity == "auto":
        stops = detect_stops(primary, imu)
    elif ai.zero_velocity == "windows":
        week0 = week_tow(imu.time[0])[0]
        stops = [(week0 * 604800.0 + a, week0 * 604800.0 + b) for a, b in ai.zero_velocity_windows]
    else:
        stops = []
    stops = [w for w in stops if w[1] > imu.time[0] and w[0] < imu.time[-1]]
    antennas = [Antenna(g.name, s, np.asarray(g.lever_arm_m)) for g, s in zip(project.gnss, gnss_used)]
    headings = []
    for g, hdt in zip(project.gnss, headings_all):
        if g.heading and hdt is not None:
            keep = ~in_windows(seconds_of_week(hdt[0]), windows)
            headings.append(HeadingSeries(f"{g.name} heading", hdt[0][keep],
                                          hdt[1][keep] - np.radians(g.heading_offset_deg), np.radians(g.heading_sd_deg)))
    options = replace(integration_options(project, headings, odometer), spare_core=fork_writers)
    check_gyro_unit(project, imu, primary)
    parked = bool(stops) and stops[0][0] <= imu.time[0] + PARKED_START_S
    how = f"aligning in {stops[0][1] - stops[0][0]:.0f} s parked" if parked else "starting while moving"
    progress(f"3/6 {how}, filtering {len(imu)} IMU samples ({imu.time[-1] - imu.time[0]:.0f} s) and smoothing")
    t0 = _time.perf_counter()
    result = integrate(imu, antennas, stops, project.imu.noise_model(imu.rate_hz), options)
    t_filter = _time.perf_counter() - t0
    forward = result.forward
    imu = forward.imu  # with any gap bridged
    # the trajectories are made from the filter's records for the samples each use asks (a long run's
    # are never whole in memory): the scores at the reference epochs, the writers block by block
    fwd_source = ForwardSource(forward)
    whole = len(fwd_source) <= WHOLE_SAMPLES  # a short run
    # made whole once where processes share it (the report's forked writer; or one process writing everything)
    shared = project.output.report or not fork_writers
    if whole and shared:
        fwd_source = WholeSource(fwd_source)  # else its one user, the forked forward CSV, makes it there
    # the outputs are independent: the report (slowest) and the forward CSV are written in forked processes
    # beside this one's final trajectory files. A short run forks the forward CSV's writer already here, to run
    # beside the final smoother: its start (the fork, its first block) is then off the run's tail. A long run
    # forks it later, with the report's: there it pairs with the smoothed files' writing, which takes as long,
    # and its memory does not add to the smoother's (8 h: 1635 MiB, 1740 MiB forked early, no faster).
    stage = outputs.staging
    forward_csv = None
    if project.output.forward_csv and whole:
        forward_csv = _in_background(outputs, fork_writers, write_forward_csv, stage, fwd_source,
                                     project.output.rate_hz)
    t0 = _time.perf_counter()
    smoothed_source = result.smoothing
    t_filter += _time.perf_counter() - t0
    if whole and shared and smoothed_source is not None:  # else made block by block for the files
        smoothed_source = WholeSource(smoothed_source)  # (write_products: the CSV formats one as the next is made)
    final = smoothed_source if smoothed_source is not None else fwd_source
    doubts = doubtful_periods(result, options.filter, project.imu.noise_model(imu.rate_hz))
    if doubts:
        progress(f"    {len(doubts)} doubtful period(s), {sum(d.severe for d in doubts)} severe (listed at the end "
                 "and in log.json)")

    log = RunLog(
        project.name, str(project.path), __import__("vanpos").__version__,
        inputs={"imu": {"file": str(project.imu.file), "samples": len(imu), "rate_hz": imu.rate_hz, **_span(imu.time)},
                "gnss": [{"name": g.name, "file": str(g.file), "epochs": len(s), "withheld": len(s) - len(u),
                          **_span(s.time)} for g, s, u in zip(project.gnss, gnss_all, gnss_used)],
                "odometer": None if odometer is None else {"file": str(project.odometer.file),
                                                            "samples": len(odometer)},
                "repairs": repairs.items,
                "device_clock": None if clock is None else clock.as_dict(),
                "sha256": checksums()},
        outages=[{"start_tow_s": a, "end_tow_s": b} for a, b in windows],
        stops=[dict(zip(("start_tow_s", "end_tow_s"), seconds_of_week(np.array(w)).tolist())) for w in stops],
        state=forward.layout.description,
        alignment=result.alignment.as_dict() | {"relinearised_deg": result.relinearised_deg},
        measurements=forward.measurement_summary(), innovations=_innovation_statistics(forward),
        rejected=_week_seconds(forward.rejected()[:500]), forced=_week_seconds(forward.rejected(FORCED)[:500]),
        sensor_errors_forward_end=_sensor_summary(fwd_source),
        sensor_errors_smoothed_end=None if smoothed_source is None else _sensor_summary(smoothed_source),
        doubtful=[DoubtfulPeriod(d.kind, float(seconds_of_week(d.start)), float(seconds_of_week(d.end)), d.message,
                                 d.source, d.severe) for d in doubts])
    log.trustworthy, log.reasons = verdict(doubts, log.measurements)
    log.gnss_model = {"correlated_sd_ned_m": None if result.gnss_error is None else list(result.gnss_error.sd_ned),
                      "correlation_time_s": None if result.gnss_error is None else result.gnss_error.tau,
                      "variance_factors": {name: {str(q): f for q, f in per.items()}
                                           for name, per in result.gnss_scale.items()}}
    if forward.layout.has("dt"):
        log.time_offset = _time_offset_log(project, forward, fwd_source, smoothed_source, imu)
    lever = np.asarray(project.gnss[0].lever_arm_m, dtype=float)
    if forward.layout.has("lever"):
        lever = lever + final.estimates["lever"].last[0]
    ref = gnss_all[0]
    from vanpos.evaluation import reference_qualities

    log.evaluation.reference = {"antenna": project.gnss[0].name, "quality_flags": list(reference_qualities(ref)),
                                "lever_arm_m": lever.tolist()}
    for label, source in (("forward", fwd_source), ("smoothed", smoothed_source)):
        if source is None:
            continue
        traj = source.samples(bracketing(source.times, ref.time))  # the samples the interpolation uses
        score = Score(**outage_score(traj, ref, lever, windows)) if windows else Score()
        t_e, err = horizontal_errors(traj, ref, lever)
        kept = ~in_windows(seconds_of_week(t_e), windows)
        if np.any(kept):
            score.rms_not_withheld_m = float(np.sqrt(np.mean(err[kept] ** 2)))
        setattr(log.evaluation, label, score)

    progress(f"4/6 writing trajectories{' and the report' if project.output.report else ''} into {out}/")
    t0 = _time.perf_counter()
    waits = []
    if project.output.report:
        from vanpos.report.process_report import write_report

        waits.append(_in_background(outputs, fork_writers, _report, write_report, stage, log, ref, gnss_used[0], fwd_source,
                                    smoothed_source, forward, windows, project))
    if project.output.forward_csv:
        waits.append(forward_csv or _in_background(outputs, fork_writers, write_forward_csv, stage, fwd_source,
                                                   project.output.rate_hz))
    written = write_products(project, stage, imu, forward, final, smoothed_source is not None)
    progress("5/6 waiting for the plots" if project.output.report else "5/6 waiting for the forward CSV")
    for wait in waits[::-1]:
        written = wait() + written
    log.outputs, log.outputs_dir = outputs.entries(written), str(out)
    t_write = _time.perf_counter() - t0
    log.wall_time_s = {"read": t_read, "filter_and_smoother": t_filter, "write": t_write,
                       "total": _time.perf_counter() - wall}
    log.compiled = numba_cache.served()
    log.write(outputs.path("log.json"))
    outputs.commit()
    progress(f"6/6 done in {_time.perf_counter() - wall:.1f} s")
    return log


def project_inputs(project: Project):
    """Every file a run of ``project`` reads: the project file itself, the IMU (and its time tag), the GNSS
    files, the odometer and the outage file."""
    files = [project.path, project.imu.file, *(g.file for g in project.gnss)]
    if project.imu.table is not None:
        files.append(project.imu.table.time_tag)
    if project.odometer is not None:
        files.append(project.odometer.file)
    files.append(project.outage_file)
    return [f for f in files if f is not None]


def _die_with_parent(parent):
    """Linux: this process is killed when its parent (pid ``parent``) dies, even by SIGKILL: no writer
    outlives its run."""
    import ctypes
    import os
    import signal
    import sys

    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before that took hold
        os._exit(1)


class ForkedProcess:
    """A process :func:`_forked` started (``os.fork``), with what :class:`vanpos.io.outputset.OutputSet` uses to
    stop it (``is_alive``, ``kill``, ``join``, as a ``multiprocessing.Process`` has them) and its exit code."""

    def __init__(self, pid):
        self.pid = pid
        self.exitcode = None

    def _reap(self, block):
        import os

        if self.exitcode is None:
            try:
                pid, status = os.waitpid(self.pid, 0 if block else os.WNOHANG)
            except ChildProcessError:  # reaped already (by whoever waited for every child)
                self.exitcode = -1
                return
            if pid:
                self.exitcode = os.waitstatus_to_exitcode(status)

    def is_alive(self):
        """Whether it runs still (reaped once it has ended)."""
        self._reap(False)
        return self.exitcode is None

    def kill(self):
        """SIGKILL it (nothing where it has ended)."""
        import os
        import signal

        if self.is_alive():
            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    def join(self, timeout=None):
        """Wait until it has ended, or ``timeout`` seconds."""
        deadline = None if timeout is None else _time.monotonic() + timeout
        while self.is_alive():
            if deadline is None:
                self._reap(True)
            elif _time.monotonic() >= deadline:
                return
            else:
                _time.sleep(0.005)


def _forked(outputs, job, *args):
    """Start ``job(*args)`` in a forked process while the caller goes on; returns a function that waits and
    gives (True, its value) or (False, why it failed: the ``OSError`` it raised, else words), or None where no
    process can be forked (the system has no fork, or this process is a daemonic ``multiprocessing`` one: a Dask
    worker's may not have children). The process is adopted by ``outputs`` (:class:`vanpos.io.outputset.OutputSet`:
    stopped if the run is abandoned) and dies with its parent. ``os.fork`` and a pipe carrying the pickled value,
    not ``multiprocessing``, whose import and start (its context, pipes, reduction and sockets: 23-27 ms here) the
    run would wait for."""
    import os
    import pickle

    mp = sys.modules.get("multiprocessing")
    if not hasattr(os, "fork") or (mp is not None and mp.current_process().daemon):
        return None
    read_end, write_end = os.pipe()
    parent = os.getpid()
    sys.stdout.flush()  # what is buffered here is written once, by this process
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # the child: runs the job, hands its value over and exits, never returning
        code = 1
        try:
            os.close(read_end)
            _die_with_parent(parent)
            try:
                result = ("ok", job(*args))
            except OSError as exc:  # itself (a full disk, an unwritable file): the parent raises it, naming the file
                result = ("error", exc)
            except BaseException as exc:  # noqa: BLE001 - everything goes back to the parent
                result = ("error", f"{type(exc).__name__}: {exc}")
            try:
                data = pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL)
            except BaseException as exc:  # noqa: BLE001 - a value that does not pickle
                data = pickle.dumps(("error", f"the result could not be handed over: {type(exc).__name__}: {exc}"))
            with os.fdopen(write_end, "wb") as pipe:
                pipe.write(data)
            code = 0
        except BaseException:  # noqa: BLE001 - the parent gone: nobody to tell
            pass
        finally:
            try:
                sys.stdout.flush()
                sys.stderr.flush()
            finally:
                os._exit(code)
    os.close(write_end)  # the child's copy stays open: if it dies, the read sees the end of the pipe
    proc = ForkedProcess(pid)
    outputs.adopt(proc)

    def wait():
        try:
            with os.fdopen(read_end, "rb") as pipe:
                data = pipe.read()
            status, value = pickle.loads(data)
        except Exception:  # noqa: BLE001 - nothing, or a part, came: the process died
            status, value = "error", None
        proc.join()
        if status == "error" and value is None:
            value = f"the process ended with code {proc.exitcode}"
        return status == "ok", value

    return wait


def _in_background(outputs, fork, job, *args):
    """Run ``job(*args)`` (which returns file names) in a forked process while the caller goes on
    (:func:`_forked`); returns a function that waits and gives the names, raising if the job failed. Without
    ``fork``, or where no process can be forked, the job runs here and now."""
    wait = _forked(outputs, job, *args) if fork else None
    if wait is None:
        names = job(*args)
        return lambda: names

    def written():
        ok, value = wait()
        if not ok:
            if isinstance(value, OSError):  # as the job here would have raised it: the CLI names the file
                raise value
            raise RuntimeError(f"writing {job.__name__} failed: {value}")
        return value

    return written


def write_block_samples(n):
    """Samples per block a trajectory of ``n`` samples is made in for its files: at least
    :data:`WRITE_BLOCKS` blocks (the CSV's thread formats one while the next is made and written), at most
    :data:`vanpos.filter.forward.BLOCK_SAMPLES`, and not below 4096 (so that a block's fixed cost stays small)."""
    from vanpos.filter.forward import BLOCK_SAMPLES

    return min(BLOCK_SAMPLES, max(4096, -(-n // WRITE_BLOCKS)))


WRITE_BLOCKS = 8
"""Blocks a short run's final trajectory is made in for its files, at least (:func:`write_block_samples`)."""
WHOLE_SAMPLES = 250_000
"""Runs of at most this many IMU samples (20 min at 200 Hz) make a trajectory whole once where processes share
it (the report's writer, or a batch worker writing everything) and fork the forward CSV's writer before the final
smoother; longer ones make their trajectories block by block for each use."""
REPORT_SAMPLES = 60_000
"""Most samples of a trajectory the report plots (a longer one is thinned to every k-th sample)."""


def report_samples(n):
    """Indices of the samples the report plots of a trajectory of ``n``: all, or every k-th and the last."""
    step = max(1, -(-n // REPORT_SAMPLES))
    return np.union1d(np.arange(0, n, step), [n - 1])


def _with_estimates(source, index):
    traj = source.samples(index)
    traj.estimates = source.estimates
    return traj


def _report(write_report, out, log, ref, used, fwd, smoothed, forward, windows, project):
    """The report, its trajectories made here (in the writer process) at :func:`report_samples`."""
    index = report_samples(len(fwd))
    return write_report(out, log, ref, used, _with_estimates(fwd, index),
                        None if smoothed is None else _with_estimates(smoothed, index), forward, windows,
                        gate_probability=project.filter.gate_probability, png=project.output.png)


def write_forward_csv(out: Path, source, rate_hz=None):
    """``forward.csv`` in ``out`` from the forward trajectory ``source``, block by block, at ``rate_hz``
    (None: every sample); returns the file names written."""
    from vanpos.containers import sample_ticks
    from vanpos.filter.forward import blocks
    from vanpos.io.trajectory_csv import TrajectoryCsvWriter

    with TrajectoryCsvWriter(out / "forward.csv") as writer:
        for block in blocks(source, index=sample_ticks(source.times, rate_hz)):
            writer.write(block)
    return ["forward.csv"]


def write_products(project: Project, out: Path, imu, forward, final, is_smoothed):
    """The final trajectory's files from its source ``final``, block by block (one pass for the CSV, the SBET
    and smrmsg, the KF-GINS nav): ``smoothed.csv``, the SBET and smrmsg, the tracks."""
    from concurrent.futures import ThreadPoolExecutor
    from contextlib import ExitStack

    from vanpos.containers import sample_ticks
    from vanpos.filter.forward import WholeSource, blocks
    from vanpos.io.kfgins import NavWriter
    from vanpos.io.sbet import SbetWriter, SmrmsgWriter
    from vanpos.io.track import thin_index, write_geojson, write_kml
    from vanpos.io.trajectory_csv import TrajectoryCsvWriter, TrajectoryParquetWriter

    o = project.output
    written = []
    stem = "smoothed" if is_smoothed else "forward"
    index = sample_ticks(final.times, o.rate_hz)  # the trajectory files' samples; the tracks pick their own
    with ExitStack() as files:
        csv = files.enter_context(TrajectoryCsvWriter(out / "smoothed.csv")) if o.smoothed_csv and is_smoothed else None
        sbet = files.enter_context(SbetWriter(out / f"{stem}.sbet")) if o.sbet else None
        smrmsg = files.enter_context(SmrmsgWriter(out / f"{stem}_smrmsg.out")) if o.sbet else None
        nav = files.enter_context(NavWriter(out / f"{stem}.nav")) if o.kfgins_nav else None
        parquet = files.enter_context(TrajectoryParquetWriter(out / f"{stem}.parquet")) if o.parquet else None
        # the CSV's formatting (compiled, without the GIL) and writing run in a thread beside the other files'
        # blocks, one block at a time: the thread finishes each block before the next is handed to it
        pool = files.enter_context(ThreadPoolExecutor(1, thread_name_prefix="vanpos-csv")) if csv is not None else None
        pending = None
        rows = np.arange(len(final)) if index is None else index
        done = 0
        # a trajectory already whole is one block (its samples as they are); else made in blocks
        size = len(rows) if isinstance(final, WholeSource) else write_block_samples(len(rows))
        for block in blocks(final, size=max(size, 1), index=index):
            at = rows[done:done + len(block)]
            done += len(block)
            if csv is not None:
                if pending is not None:
                    pending.result()  # raises what the thread raised
                pending = pool.submit(csv.write, block)
            if sbet is not None:
                accel, rate = body_motion(block, imu, forward.start + at)
                sbet.write(block, accel, rate)
                smrmsg.write(block)
            if nav is not None:
                nav.write(block)
            if parquet is not None:
                parquet.write(block)
        if pending is not None:
            pending.result()
    written += (["smoothed.csv"] if csv is not None else []) + ([f"{stem}.sbet", f"{stem}_smrmsg.out"] if sbet else []) \
        + ([f"{stem}.nav"] if nav is not None else []) + ([f"{stem}.parquet"] if parquet is not None else [])
    if o.kml or o.geojson:
        track = final.samples(thin_index(final.times, o.track_interval_s))
        if o.kml:
            write_kml(out / "track.kml", track, project.name, 0.0)
            written.append("track.kml")
        if o.geojson:
            write_geojson(out / "track.geojson", track, project.name, 0.0)
            written.append("track.geojson")
    return written


def process_file(config, out_dir=None, outages_text=None, outage_file=None, progress=print):
    """``vanpos process CONFIG``: read the project file ``config``, withhold GNSS in the outage windows of
    ``outages_text`` (``S:E,...``, GPS seconds of week) and ``outage_file``, run it into ``out_dir``;
    returns the log (:func:`run_project`)."""
    project = load_project(config)
    outages = parse_outages(outages_text, outage_file) if (outages_text or outage_file) else []
    return run_project(project, out_dir, outages, progress)
