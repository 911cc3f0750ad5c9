"""What in a run is doubtful, and input the data contradict.

:func:`doubtful_periods` reads an integration's result and lists, in time order, every span a mapping
engineer should look at: gaps bridged in the IMU record, GNSS jumps the position was re-initialised
across, a moving start whose heading the data cannot decide (forward or reversing), a start (moving or
parked) whose attitude is too uncertain for the linearised filter, runs of rejected or
forced measurements, and estimates that left their prior by more than
:data:`PRIOR_SIGMAS` sigma (a time offset running away, a bias no datasheet allows), and re-alignments of a filter that lost its heading. :func:`verdict`
turns the list and the innovation statistics into the report's first line.

:func:`gyro_scale_against_course` checks the gyro's declared unit against the GNSS: the heading change
the gyro integrates while driving against the course change of the GNSS velocity. A gyro in rad/s
declared as deg/s turns 57 times too little; the pipeline makes that an error naming the unit's key.
"""

from dataclasses import dataclass

import numpy as np

from vanpos.containers import GnssSolution, ImuData
from vanpos.filter.layout import BLOCK, BLOCKS, SIZES
from vanpos.filter.measurements import FORCED, KIND_TABLE, POSITION, REALIGN, REJECTED, RESET
from vanpos.ins.alignment import COURSE_BASELINE_S, course_of, gnss_velocity

PRIOR_SIGMAS = 4.0
"""An estimate further than this many prior sigmas from its start is reported (a 1-in-16 000 event for
a Gaussian prior, so a warning is a finding, not noise)."""
MIN_REJECTED_RUN = 3
"""Consecutive rejections of one source that make a doubtful period."""
SEVERE_JUMP_M = 1.0
"""A GNSS jump at least this large makes the run untrustworthy until checked: one side of it is wrong by
more than a mapping tolerance (smaller ones are carried by the grown sigma). So does a position forced in
this far from the filter: the filter and the GNSS disagreed by that much at sigmas that said otherwise."""
LINEAR_START_HEADING_SD = np.radians(20.0)
"""A start's heading sigma beyond which the linearised filter that takes over is not to be trusted (the
issue's 20-180 degrees): a course from noisy position-only fixes, or a given heading with a wide sigma."""
LINEAR_START_TILT_SD = np.radians(10.0)
"""A start's roll / pitch sigma beyond which the same holds (a moving one's, in practice): levelling
against an acceleration the GNSS gives only roughly (position-only fixes: their second difference)."""
SENSOR_BLOCKS_WARN = ("bg", "ba", "sg", "sa", "mg", "ma")
"""Blocks whose excursion from the datasheet prior is a warning only: a sensor-error estimate absorbs
unmodelled errors without moving the trajectory much, a time offset, lever arm or odometer scale off its
prior moves every product."""


@dataclass
class Doubt:
    """A doubtful span [GPS s] of a run: its kind, what happened, the measurement source if any, and
    whether it makes the run untrustworthy until someone has looked (``severe``)."""

    kind: str
    start: float
    end: float
    message: str
    source: str | None = None
    severe: bool = False


def doubtful_periods(result, options, noise):
    """Every :class:`Doubt` of an :class:`vanpos.filter.integration.IntegrationResult` run with the
    :class:`~vanpos.filter.options.FilterOptions` ``options`` and the IMU ``noise`` model."""
    out = []
    alignment = result.alignment
    if alignment.sd_rph[2] > LINEAR_START_HEADING_SD or max(alignment.sd_rph[:2]) > LINEAR_START_TILT_SD:
        sd = np.degrees(alignment.sd_rph)
        out.append(Doubt("start_uncertain", alignment.time, float(result.forward.trajectory.time[-1]),
                         f"the {'moving' if alignment.moving else 'parked'} start's attitude is too uncertain for "
                         f"the linearised filter that takes over "
                         f"(sigma roll / pitch / heading {sd[0]:.0f} / {sd[1]:.0f} / {sd[2]:.0f} deg, more than "
                         f"{np.degrees(LINEAR_START_TILT_SD):.0f} / {np.degrees(LINEAR_START_HEADING_SD):.0f}): its "
                         "sigmas may be far too small after it; " + ("GNSS velocity (or a course and speed), a "
                         "parked start or aiding.heading_deg decide it" if alignment.moving else "GNSS velocity, a "
                         "second antenna or aiding.heading_deg with a tighter sigma decide it"), severe=True))
    if alignment.ambiguous:
        span = alignment.hypotheses[0]["span_s"]
        scores = ", ".join(f"{h['label']} {h['score']:.1f}" for h in alignment.hypotheses)
        out.append(Doubt("heading_ambiguous", alignment.time, alignment.time + span,
                         f"the moving start's heading is ambiguous: over {span:.0f} s the hypotheses explain the data "
                         f"alike (summed NIS: {scores}); kept '{alignment.heading_source}', the likelier a priori. "
                         f"A vehicle reversing all along would have its heading 180 deg off at a small sigma: give "
                         f"aiding.heading_deg or a signed wheel speed", severe=True))
    for g in result.imu_gaps:
        how = "turning through the GNSS course change" if g.course_bridged else "with the rates either side"
        out.append(Doubt("imu_gap", g.start, g.end, f"{g.duration_s:.2f} s gap in the IMU record ({g.missing} samples "
                         f"missing), bridged {how}; sigmas grown for it"))
    out += _measurement_runs(result.forward)
    out += _estimates_outside_priors(result, options, noise)
    return sorted(out, key=lambda d: (d.start, d.kind))


def _measurement_runs(forward):
    """Doubts from the measurements that did not simply enter: runs of rejections and what ended them. Only
    those measurements are walked (a source's used ones are skipped in bulk)."""
    m = forward.measurements
    out = []
    for s, name in enumerate(m.sources):
        idx = np.flatnonzero(m.source == s)
        status = forward.status[idx]
        notable = np.flatnonzero(np.isin(status, (REJECTED, FORCED, RESET, REALIGN)))
        p = 0
        while p < len(notable):
            k = notable[p]
            if status[k] != REJECTED:
                out.append(_event(forward, idx[k], status[k], m.time[idx[k]], name, 0))
                p += 1
                continue
            q = p  # the run of consecutive rejections notable[p..q]
            while q + 1 < len(notable) and notable[q + 1] == notable[q] + 1 and status[notable[q + 1]] == REJECTED:
                q += 1
            count, t0, t1 = q - p + 1, m.time[idx[k]], m.time[idx[notable[q]]]
            after = notable[q] + 1
            if q + 1 < len(notable) and notable[q + 1] == after:  # ended by a forced, reset or re-aligned one
                out.append(_event(forward, idx[after], status[after], t0, name, count))
                p = q + 2
                continue
            if count >= MIN_REJECTED_RUN:
                out.append(Doubt("rejected", t0, t1, f"{count} consecutive measurements rejected by the gate", name))
            p = q + 1
    return out


def _event(forward, j, status, t0, name, rejected):
    """The doubt of measurement ``j`` forced in, re-initialising or re-aligning after ``rejected`` rejections
    that began at ``t0``."""
    if status == RESET:
        return _jump(forward, j, t0, name)
    if status == REALIGN:
        return _realign(forward, j, t0, name)
    what = f"{rejected} consecutive measurements rejected by the gate, then one" if rejected else "measurement"
    m = forward.measurements
    kind = KIND_TABLE[int(m.kind[j])]
    if all(unit == "m" for unit in kind.units):  # a position or height: how far the filter was says what was lost
        size = float(np.linalg.norm(forward.innovation[m.row_start[j]:m.row_start[j + 1]]))
        if size >= SEVERE_JUMP_M:
            what_erred = "a GNSS error" if kind.code == POSITION else f"an error of '{name}'"
            return Doubt("forced", float(t0), float(m.time[j]),
                         f"{what} forced in with the covariance inflated, {size:.2f} m from the filter: the filter "
                         f"and '{name}' disagreed by more than {SEVERE_JUMP_M:g} m at sigmas that said otherwise (a "
                         f"heading lost or given wrong, a model error, or {what_erred} beyond its sigma)", name, True)
    return Doubt("forced", float(t0), float(m.time[j]), f"{what} forced in with the covariance inflated", name)


def _jump(forward, j, t0, name):
    m = forward.measurements
    r0, r1 = m.row_start[j], m.row_start[j + 1]
    size = float(np.linalg.norm(forward.innovation[r0:r1]))
    return Doubt("gnss_jump", float(t0), float(m.time[j]), f"the GNSS position jumped by {size:.2f} m and stayed: "
                 "the position was re-initialised from it (attitude untouched)", name, size >= SEVERE_JUMP_M)


def _realign(forward, j, t0, name):
    m = forward.measurements
    if int(m.kind[j]) == POSITION:
        why = ("the positions' innovations grew past the gate and the course of the fixes disagreed with the "
               "heading): re-aligned to that course")
    else:
        why = "the velocity's innovations grew past the gate): re-aligned to the GNSS course"
    return Doubt("realignment", float(t0), float(m.time[j]), f"the filter had lost its heading ({why}", name, True)


def prior_sigmas(options, noise, span_s):
    """Block name -> (start value (k,), prior sigma (k,)) of every estimated block whose prior is known:
    the sensor blocks (their turn-on sigma grown by the random walk over ``span_s``) and the optional ones."""
    out = {}
    psd = noise.continuous_psd()
    for name, sd in noise.block_sd().items():
        walk = psd[BLOCKS[name]:BLOCKS[name] + SIZES[name]] * span_s
        out[name] = (np.zeros(len(sd)), np.sqrt(sd ** 2 + walk))
    for name, (initial, sd) in options.priors().items():
        out[name] = (initial, sd)
    return out


def _estimates_outside_priors(result, options, noise):
    out = []
    final = result.final  # its times and estimates: the trajectory itself is not made
    span = float(final.times[-1] - final.times[0])
    for name, (start, sd) in prior_sigmas(options, noise, span).items():
        series = final.estimates.get(name)
        if series is None or not np.all(sd > 0):
            continue
        value = series.value
        outside = np.abs(value - start) > PRIOR_SIGMAS * sd
        if not np.any(outside[-1]):
            continue
        block = BLOCK[name]
        first = int(np.argmax(np.any(outside, axis=1)))
        scale = block.to_datasheet(np.ones(len(sd)))
        single = len(sd) == 1
        shown = ", ".join(f"{'' if single else block.axes[i] + ' '}{value[-1, i] * scale[i]:.4g} (prior "
                          f"{start[i] * scale[i]:.4g} +- {sd[i] * scale[i]:.3g})" for i in np.flatnonzero(outside[-1]))
        out.append(Doubt("estimate_outside_prior", float(series.time[first]), float(series.time[-1]),
                         f"{block.datasheet_key} left its prior by more than {PRIOR_SIGMAS:.0f} sigma: {shown}",
                         name, name not in SENSOR_BLOCKS_WARN))
    return out


def verdict(doubts, measurement_summary):
    """(trustworthy, reasons): untrustworthy with any ``severe`` doubt, or a source whose used measurements'
    mean NIS per degree of freedom is beyond 5 (its sigmas are far too small)."""
    reasons = [f"{d.kind}: {d.message}" + (f" ({d.source})" if d.source else "") for d in doubts if d.severe]
    for name, m in measurement_summary.items():
        nis = m.get("mean_nis_per_dof")
        if nis is not None and nis > 5.0:
            reasons.append(f"{name}: mean NIS per degree of freedom {nis:.1f} (its sigmas are too small)")
    return not reasons, reasons


def gyro_scale_against_course(imu: ImuData, gnss: GnssSolution, min_speed_mps=5.0, min_turn_rad=np.radians(90.0)):
    """(scale, correlation, total course change [rad]) of the GNSS course change per interval between fixes
    against the heading change the gyro integrates about the down direction (from the accelerometers);
    None where the drive turns less than ``min_turn_rad`` in all above ``min_speed_mps``. Position-only
    fixes give their course from differences over :data:`~vanpos.ins.alignment.COURSE_BASELINE_S` (the
    unit mistake it looks for is a factor of 57). A scale near 1 is a gyro in the declared unit; 57.3 one
    in rad/s declared as deg/s."""
    if len(imu) < 10 or len(gnss) < 10:
        return None
    # the receiver's own velocity where it has one
    course, _, speed = course_of(*gnss_velocity(gnss, baseline_s=COURSE_BASELINE_S))
    down = -imu.f_b / np.maximum(np.linalg.norm(imu.f_b, axis=1, keepdims=True), 1e-9)
    yaw_rate = np.sum(imu.omega_ib_b * down, axis=1)
    # the yaw angle the gyro integrates, read at the fixes
    yaw = np.concatenate([[0.0], np.cumsum(yaw_rate[1:] * np.diff(imu.time))])
    inside = (gnss.time > imu.time[0]) & (gnss.time < imu.time[-1])
    t = gnss.time[inside]
    g_yaw = np.interp(t, imu.time, yaw)
    c, s = course[inside], speed[inside]
    ok = (s[1:] >= min_speed_mps) & (s[:-1] >= min_speed_mps) & (np.diff(t) <= 2.0)
    d_course = np.angle(np.exp(1j * np.diff(c)))[ok]
    d_gyro = np.diff(g_yaw)[ok]
    total = float(np.sum(np.abs(d_course)))
    if total < min_turn_rad or np.sum(d_gyro ** 2) == 0:
        return None
    scale = float(np.sum(d_course * d_gyro) / np.sum(d_gyro ** 2))
    corr = float(np.corrcoef(d_course, d_gyro)[0, 1])
    return scale, corr, total

